"""Shared pieces of the benchmarks: structures of K stones, tables, result files."""

from __future__ import annotations

import hashlib
import importlib.metadata
import itertools
import json
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from drystack import __version__
from drystack.feasible import FeasibleConfig, Region, feasible_poses, place, sample_flat
from drystack.fileio import atomic_write_json, atomic_write_text
from drystack.geometry import Pose
from drystack.physics import World
from drystack.targets import PlacedStone, Wall

RESULTS = Path(__file__).resolve().parent.parent / "results"


def build_pile(
    world: World,
    stones,
    k: int,
    rng: np.random.Generator,
    length_m: float = 0.32,
    width_m: float = 0.07,
) -> list[int]:
    """Drop ``k`` stones flat, course by course along a wall-like footprint, letting each
    settle for 1 s: a realistic dynamic structure to evaluate candidates on."""
    bodies = []
    per_course = max(1, int(length_m / 0.08))
    config = FeasibleConfig()
    for i in range(k):
        stone = stones[i]
        slot = i % per_course
        x = -0.5 * length_m + (slot + 0.5 + 0.5 * ((i // per_course) % 2)) * length_m / (
            per_course + 0.5
        )
        y = rng.uniform(-0.25, 0.25) * width_m
        rot = sample_flat(rng, stone, 1, config)[0]
        local = rot.apply(np.vstack(stone.parts))
        probe = np.array([x, y]) + local[::4, :2]
        z = float(world.heights(probe).max()) - local[:, 2].min() + 0.003
        b = world.add_stone(stone, Pose.from_rotation([x, y, z], rot))
        world.step(240)
        bodies.append(b)
    return bodies


STONE_PITCH_M = 0.09
"""Centre-to-centre spacing of the stones of :func:`build_columns` along a course."""

SLOT_TRIES = 3
"""Stones :func:`build_columns` tries on a slot before it leaves the slot empty."""


def build_columns(world: World, stones, ks: list[int], seed: int, courses: int = 2) -> dict:
    """Standing wall-like structures of each of ``ks`` stones, as one structure grown from
    the middle out: the snapshot (:meth:`drystack.physics.World.snapshot`) taken when it held
    ``k`` stones, by ``k``. Columns of ``courses`` stones, :data:`STONE_PITCH_M` apart along x
    (about the length of a long stone, each laid along the course), at x = 0, then -1, +1,
    -2, +2 ... pitches, each column bottom up, so that every structure has the same middle,
    where candidates are released, built of the same stones at the same poses, and only its
    length grows with ``k``. (Courses laid over the joints of the course below were tried
    first, with local dynamics before b352231 made frozen stones stop: their stones were
    mostly rejected, as falling or as moving the stones under them. These structures measure
    the cost of a candidate, not a bond.)

    Each stone is put by Algorithm 1 itself: of the poses it accepts over its slot, the lowest
    is placed, as :func:`drystack.feasible.place` replays it, and kept if the structure then
    stands still (:func:`_stands`; a marginal stone spoils every candidate near it). A stone
    that finds none or is not kept is set aside for the next one, and after
    :data:`SLOT_TRIES` such stones the slot, and the rest of its column, stays empty, so
    ``stones`` must hold spares. Before a snapshot, stones still creeping
    (:func:`_creeping`) are taken away and others laid in their stead: with full dynamics
    one creeping stone anywhere rejected every candidate as disturbing the structure.
    """
    config = FeasibleConfig(
        grid_step_m=0.005,
        orientations_per_position=8,
        sampler="flat",
        flat_yaw_spread_deg=15.0,
        dynamics="local",
    )
    want, out, placed, tries = sorted(ks), {}, 0, 0
    spare = iter(stones)
    for j in itertools.chain([0], (s * i for i in itertools.count(1) for s in (-1, 1))):
        x = STONE_PITCH_M * j
        for _course in range(courses):
            for _ in range(SLOT_TRIES):
                stone = next(spare, None)
                if stone is None:
                    raise ValueError(f"{placed} stones placed of {want[-1]}: too few stones")
                tries += 1
                rng = np.random.default_rng([seed, tries])
                run = feasible_poses(
                    world, stone, Region(x - 0.01, x + 0.01, 0.0, 0.0), config, rng
                )
                if run.poses and _stands(
                    world, stone, min(run.poses, key=lambda p: p.pose.p[2]), config
                ):
                    placed += 1
                    break
            else:
                break  # the column stops here
            if placed in want:
                creeping = _creeping(world)
                for b in creeping:  # taken away, and others laid in their stead
                    world.park(b)
                placed -= len(creeping)
                if not creeping:
                    out[placed] = world.snapshot()
                    if placed == want[-1]:
                        return out


STAND_M = 0.0005
"""How far (m) a stone added to a :func:`build_columns` structure, or one it touches, may move
in its second second; if one moves more, the stone is taken away again."""


def _stands(world: World, stone, pose, config: FeasibleConfig) -> bool:
    """Place ``stone`` at ``pose`` and keep it if it then stands: after 1 s, a further second
    moves neither it nor a stone it touches more than :data:`STAND_M`. (Asked of every stone,
    one slowly creeping stone far away rejected every stone after it.) Otherwise the world is
    put back as it was."""
    state = world.save_state()
    try:
        place(world, stone, pose, config)
        world.step(240)
        body = world.body(stone)
        placed = set(world.placed())
        near = [body, *(b for b in world.near(body, 0.001) if b in placed)]
        before = {b: world.pose(b) for b in near}
        world.step(240)
        if world.held_still(before, STAND_M):
            return True
        world.restore_state(state)
        world.park(body)
        return False
    finally:
        world.remove_state(state)


def _creeping(world: World) -> list[int]:
    """The placed stones that a further second moves more than :data:`STAND_M` once the world
    is rebuilt from their state (:meth:`~drystack.physics.World.refresh`, as the candidates'
    worlds are: a stone held by the engine's warm start alone creeps there), the world put back
    as it was then."""
    world.refresh()
    state = world.save_state()
    try:
        before = {b: world.pose(b).p for b in world.placed()}
        world.step(240)
        return [b for b, p in before.items() if np.linalg.norm(world.pose(b).p - p) > STAND_M]
    finally:
        world.restore_state(state)
        world.remove_state(state)


def settings_digest(settings: dict) -> str:
    """A short hash of JSON-ready settings, naming the folder where runs made with them are
    kept, so that runs under changed settings (a new default) are never taken for them."""
    return hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:10]


def print_table(title: str, header: list[str], rows: list[list]) -> str:
    widths = [max(len(str(h)), *(len(str(r[i])) for r in rows)) for i, h in enumerate(header)]
    line = "| " + " | ".join(str(h).ljust(w) for h, w in zip(header, widths)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    body = ["| " + " | ".join(str(c).rjust(w) for c, w in zip(r, widths)) + " |" for r in rows]
    text = "\n".join([f"### {title}", "", line, sep, *body])
    print(text)
    return text


RESULT_LIBRARIES = ("pybullet", "numpy", "scipy", "trimesh", "coacd")


def _version(distribution: str) -> str | None:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    """The CPU's model name (Linux), else the platform's processor string."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor()


def write_result(name: str, payload: dict, table: str) -> Path:
    RESULTS.mkdir(parents=True, exist_ok=True)
    meta = {
        "drystack": __version__,
        "python": sys.version.split()[0],
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpu": _cpu_model(),
        # the planner's outcomes are chaotic in the last bits of the physics: the same seed
        # plans the same wall on the same machine and libraries, not across them
        "libraries": {name: _version(name) for name in RESULT_LIBRARIES},
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "command": shlex.join(["python", *sys.argv]),
    }
    path = atomic_write_json(RESULTS / f"{name}.json", {"meta": meta, **payload})
    atomic_write_text(RESULTS / f"{name}.md", table + "\n\nCommand: `" + meta["command"] + "`\n")
    return path


def joint_offsets(plan, wall: Wall) -> list[float]:
    """:meth:`Wall.joint_offsets <drystack.targets.Wall.joint_offsets>` of a planned wall, each
    stone's extent along the wall read from its collision hulls at its planned pose."""
    stones = [
        PlacedStone.at(0, plan.stones[st.stone], st.pose, st.course, st.role) for st in plan.steps
    ]
    return [float(d) for d in wall.joint_offsets(stones)]


BROKEN_M = 0.02
"""A joint counts as broken when it lies this far along the wall from the nearest joint of the
course below (a quarter of a mean stone's length)."""


def broken(results: list[dict]) -> str:
    """The broken joints of ``results`` (:data:`BROKEN_M`) as "k/n"; "-" where not measured."""
    offsets = [d for r in results for d in r.get("joint_offsets_m", [])]
    if not any("joint_offsets_m" in r for r in results):
        return "-"
    return f"{sum(d >= BROKEN_M for d in offsets)}/{len(offsets)}"
