"""Plans: the ordered placements of a structure, and their versioned JSON file ``plan.json``.

A plan file is self-contained: it lists the stones (each mesh stored beside it in the stone's
CoM frame, with mass, inertia and friction) and the steps (which stone, the pose of its CoM frame
in the world, course and role, and the filter trace of the choice). Loading checks the format
and every field against the format's JSON Schema (:mod:`drystack.schema`), and reports the
first problem in one line.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import trimesh

from drystack import __version__
from drystack.errors import DrystackError
from drystack.fileio import atomic_write_json, atomic_write_text, json_ready, sha256_bytes
from drystack.geometry import Pose
from drystack.schema import validate
from drystack.stones import Stone, obj_text, stone_in_own_frame

PLAN_FORMAT = "drystack.plan/1"
STONE_FOLDER = "stones"


@dataclass(frozen=True)
class Step:
    """One placement: ``stone`` (id) at ``pose`` (its CoM frame in the world), in ``course``
    with ``role`` (``corner``, ``middle`` or ``tower``), and how it was chosen."""

    stone: str
    pose: Pose
    course: int = 0
    role: str = "middle"
    filter_sizes: dict[str, int] = field(default_factory=dict)
    features: dict[str, Any] = field(default_factory=dict)
    trial: int = 1
    candidates: int = 0

    def to_json(self) -> dict:
        return {
            "stone": self.stone,
            "position": list(self.pose.position),
            "quat_xyzw": list(self.pose.quat_xyzw),
            "course": self.course,
            "role": self.role,
            "filter_sizes": dict(self.filter_sizes),
            "features": dict(self.features),
            "trial": self.trial,
            "candidates": self.candidates,
        }


@dataclass
class Plan:
    """A planned structure. ``target`` and ``parameters`` are JSON-ready dicts."""

    target: dict
    stones: dict[str, Stone]
    steps: list[Step]
    seed: int
    parameters: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)
    unplaced: list[str] = field(default_factory=list)
    version: str = __version__

    @property
    def courses(self) -> list[list[Step]]:
        n = max((s.course for s in self.steps), default=-1) + 1
        return [[s for s in self.steps if s.course == c] for c in range(n)]

    def stones_per_course(self) -> list[int]:
        return [len(c) for c in self.courses]


def _stone_record(stone: Stone, mesh_rel: str, mesh_sha: str) -> dict:
    return {
        "id": stone.id,
        "mesh": mesh_rel,
        "mesh_sha256": mesh_sha,
        "mass_kg": stone.mass_kg,
        "inertia_kg_m2": list(stone.inertia_kg_m2),
        "friction": stone.friction,
        "source": stone.source,
    }


def write_stone_meshes(stones: list[Stone], folder: Path) -> dict[str, tuple[str, str]]:
    """Write each stone's mesh (CoM frame) as ``folder/stones/<id>.obj``; {id: (relative path, sha256)}."""
    out = {}
    for s in stones:
        text = obj_text(s.vertices, s.faces, f"drystack stone {s.id}, centre-of-mass frame, metres")
        rel = f"{STONE_FOLDER}/{s.id}.obj"
        atomic_write_text(folder / rel, text)
        out[s.id] = (rel, sha256_bytes(text.encode()))
    return out


def stage_stones(stones: list[Stone], folder: str | Path) -> list[Stone]:
    """Write the stones' CoM-frame meshes into ``folder`` (as :func:`save_plan` does) and load
    them back from there, so that planning and every later rebuild from the plan file see
    identical stones (a mesh written as text and read back differs in its last digits, and
    a plan made with the unwritten stones diverges from its rebuild)."""
    folder = Path(folder)
    written = write_stone_meshes(stones, folder)
    staged = []
    for s in stones:
        mesh = trimesh.load(folder / written[s.id][0], force="mesh", process=False)
        staged.append(
            stone_in_own_frame(
                mesh,
                s.id,
                mass_kg=s.mass_kg,
                inertia_kg_m2=s.inertia_kg_m2,
                friction=s.friction,
                source=s.source,
            )
        )
    return staged


def save_plan(plan: Plan, path: str | Path) -> Path:
    """Write ``plan`` to ``path`` (JSON) and its stones' meshes into ``stones/`` beside it."""
    path = Path(path)
    meshes = write_stone_meshes(list(plan.stones.values()), path.parent)
    data = {
        "format": PLAN_FORMAT,
        "drystack": plan.version,
        "units": {"length": "m", "mass": "kg", "angle": "rad", "time": "s", "energy": "J"},
        "quaternion_order": "xyzw",
        "frame": "z up; each stone's pose is its centre-of-mass frame (principal axes) in the world",
        "target": plan.target,
        "seed": plan.seed,
        "parameters": plan.parameters,
        "stones": [_stone_record(s, *meshes[s.id]) for s in plan.stones.values()],
        "steps": [s.to_json() for s in plan.steps],
        "unplaced": list(plan.unplaced),
        "metrics": plan.metrics,
    }
    return atomic_write_json(path, json_ready(data))


def _need(d: dict, key: str, kind, where: str):
    if key not in d:
        raise DrystackError(f"{where}: missing field '{key}'")
    v = d[key]
    if kind is float:
        ok = isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
    else:
        ok = isinstance(v, kind)
    if not ok:
        raise DrystackError(f"{where}: field '{key}' has the wrong type ({type(v).__name__})")
    return v


def _vector(d: dict, key: str, n: int, where: str) -> list[float]:
    v = _need(d, key, list, where)
    if len(v) != n or not all(
        isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v
    ):
        raise DrystackError(f"{where}: field '{key}' must be {n} finite numbers")
    return [float(x) for x in v]


def load_plan(path: str | Path) -> Plan:
    """Read a plan file and its stone meshes.

    Raises:
        DrystackError: the file is missing, not JSON, not a drystack plan, of an unknown version,
            or has a missing or malformed field, or a stone mesh is missing or was changed.
    """
    path = Path(path)
    if not path.exists():
        raise DrystackError(f"{path}: no such file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DrystackError(f"{path}: not a plan file (not valid JSON: {e})") from None
    if not isinstance(data, dict) or "format" not in data:
        raise DrystackError(f"{path}: not a drystack plan (no 'format' field)")
    fmt = data["format"]
    if not isinstance(fmt, str) or not fmt.startswith("drystack.plan/"):
        raise DrystackError(f"{path}: not a drystack plan (format {fmt!r})")
    if fmt != PLAN_FORMAT:
        raise DrystackError(
            f"{path}: plan format {fmt!r} is not supported by drystack {__version__} (expected {PLAN_FORMAT!r})"
        )
    where = str(path)
    validate(data, PLAN_FORMAT, where)  # the schema names the first bad field
    if data.get("quaternion_order", "xyzw") != "xyzw":
        raise DrystackError(f"{where}: quaternion_order must be 'xyzw'")
    target = _need(data, "target", dict, where)
    stones_data = _need(data, "stones", list, where)
    steps_data = _need(data, "steps", list, where)
    stones: dict[str, Stone] = {}
    for i, s in enumerate(stones_data):
        w = f"{where}: stone #{i}"
        if not isinstance(s, dict):
            raise DrystackError(f"{w}: not an object")
        sid = _need(s, "id", str, w)
        rel = _need(s, "mesh", str, w)
        mass = _need(s, "mass_kg", float, w)
        friction = _need(s, "friction", float, w)
        inertia = _vector(s, "inertia_kg_m2", 3, w)
        if mass <= 0 or friction <= 0 or min(inertia) <= 0:
            raise DrystackError(f"{w}: mass, friction and inertia must be positive")
        mesh_path = path.parent / rel
        if not mesh_path.exists():
            raise DrystackError(
                f"{mesh_path}: stone mesh of '{sid}' is missing (the plan refers to it)"
            )
        raw = mesh_path.read_bytes()
        if "mesh_sha256" in s and s["mesh_sha256"] != sha256_bytes(raw):
            raise DrystackError(
                f"{mesh_path}: stone mesh of '{sid}' was changed after the plan was written"
            )
        try:
            mesh = trimesh.load(mesh_path, force="mesh", process=False)
        except Exception as e:
            raise DrystackError(f"{mesh_path}: cannot read the stone mesh ({e})") from None
        if sid in stones:
            raise DrystackError(f"{w}: stone id '{sid}' appears twice")
        stones[sid] = stone_in_own_frame(
            mesh, sid, mass_kg=mass, inertia_kg_m2=inertia, friction=friction, source=mesh_path
        )
    steps = []
    for i, st in enumerate(steps_data):
        w = f"{where}: step #{i}"
        if not isinstance(st, dict):
            raise DrystackError(f"{w}: not an object")
        sid = _need(st, "stone", str, w)
        if sid not in stones:
            raise DrystackError(f"{w}: stone '{sid}' is not in the plan's stone list")
        pos = _vector(st, "position", 3, w)
        quat = _vector(st, "quat_xyzw", 4, w)
        if abs(np.linalg.norm(quat) - 1.0) > 1e-3:
            raise DrystackError(f"{w}: quat_xyzw is not a unit quaternion")
        steps.append(
            Step(
                stone=sid,
                pose=Pose.from_arrays(pos, quat),
                course=int(st.get("course", 0)),
                role=str(st.get("role", "middle")),
                filter_sizes=dict(st.get("filter_sizes", {})),
                features=dict(st.get("features", {})),
                trial=int(st.get("trial", 1)),
                candidates=int(st.get("candidates", 0)),
            )
        )
    if len({s.stone for s in steps}) != len(steps):
        raise DrystackError(f"{where}: a stone is placed twice")
    seed = data.get("seed", 0)
    return Plan(
        target=target,
        stones=stones,
        steps=steps,
        seed=int(seed) if isinstance(seed, int) else 0,
        parameters=dict(data.get("parameters", {})),
        metrics=dict(data.get("metrics", {})),
        unplaced=list(data.get("unplaced", [])),
        version=str(data.get("drystack", "?")),
    )
