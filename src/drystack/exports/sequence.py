"""The robot's program as data (``drystack.sequence/1``): for each step of a plan, in build
order, the stone's pose in the pick-up area, the top-down grasp, the approach, place and
retreat poses of the hand, from :func:`drystack.arm.pick_and_place`.

Poses are ``{"position": [x, y, z], "quat_xyzw": [x, y, z, w]}`` in the world, metres, z up.
A stone's poses (``pick``, ``stone_place``, ``planned``) are its centre-of-mass frame; a hand's
(``pick_approach``, ``grasp``, ``place_approach``, ``place``, ``retreat``) are the gripper's
grasp frame (the Panda's grasp link: z along the fingers, pointing down; the fingers close
along y). The hand goes ``pick_approach`` -> ``grasp`` (close the fingers to
``close_width_m``) -> ``pick_approach`` -> ``place_approach`` -> ``place`` (open to
``open_width_m``) -> ``retreat``. ``robot`` says where the arm stands; the file names the plan
it was made from (relative to itself), and ``drystack execute SEQUENCE --arm`` replays it.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from drystack import __version__
from drystack.arm import GRASP_LINK, HOME_JOINTS_RAD, ArmConfig, PickAndPlace, pick_and_place
from drystack.errors import DrystackError
from drystack.fileio import atomic_write_json, json_ready
from drystack.geometry import Pose, rotation_angle, translation_distance
from drystack.plan import Plan, load_plan

SEQUENCE_FORMAT = "drystack.sequence/1"
DEFAULT_RELEASE_HEIGHT_M = 0.002  # as drystack execute's error model releases
SEQUENCE_ARM = replace(ArmConfig(), pickup_offset_m=(0.4, -0.3))
"""The arm a sequence is made for: :class:`~drystack.arm.ArmConfig`'s, the pick-up area 10 cm
further out. At ArmConfig's own (0.3, -0.3) m the simulated Panda's hand stops ~6.5 cm above a
slab's grasp (out of its reach so low and so near its base; :meth:`drystack.arm.Arm.place`
carries on with the grasp it got); at (0.4, -0.3) it reaches it within ~4 mm."""
_POSES = ("pick", "grasp", "pick_approach", "stone_place", "place_approach", "place", "retreat")


def arm_centre(plan: Plan) -> np.ndarray:
    """The point (2,) the arm's base and pick-up area are placed from: the middle of the
    planned footprint (as :func:`drystack.execute.execute_trial` places the arm)."""
    return np.mean([s.pose.p[:2] for s in plan.steps], axis=0)


def arm_base(centre, config: ArmConfig) -> Pose:
    """Where :class:`drystack.arm.Arm` puts the robot's base, facing the structure."""
    base = np.asarray(centre, dtype=float) + np.asarray(config.base_offset_m)
    yaw = float(np.arctan2(-config.base_offset_m[1], -config.base_offset_m[0]))
    return Pose.from_rotation([float(base[0]), float(base[1]), 0.0], Rotation.from_euler("z", yaw))


def programs(
    plan: Plan, config: ArmConfig = SEQUENCE_ARM, release_height_m: float = DEFAULT_RELEASE_HEIGHT_M
) -> list[PickAndPlace]:
    """One :class:`~drystack.arm.PickAndPlace` per step of ``plan``, in build order."""
    pickup = arm_centre(plan) + np.asarray(config.pickup_offset_m)
    return [
        pick_and_place(plan.stones[s.stone], s.pose, pickup, config, release_height_m)
        for s in plan.steps
    ]


def sequence_data(
    plan: Plan,
    plan_ref: str,
    config: ArmConfig = SEQUENCE_ARM,
    release_height_m: float = DEFAULT_RELEASE_HEIGHT_M,
) -> dict:
    """The sequence file's content; ``plan_ref`` is the plan's path as the file names it."""
    steps = []
    for k, (step, prog) in enumerate(zip(plan.steps, programs(plan, config, release_height_m))):
        row = {"step": k, "stone": step.stone, "course": step.course, "role": step.role}
        row |= {name: getattr(prog, name).to_json() for name in _POSES}
        row |= {
            "open_width_m": prog.open_width_m,
            "close_width_m": prog.close_width_m,
            "lift_m": prog.lift_m,
            "planned": step.pose.to_json(),
        }
        steps.append(row)
    centre = arm_centre(plan)
    return {
        "format": SEQUENCE_FORMAT,
        "drystack": __version__,
        "plan": plan_ref,
        "units": {"length": "m", "angle": "rad"},
        "quaternion_order": "xyzw",
        "frame": "z up; stone poses: the stone's centre-of-mass frame; hand poses: the gripper's "
        "grasp frame (z along the fingers, pointing down; the fingers close along y)",
        "robot": {
            "urdf": "franka_panda/panda.urdf (pybullet_data)",
            "grasp_link": GRASP_LINK,
            "home_joints_rad": list(HOME_JOINTS_RAD),
            "base": arm_base(centre, config).to_json(),
            "settings": config.to_json(),
        },
        "pickup": {"position": [*(centre + np.asarray(config.pickup_offset_m)), 0.0]},
        "release_height_m": release_height_m,
        "steps": steps,
    }


def export_sequence(
    plan: Plan,
    plan_path: str | Path,
    out: str | Path,
    config: ArmConfig = SEQUENCE_ARM,
    release_height_m: float = DEFAULT_RELEASE_HEIGHT_M,
) -> Path:
    """Write the sequence of ``plan`` (read from ``plan_path``) to ``out`` (JSON)."""
    out = Path(out)
    ref = os.path.relpath(Path(plan_path).resolve(), out.resolve().parent)
    return atomic_write_json(out, json_ready(sequence_data(plan, ref, config, release_height_m)))


@dataclass(frozen=True)
class Sequence:
    """A loaded sequence file: its plan, one program per step, the arm's settings."""

    path: Path
    plan: Plan
    programs: list[PickAndPlace]
    arm: ArmConfig
    release_height_m: float


def is_sequence_file(path: str | Path) -> bool:
    """Whether ``path`` is a JSON file whose format is a drystack sequence (without reading
    more than it must)."""
    path = Path(path)
    if path.suffix.lower() != ".json" or not path.is_file():
        return False
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return False
    return isinstance(data, dict) and str(data.get("format", "")).startswith("drystack.sequence/")


def _pose(d, where: str) -> Pose:
    try:
        pose = Pose.from_json(d)
    except (KeyError, TypeError, ValueError):
        raise DrystackError(f"{where}: not a pose (position and quat_xyzw)") from None
    if not (np.all(np.isfinite(pose.position)) and np.all(np.isfinite(pose.quat_xyzw))):
        raise DrystackError(f"{where}: not a finite pose")
    return pose


def load_sequence(path: str | Path) -> Sequence:
    """Read a sequence file and the plan it names.

    Raises:
        DrystackError: the file is missing, not a sequence of this version, malformed, or does
            not match its plan (other stones, order or poses).
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DrystackError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DrystackError(f"{path}: not a sequence file ({e})") from None
    fmt = data.get("format") if isinstance(data, dict) else None
    if fmt != SEQUENCE_FORMAT:
        raise DrystackError(f"{path}: not a {SEQUENCE_FORMAT} file (format {fmt!r})")
    if not isinstance(data.get("plan"), str) or not isinstance(data.get("steps"), list):
        raise DrystackError(f"{path}: a sequence needs 'plan' (a path) and 'steps' (a list)")
    plan = load_plan(path.parent / data["plan"])
    settings = (data.get("robot") or {}).get("settings") or {}
    known = {f.name for f in fields(ArmConfig)}
    try:
        arm = ArmConfig(
            **{k: tuple(v) if isinstance(v, list) else v for k, v in settings.items() if k in known}
        )
    except TypeError as e:
        raise DrystackError(f"{path}: robot.settings: {e}") from None
    if len(data["steps"]) != len(plan.steps):
        raise DrystackError(
            f"{path}: {len(data['steps'])} steps, its plan {data['plan']} has {len(plan.steps)}"
        )
    progs = []
    for k, (row, step) in enumerate(zip(data["steps"], plan.steps)):
        where = f"{path}: step #{k}"
        if not isinstance(row, dict) or row.get("stone") != step.stone:
            raise DrystackError(f"{where}: places another stone than step #{k} of its plan")
        poses = {name: _pose(row.get(name), f"{where}: '{name}'") for name in _POSES}
        planned = _pose(row.get("planned"), f"{where}: 'planned'")
        if (
            translation_distance(planned, step.pose) > 1e-6
            or rotation_angle(planned, step.pose) > 1e-6
        ):
            raise DrystackError(
                f"{where}: its planned pose is not the plan's (was the plan changed?)"
            )
        try:
            numbers = {n: float(row[n]) for n in ("open_width_m", "close_width_m", "lift_m")}
        except (KeyError, TypeError, ValueError):
            raise DrystackError(f"{where}: needs open_width_m, close_width_m and lift_m") from None
        progs.append(PickAndPlace(**poses, **numbers))
    height = data.get("release_height_m", 0.0)
    return Sequence(
        path, plan, progs, arm, float(height) if isinstance(height, int | float) else 0.0
    )
