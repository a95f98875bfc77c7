"""Execution in simulation: build a plan in a fresh world with the errors a robot makes.

Section 4.2 of the paper executes its plans open-loop with a UR5, a two-finger gripper and a
wrist RGB-D camera, and names the failures' causes: pose detection error, pick-up error, the
opening gripper moving placed stones, mesh vs real stone differences, contact modelling error.
Here each is an error model with a physical unit (:class:`ErrorModel`), and each placement is
classified as the paper's Table 3 does (:func:`classify`):

- *success*: the stone ends within ``tolerance_m`` / ``tolerance_deg`` of the pose it was meant
  to take, and no other stone moved more than ``tolerance_m``;
- *poor placement*: the stone ends farther than that from its pose (it fell, slid or tipped), or
  it moved exactly one other stone beyond the tolerance;
- *structure collapse*: at least ``collapse_min_moved`` of the stones already placed (the
  brief: "more than one other stone") moved beyond the tolerance during this placement.

How a pose error reaches the stone. The robot grasps the stone where it *believes* it is (the
detected pose ``D = T E``, with ``T`` the true pose and ``E`` the detection error in the stone's
frame) and moves the gripper so that the believed stone lands on the planned pose ``P``; the
true stone then lands on ``P E^-1``. The grasp/placement error (the arm's and the grasp's slip)
is then a world-frame translation and a rotation about the stone's centre of mass. The stone is
released ``release_height_m`` above that pose, and raised further until it does not penetrate
the structure (a robot that stops its descent on contact). The reality gap: the executed stone is
a copy of the planned one with its friction and mass scaled by ``1 + sd N(0, 1)`` and its
surface displaced along the normals by a smooth random field of r.m.s. ``mesh_noise_m``; its
centre of mass and principal axes move with it, so it sits in the gripper off the model's frame.

Closed loop (beyond the paper, its future work): before each placement the structure is observed
(true poses plus a Gaussian observation error, the perception benchmark's by default) and rebuilt
in a *belief* world from the planner's stone models. The next stone is first placed there at its
planned pose, as the execution would place it without error; if that is a success, the planned
pose is kept. Otherwise its placement is re-planned there: the feasible-pose search (Algorithm
1's drop test) over a small region around its planned position, shifted by how far the stones
under it moved, with orientations near the planned one, the plan's own policy (the wall's
hierarchical filter or the tower filter), and a stand check. Where no pose stands, the stone is
set aside (not placed). The executed pose is disturbed by the same error draws as open loop's:
every random draw of a trial comes from streams seeded by (seed, trial), so open and closed loop
meet the same detection, placement and reality-gap errors.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from drystack.data import data_file
from drystack.errors import DrystackError
from drystack.feasible import (
    FeasibleConfig,
    FeasiblePose,
    evaluate_starts,
    place,
    release_pose,
)
from drystack.features import pose_features
from drystack.geometry import Pose, rotation_angle, translation_distance
from drystack.physics import PhysicsConfig, World
from drystack.plan import Plan, Step
from drystack.policies import Candidate, PlacementContext, TowerFilter, WallFilter
from drystack.records import config_from_record
from drystack.stones import Stone
from drystack.support import SUPPORT_METHODS, SUPPORT_SURFACES, SupportConfig
from drystack.targets import PlacedStone, Tower, Wall

OUTCOMES = ("success", "poor_placement", "collapse", "set_aside")
EXECUTION_FORMAT = "drystack.execution/1"
PERCEPTION_RESULTS = data_file("perception.json")

# Per-axis standard deviations of the pose detection error, fitted (maximum likelihood, zero
# mean) to the 40 shale trials of drystack/data/perception.json (`python benchmarks/perception.py
# --trials 40`): 0.80 mm and 0.16 deg per axis, i.e. medians of 1.22 mm and 0.23 deg.
SHALE_DETECTION_TRANSLATION_SD_M = 0.00080
SHALE_DETECTION_ROTATION_SD_DEG = 0.16


# ---------------------------------------------------------------------------------------------
# Error models


@dataclass(frozen=True)
class ErrorModel:
    """The errors of one execution, each with its unit in its name.

    ``detection``: ``none``, ``gaussian`` (zero-mean, per-axis s.d. ``detection_translation_sd_m``
    and ``detection_rotation_sd_deg``, the rotation as a rotation vector) or ``empirical`` (the
    stone-frame errors the perception pipeline actually made in its benchmark, drawn at random
    from ``detection_samples``: ``((tx, ty, tz), (rx, ry, rz))`` in m and rad).
    ``placement_*``: the grasp and the arm, per-axis s.d. in the world frame about the CoM.
    ``release_height_m``: how far above its pose the gripper lets the stone go.
    ``friction_sd``, ``mass_sd``: relative s.d. of the executed stone's friction and mass;
    ``mesh_noise_m``: r.m.s. normal displacement of its surface (a perturbed copy of the mesh).
    """

    detection: str = "gaussian"
    detection_translation_sd_m: float = SHALE_DETECTION_TRANSLATION_SD_M
    detection_rotation_sd_deg: float = SHALE_DETECTION_ROTATION_SD_DEG
    detection_samples: tuple = ()
    placement_translation_sd_m: float = 0.001
    placement_rotation_sd_deg: float = 0.5
    release_height_m: float = 0.002
    friction_sd: float = 0.1
    mass_sd: float = 0.05
    mesh_noise_m: float = 0.0003

    def __post_init__(self):
        if self.detection not in ("none", "gaussian", "empirical"):
            raise ValueError(f"unknown detection error model '{self.detection}'")
        if self.detection == "empirical" and not self.detection_samples:
            raise ValueError("the empirical detection model needs detection_samples")
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{f.name} must be a finite number >= 0, got {v}")

    @staticmethod
    def zero() -> ErrorModel:
        """No error at all: the plan executed exactly."""
        return ErrorModel(
            detection="none",
            placement_translation_sd_m=0.0,
            placement_rotation_sd_deg=0.0,
            release_height_m=0.0,
            friction_sd=0.0,
            mass_sd=0.0,
            mesh_noise_m=0.0,
        )

    @property
    def is_zero(self) -> bool:
        return self == ErrorModel.zero()

    def to_json(self) -> dict:
        d = asdict(self)
        d["detection_samples"] = len(self.detection_samples)
        return d


def perception_errors(path: str | Path = PERCEPTION_RESULTS, kind: str | None = "shale") -> tuple:
    """The stone-frame pose errors ``E = T^-1 D`` of a perception benchmark's trials
    (by default the shipped ``drystack/data/perception.json``): ``((t (3,), rotvec (3,)), ...)``
    in m and rad.

    Raises:
        DrystackError: the file is missing, not a perception results file, or has no trials of
            ``kind``.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        trials = data["trials"]
        out = []
        for t in trials:
            if kind is not None and t.get("kind") != kind:
                continue
            if t.get("found") is None:
                continue
            e = Pose.from_json(t["truth"]).inverse().multiply(Pose.from_json(t["found"]))
            out.append((tuple(e.p), tuple(e.rotation.as_rotvec())))
    except FileNotFoundError:
        raise DrystackError(f"{path}: no such file (run benchmarks/perception.py)") from None
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise DrystackError(f"{path}: not a perception results file ({e})") from None
    if not out:
        raise DrystackError(f"{path}: no detections of {kind} stones")
    return tuple(out)


def _small_rotation(rng: np.random.Generator, sd_rad: float) -> Rotation:
    return Rotation.from_rotvec(rng.normal(0.0, sd_rad, 3) if sd_rad > 0 else np.zeros(3))


def _smooth_field(rng: np.random.Generator, points: np.ndarray, rms: float, waves: int = 8):
    """A smooth random scalar field at ``points`` (n, 3): a sum of plane waves with wavelengths
    of 2-6 cm (a stone's bumps), of r.m.s. ``rms``."""
    direction = rng.normal(size=(waves, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    k = direction * (2 * np.pi / rng.uniform(0.02, 0.06, waves))[:, None]
    phase = rng.uniform(0, 2 * np.pi, waves)
    amp = rms * np.sqrt(2.0 / waves)
    return lambda p: amp * np.sin(np.asarray(p) @ k.T + phase).sum(axis=1)


def real_stone(stone: Stone, errors: ErrorModel, rng: np.random.Generator) -> tuple[Stone, Pose]:
    """The stone as it is in reality, and its CoM frame in the model's frame (``offset``).

    The copy's surface and collision hulls are displaced by one smooth field (so they stay
    consistent and no new convex decomposition is needed), its mass and inertia follow its new
    volume, then its mass and friction are scaled. Draws from ``rng`` even when an error is
    zero, so that changing one error leaves the others' draws alone.
    """
    friction_k = max(0.2, 1.0 + errors.friction_sd * rng.normal())
    mass_k = max(0.2, 1.0 + errors.mass_sd * rng.normal())
    bumps = _smooth_field(rng, stone.vertices, errors.mesh_noise_m)
    if errors.mesh_noise_m == 0.0:
        if friction_k == 1.0 and mass_k == 1.0:
            return stone, Pose()
        return stone.with_physics(stone.mass_kg * mass_k, stone.friction * friction_k), Pose()
    normals = np.asarray(stone.mesh.vertex_normals)
    vertices = stone.vertices + normals * bumps(stone.vertices)[:, None]
    mesh = trimesh.Trimesh(vertices, stone.faces, process=False)
    parts = []
    for part in stone.parts:
        outward = part - part.mean(axis=0)
        outward /= np.linalg.norm(outward, axis=1, keepdims=True) + 1e-12
        parts.append(part + outward * bumps(part)[:, None])
    volume = float(mesh.volume)
    centre = np.asarray(mesh.center_mass, dtype=float)
    moments, axes = np.linalg.eigh(np.asarray(mesh.moment_inertia, dtype=float))
    # The model's frame is principal (ascending moments): keep each axis pointing its way.
    for k in range(3):
        if axes[k, k] < 0:
            axes[:, k] = -axes[:, k]
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    mass = stone.mass_kg * (volume / stone.volume_m3) * mass_k
    copy = Stone(
        id=stone.id,
        vertices=(vertices - centre) @ axes,
        faces=stone.faces,
        mass_kg=float(mass),
        inertia_kg_m2=tuple(float(m) for m in moments * (mass / volume)),
        friction=float(stone.friction * friction_k),
        parts=tuple((p - centre) @ axes for p in parts),
        source=None,
    )
    return copy, Pose.from_arrays(centre, Rotation.from_matrix(axes).as_quat())


@dataclass(frozen=True)
class StepDraws:
    """One placement's pose errors: detection (stone frame) and grasp/placement (world)."""

    detection: Pose
    placement_translation_m: tuple[float, float, float]
    placement_rotvec_rad: tuple[float, float, float]


def draw_step(errors: ErrorModel, rng: np.random.Generator) -> StepDraws:
    """The pose errors of one placement (always the same number of draws from ``rng``)."""
    t_det = rng.normal(0.0, 1.0, 3)
    r_det = rng.normal(0.0, 1.0, 3)
    pick = rng.random()
    t_pl = rng.normal(0.0, 1.0, 3) * errors.placement_translation_sd_m
    r_pl = rng.normal(0.0, 1.0, 3) * np.radians(errors.placement_rotation_sd_deg)
    if errors.detection == "gaussian":
        t_det = t_det * errors.detection_translation_sd_m
        r_det = r_det * np.radians(errors.detection_rotation_sd_deg)
    elif errors.detection == "empirical":
        t, r = errors.detection_samples[int(pick * len(errors.detection_samples))]
        t_det, r_det = np.array(t), np.array(r)
    else:
        t_det, r_det = np.zeros(3), np.zeros(3)
    detection = Pose.from_arrays(t_det, Rotation.from_rotvec(r_det).as_quat())
    return StepDraws(detection, tuple(float(v) for v in t_pl), tuple(float(v) for v in r_pl))


def executed_pose(intended: Pose, draws: StepDraws) -> Pose:
    """Where the stone's (model) frame lands when the robot aims it at ``intended``: ``P E^-1``,
    then the placement error about the CoM in the world frame."""
    believed = intended.multiply(draws.detection.inverse())
    rot = Rotation.from_rotvec(draws.placement_rotvec_rad) * believed.rotation
    return Pose.from_rotation(believed.p + np.array(draws.placement_translation_m), rot)


# ---------------------------------------------------------------------------------------------
# Settings


@dataclass(frozen=True)
class ExecutionConfig:
    """How a placement is simulated and judged. Units in the names.

    After release, the world is stepped at least ``settle_min_s`` and until every placed stone
    is slower than ``settle_speed_m_s`` / ``settle_angular_rad_s`` for ``settle_run_s`` (at most
    ``settle_max_s``). A stone penetrating the structure by more than ``penetration_m`` where it
    is released is raised in ``lift_step_m`` steps (at most ``max_lift_m``).
    """

    tolerance_m: float = 0.01
    tolerance_deg: float = 20.0
    collapse_min_moved: int = 2
    settle_min_s: float = 0.5
    settle_max_s: float = 3.0
    settle_run_s: float = 0.2
    settle_speed_m_s: float = 0.01
    settle_angular_rad_s: float = 0.1
    penetration_m: float = 0.001
    lift_step_m: float = 0.0005
    max_lift_m: float = 0.03
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)

    def to_json(self) -> dict:
        return asdict(self) | {"physics": self.physics.to_json()}


@dataclass(frozen=True)
class ReplanConfig:
    """Closed-loop re-planning. Release positions on a grid of pitch ``grid_step_m`` over a
    square of half side ``half_size_m`` around the planned position (shifted by the median
    horizontal displacement of the stones within ``support_radius_m`` below it), each with the
    planned orientation turned by each of ``yaw_offsets_deg`` about z. The observation error is
    Gaussian with per-axis s.d. ``observe_translation_sd_m`` / ``observe_rotation_sd_deg`` (the
    perception benchmark's). A chosen pose is committed when the structure then stands
    ``commit_s`` with no stone moving more than ``commit_tolerance_m``; else up to
    ``max_commits`` poses are tried. If none stands, the search is run once more over a square
    and yaw offsets ``widen_factor`` times larger (same number of candidates); if still none
    stands, the planned pose is executed (a ``fallback``).

    With ``keep_planned`` the planned pose is tried first: placed there on the observed
    structure as the execution would place it without error, if that placement is a success
    (:func:`classify`) it is executed as planned (``kept``) and nothing is re-planned.
    Re-planning every placement swaps the planner's poses, which passed its tilt and
    fresh-world checks, for poses that passed only the stand above.

    With ``set_aside``, a stone whose planned pose is no success on the observed structure and
    for which no re-planned pose stands there is set aside (not placed; outcome ``set_aside``)
    rather than placed as planned. Rates count a set-aside stone as one of the plan's stones, so
    open and closed loop share their denominators (per planned stone, not per stone placed). Measured on the six default walls (4 trials each), every collapse
    of the closed loop without it came at such a fallback.

    A wall's re-planned pose is chosen by the paper's hierarchical filter
    (:class:`~drystack.policies.WallFilter`); the relaxed filter, which did not pay here
    (``results/execution-relaxed.md``), was retired in issue 43 (git tag ``lab-2026-12``)."""

    half_size_m: float = 0.006
    grid_step_m: float = 0.006
    yaw_offsets_deg: tuple[float, ...] = (0.0, -10.0, 10.0)
    support_radius_m: float = 0.06
    observe_translation_sd_m: float = SHALE_DETECTION_TRANSLATION_SD_M
    observe_rotation_sd_deg: float = SHALE_DETECTION_ROTATION_SD_DEG
    belief_settle_s: float = 0.5
    commit_s: float = 1.0
    commit_tolerance_m: float = 0.003
    max_commits: int = 3
    widen_factor: float = 2.0
    keep_planned: bool = True
    set_aside: bool = True

    def to_json(self) -> dict:
        return asdict(self)


# ---------------------------------------------------------------------------------------------
# Records


@dataclass(frozen=True)
class StepResult:
    """One executed placement. ``displacement_m`` / ``rotation_rad``: how far the stone ended
    from the pose it was meant to take; ``moved_others``: stones already placed that this
    placement moved beyond the tolerance; ``replan``: ``planned`` (open loop, or the first
    stone), ``kept`` (closed loop: the planned pose is a success on the observed structure),
    ``replanned``, ``fallback`` (re-planning found no pose that stands; placed as planned) or
    ``set_aside`` (the same, and the stone was not placed: outcome ``set_aside``)."""

    index: int
    stone: str
    course: int
    outcome: str
    displacement_m: float
    rotation_rad: float
    moved_others: int
    lift_m: float
    replan: str = "planned"
    replan_candidates: int = 0
    intended_shift_m: float = 0.0
    arm_touched: int = 0
    arm_penetration_m: float = 0.0

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class TrialResult:
    """One execution; ``in_place``: the stones that, once the last was placed, lie within the
    tolerance of the pose each was meant to take."""

    trial: int
    steps: tuple[StepResult, ...]
    seconds: float
    in_place: int = 0

    @property
    def collapsed(self) -> bool:
        return any(s.outcome == "collapse" for s in self.steps)

    def to_json(self) -> dict:
        return {
            "trial": self.trial,
            "collapsed": self.collapsed,
            "in_place": self.in_place,
            "seconds": self.seconds,
            "steps": [s.to_json() for s in self.steps],
        }


def classify(
    displacement_m: float, rotation_rad: float, moved_others: int, config: ExecutionConfig
) -> str:
    """The class of a placement (see the module's docstring)."""
    if moved_others >= config.collapse_min_moved:
        return "collapse"
    if (
        displacement_m > config.tolerance_m
        or rotation_rad > np.radians(config.tolerance_deg)
        or moved_others > 0
    ):
        return "poor_placement"
    return "success"


# ---------------------------------------------------------------------------------------------
# Simulation helpers (small functions on a World, kept here so physics.py stays as it is)


def judge(
    world: World,
    body: int,
    intended: Pose,
    before: dict[int, Pose],
    config: ExecutionConfig,
    offset: Pose | None = None,
) -> tuple[str, float, float, int]:
    """How a placement of ``body`` meant for ``intended`` went, once settled: its class
    (:func:`classify`), how far (m) and how much (rad) the stone lies from ``intended``, and how
    many of the stones in ``before`` (their poses before it) moved beyond the tolerance.
    ``offset``: the executed stone's frame in the model's (see :func:`real_stone`)."""
    now = world.pose(body)
    if offset is not None:
        now = now.multiply(offset.inverse())
    moved = sum(
        translation_distance(p, world.pose(b)) > config.tolerance_m for b, p in before.items()
    )
    d, a = translation_distance(intended, now), rotation_angle(intended, now)
    return classify(d, a, moved, config), d, a, int(moved)


def penetration_m(world: World, body: int, others: list[int]) -> float:
    """How deep ``body`` penetrates any of ``others`` (and the ground), m; 0 when it does not."""
    pb = world.pb
    deepest = 0.0
    for other in [*others, *([world.ground] if world.ground is not None else [])]:
        for cp in pb.getClosestPoints(
            bodyA=body, bodyB=other, distance=0.0, physicsClientId=world.client
        ):
            deepest = max(deepest, -float(cp[8]))
    return deepest


def lift_clear(world: World, body: int, others: list[int], config: ExecutionConfig) -> float:
    """Raise ``body`` until it penetrates nothing by more than ``config.penetration_m``; the
    lift, m."""
    start = world.pose(body)
    lift = 0.0
    while penetration_m(world, body, others) > config.penetration_m and lift < config.max_lift_m:
        lift += config.lift_step_m
        world.set_pose(body, Pose.from_arrays(start.p + [0.0, 0.0, lift], start.quat_xyzw))
    return lift


def settle(world: World, bodies: list[int], config: ExecutionConfig) -> int:
    """Step until the ``bodies`` are at rest (see :class:`ExecutionConfig`); the steps taken."""
    dt = config.physics.timestep_s
    chunk = 6
    need = max(1, int(round(config.settle_run_s / dt / chunk)))
    min_steps = int(round(config.settle_min_s / dt))
    max_steps = int(round(config.settle_max_s / dt))
    steps, still = 0, 0
    while steps < max_steps:
        world.step(chunk)
        steps += chunk
        slow = True
        for b in bodies:
            v, w = world.velocity(b)
            if (
                np.linalg.norm(v) > config.settle_speed_m_s
                or np.linalg.norm(w) > config.settle_angular_rad_s
            ):
                slow = False
                break
        still = still + 1 if slow else 0
        if steps >= min_steps and still >= need:
            break
    return steps


# ---------------------------------------------------------------------------------------------
# Closed loop: the belief world and the re-planned placement


def _feasible_config(plan: Plan) -> FeasibleConfig:
    """The plan's own feasible-test settings (from its parameters), else the defaults."""
    stored = plan.parameters.get("planner", {}).get("feasible", {}) if plan.parameters else {}
    known = {f.name for f in fields(FeasibleConfig)}
    kw = {
        k: (tuple(v) if isinstance(v, list) else v) for k, v in (stored or {}).items() if k in known
    }
    try:
        return FeasibleConfig(**kw)
    except (TypeError, ValueError):
        return FeasibleConfig()


def _support_config(plan: Plan) -> SupportConfig:
    """The plan's own support-polygon settings (``parameters.planner.support``), else the
    defaults.

    Raises:
        DrystackError: the recorded settings name an unknown field, a method or surface
            drystack does not have, or a value not of its field's type (one line, naming it).
    """
    planner = plan.parameters.get("planner") if isinstance(plan.parameters, dict) else None
    if not isinstance(planner, dict) or "support" not in planner:
        return SupportConfig()
    return config_from_record(
        SupportConfig,
        planner["support"],
        "parameters.planner.support",
        positive=("gap_m", "candidate_faces"),
        non_negative=("face_samples",),
        choices={"method": SUPPORT_METHODS, "surface": SUPPORT_SURFACES},
    )


def target_of(plan: Plan) -> Wall | Tower | None:
    """The plan's target as an object (None for a target drystack does not know)."""
    t = dict(plan.target or {})
    kind = t.pop("type", None)
    cls = {"wall": Wall, "tower": Tower}.get(kind)
    if cls is None:
        return None
    known = {f.name for f in fields(cls)}
    if cls is Wall:
        # a plan written before tight joints existed was planned with stones released by their
        # CoM: re-planning it must not lay its stones tight
        t.setdefault("joint_m", None)
    try:
        return cls(**{k: v for k, v in t.items() if k in known})
    except (TypeError, ValueError):
        return cls()


@dataclass
class _Built:
    """A stone in the execution world: its body, the real stone's offset, its plan step."""

    body: int
    offset: Pose
    step: Step
    intended: Pose


class _Replanner:
    """Re-plans one placement against the observed structure (see the module's docstring)."""

    def __init__(self, plan: Plan, config: ReplanConfig, physics: PhysicsConfig):
        self.plan = plan
        self.config = config
        self.physics = physics
        self.feasible = _feasible_config(plan)
        self.support = _support_config(plan)
        self.target = target_of(plan)
        planner = plan.parameters.get("planner", {}) if plan.parameters else {}
        self.flat_tol = np.radians(float(planner.get("flat_tolerance_deg", 5.0)))
        self.max_slope = np.radians(float(planner.get("max_top_slope_deg", 15.0)))

    def replan(
        self,
        step: Step,
        observed: list[tuple[Step, Pose]],
        rng: np.random.Generator,
    ) -> tuple[Pose | None, int]:
        """The re-planned pose of ``step``'s stone on the ``observed`` structure (the placed
        steps and their observed poses, in order), and how many candidates were dropped."""
        tried = 0
        for scale in (1.0, self.config.widen_factor):
            found, n = self._search(step, observed, rng, scale)
            tried += n
            if found is not None:
                return found, tried
        return None, tried

    def keeps(
        self,
        step: Step,
        observed: list[tuple[Step, Pose]],
        config: ExecutionConfig,
        release_height_m: float,
    ) -> bool:
        """Whether ``step``'s stone, placed at its planned pose on the ``observed`` structure as
        the execution places it (released ``release_height_m`` above it, raised clear, let
        settle), is a success there by :func:`classify` (see :class:`ReplanConfig`,
        ``keep_planned``)."""
        stone = self.plan.stones[step.stone]
        with World(self.physics) as world:
            bodies = self._rebuild(world, observed)
            before = {b: world.pose(b) for b in bodies}
            p = step.pose
            body = world.add_stone(
                stone, Pose.from_arrays(p.p + [0.0, 0.0, release_height_m], p.quat_xyzw)
            )
            lift_clear(world, body, bodies, config)
            settle(world, [*bodies, body], config)
            return judge(world, body, p, before, config)[0] == "success"

    def _search(self, step, observed, rng, scale: float) -> tuple[Pose | None, int]:
        cfg = self.config
        half, pitch = cfg.half_size_m * scale, cfg.grid_step_m * scale
        stone = self.plan.stones[step.stone]
        with World(self.physics) as world:
            bodies = self._rebuild(world, observed)
            body = world.body(stone)
            planned_of = {s.stone: s.pose for s, _ in observed}
            now = {s.stone: world.pose(b) for (s, _), b in zip(observed, bodies)}
            centre = step.pose.p[:2] + self._shift(step, observed, planned_of, now)
            n = int(np.floor(2 * half / pitch + 1e-9)) + 1
            axis = np.linspace(-half, half, n) if n > 1 else np.zeros(1)
            grid = [centre + np.array([dx, dy]) for dx in axis for dy in axis]
            rotations = [
                Rotation.from_euler("z", np.radians(d * scale)) * step.pose.rotation
                for d in cfg.yaw_offsets_deg
            ]
            starts = [
                release_pose(world, stone, xy, r, self.feasible.clearance_m)
                for xy in grid
                for r in rotations
            ]
            placed = self._placed_records(world, observed, bodies)
            poses = evaluate_starts(world, stone, starts, self.feasible).poses
            state = world.save_state()
            try:
                candidates, context, policy = self._candidates(world, stone, step, poses, placed)
                pool = list(candidates)
                decision = policy.choose(pool, context, rng)
                for _ in range(cfg.max_commits):
                    if decision.index is None:
                        break
                    chosen = pool[decision.index]
                    if self._stands(world, state, body, bodies, chosen.pose):
                        return chosen.pose.pose, len(starts)
                    pool.pop(decision.index)
                    decision = policy.choose(pool, context, rng)
                return None, len(starts)
            finally:
                world.remove_state(state)

    def _rebuild(self, world: World, observed: list[tuple[Step, Pose]]) -> list[int]:
        """The observed structure from the planner's stone models: each stone added at its
        observed pose (raised clear of what is below), the whole let settle."""
        for s in self.plan.stones.values():
            world.body(s)
        bodies: list[int] = []
        lift_cfg = ExecutionConfig(physics=self.physics)
        for st, pose in observed:
            b = world.add_stone(self.plan.stones[st.stone], pose)
            lift_clear(world, b, bodies, lift_cfg)
            bodies.append(b)
        world.step(int(round(self.config.belief_settle_s / self.physics.timestep_s)))
        return bodies

    def _shift(self, step, observed, planned_of, now) -> np.ndarray:
        """Median horizontal displacement (now - planned) of the stones within
        ``support_radius_m`` of the planned position and below it."""
        moves = [
            (now[s.stone].p - planned_of[s.stone].p)[:2]
            for s, _ in observed
            if s.pose.p[2] < step.pose.p[2]
            and np.linalg.norm(s.pose.p[:2] - step.pose.p[:2]) <= self.config.support_radius_m
        ]
        return np.median(np.array(moves), axis=0) if moves else np.zeros(2)

    def _placed_records(self, world, observed, bodies) -> dict[int, PlacedStone]:
        out = {}
        for (st, _), b in zip(observed, bodies):
            out[b] = PlacedStone.at(b, world.stone_of(b), world.pose(b), st.course, st.role)
        return out

    def _candidates(self, world, stone, step, poses, placed):
        placed_com = {b: np.array(p.com) for b, p in placed.items()}
        last = list(placed.values())[-1] if placed else None
        target = self.target
        out = []
        if isinstance(target, Tower):
            for fp in poses:
                if not target.admits(fp, last, world.ground):
                    continue
                feats = pose_features(
                    stone,
                    fp,
                    ground=world.ground,
                    placed_com=placed_com,
                    previous_com=target.base if last is None else np.array(last.com),
                    support=self.support,
                    world=world,
                )
                out.append(Candidate(fp, feats, True))
            return out, PlacementContext(role="tower", course=step.course), TowerFilter()
        wall = target if isinstance(target, Wall) else Wall()
        hull = np.vstack(stone.parts)
        course = [p for p in placed.values() if p.course == step.course]
        for fp in poses:
            world_hull = fp.pose.apply(hull)
            if not wall.admits(fp, world_hull, step.course, placed, world.ground):
                continue
            x = fp.pose.position[0]
            left = max((p for p in course if p.com[0] < x), key=lambda p: p.com[0], default=None)
            right = min((p for p in course if p.com[0] >= x), key=lambda p: p.com[0], default=None)
            feats = pose_features(
                stone,
                fp,
                ground=world.ground,
                placed_com=placed_com,
                previous_com=None if last is None else np.array(last.com),
                left_com=None if left is None else np.array(left.com),
                right_com=None if right is None else np.array(right.com),
                support=self.support,
                world=world,
            )
            inward = wall.top_is_inward(
                feats.top_normal,
                feats.top_slope_rad,
                feats.com,
                step.role,
                self.flat_tol,
                self.max_slope,
            )
            out.append(Candidate(fp, feats, inward))
        context = PlacementContext(
            role=step.role,
            course=step.course,
            corner_heights_m=tuple(p.com[2] for p in course if p.role == "corner"),
        )
        return out, context, WallFilter()

    def _stands(self, world, state, body, bodies, fp: FeasiblePose) -> bool:
        """Replay the chosen drop, let the structure stand ``commit_s``; True when no stone
        moved more than ``commit_tolerance_m``. Leaves the world in ``state``."""
        try:
            world.restore_state(state)
            place(world, world.stone_of(body), fp, self.feasible)  # an exact replay
            start = {b: world.pose(b) for b in [*bodies, body]}
            world.step(int(round(self.config.commit_s / self.physics.timestep_s)))
            return all(
                translation_distance(p, world.pose(b)) <= self.config.commit_tolerance_m
                for b, p in start.items()
            )
        finally:
            world.set_static(body, True)
            world.restore_state(state)


# ---------------------------------------------------------------------------------------------
# One trial


def trial_rngs(seed: int, trial: int) -> dict[str, np.random.Generator]:
    """Independent streams of one trial: ``stones`` (reality gap), ``steps`` (pose errors),
    ``observe`` and ``replan`` (closed loop only), so that open and closed loop meet the same
    errors."""
    children = np.random.SeedSequence([int(seed), int(trial)]).spawn(4)
    return {
        name: np.random.default_rng(c)
        for name, c in zip(("stones", "steps", "observe", "replan"), children)
    }


def execute_trial(
    plan: Plan,
    errors: ErrorModel,
    config: ExecutionConfig = ExecutionConfig(),
    seed: int = 0,
    trial: int = 0,
    closed_loop: bool = False,
    replan: ReplanConfig = ReplanConfig(),
    on_step: Callable[[int, int], None] | None = None,
    frames: list | None = None,
    arm=None,
    on_frame: Callable[[World], None] | None = None,
    programs: list | None = None,
) -> TrialResult:
    """Execute ``plan`` once in a fresh world (see the module's docstring).

    Args:
        on_step: called with (steps done, steps) after each placement.
        frames: if given, a list that receives, after each placement, the (stone, pose, course)
            of every stone in the world (for drawing the execution).
        arm: an :class:`~drystack.arm.ArmConfig`: a simulated Panda picks each stone from a
            pick-up area and places it (see :mod:`drystack.arm`); None: the stone is put at its
            release pose directly.
        on_frame: with ``arm``, called with the world every ``arm.frame_every_steps`` steps.
        programs: with ``arm``, one recorded :class:`~drystack.arm.PickAndPlace` per step (a
            sequence file's, :mod:`drystack.exports.sequence`) that the arm replays as it is.
    """
    t0 = time.perf_counter()
    rngs = trial_rngs(seed, trial)
    reals = {sid: real_stone(s, errors, rngs["stones"]) for sid, s in plan.stones.items()}
    draws = [draw_step(errors, rngs["steps"]) for _ in plan.steps]
    replanner = _Replanner(plan, replan, config.physics) if closed_loop else None
    results: list[StepResult] = []
    with World(config.physics) as world:
        for sid in plan.stones:
            world.body(reals[sid][0])
        built: list[_Built] = []
        robot = None
        if arm is not None:
            from drystack.arm import Arm

            centre = np.mean([s.pose.p[:2] for s in plan.steps], axis=0)
            robot = Arm(world, centre, arm, None if on_frame is None else lambda: on_frame(world))
        for k, step in enumerate(plan.steps):
            stone, offset = reals[step.stone]
            intended, how, tried = step.pose, "planned", 0
            if replanner is not None and built:
                observed = [
                    (
                        b.step,
                        _observe(
                            world.pose(b.body).multiply(b.offset.inverse()), replan, rngs["observe"]
                        ),
                    )
                    for b in built
                ]
                if replan.keep_planned and replanner.keeps(
                    step, observed, config, errors.release_height_m
                ):
                    how = "kept"
                else:
                    found, tried = replanner.replan(step, observed, rngs["replan"])
                    intended, how = (
                        (found, "replanned") if found is not None else (step.pose, "fallback")
                    )
                    if how == "fallback" and replan.set_aside:
                        results.append(
                            StepResult(
                                k,
                                step.stone,
                                step.course,
                                "set_aside",
                                displacement_m=0.0,
                                rotation_rad=0.0,
                                moved_others=0,
                                lift_m=0.0,
                                replan="set_aside",
                                replan_candidates=tried,
                            )
                        )
                        if on_step is not None:
                            on_step(k + 1, len(plan.steps))
                        continue
            others = [b.body for b in built]
            before = {b: world.pose(b) for b in others}
            aim = executed_pose(intended, draws[k])
            body = world.body(stone)
            release = aim.multiply(offset)
            touched, depth = 0, 0.0
            if robot is not None:
                program = None
                if programs is not None:  # the real stone waits where the program has its model
                    program = replace(programs[k], pick=programs[k].pick.multiply(offset))
                log = robot.place(
                    stone,
                    body,
                    release,
                    errors.release_height_m,
                    {b: s.step.stone for b, s in zip(others, built)},
                    program,
                )
                lift = 0.0
                touched, depth = len(log.touched), log.max_penetration_m
            else:
                release = Pose.from_arrays(
                    release.p + [0.0, 0.0, errors.release_height_m], release.quat_xyzw
                )
                world.add_stone(stone, release)
                lift = lift_clear(world, body, others, config)
            settle(world, [*others, body], config)
            outcome, d, a, moved = judge(world, body, intended, before, config, offset)
            results.append(
                StepResult(
                    k,
                    step.stone,
                    step.course,
                    outcome,
                    d,
                    a,
                    moved,
                    lift + errors.release_height_m,
                    how,
                    tried,
                    translation_distance(intended, step.pose),
                    touched,
                    depth,
                )
            )
            built.append(_Built(body, offset, step, intended))
            if frames is not None:
                frames.append(
                    [
                        (
                            plan.stones[b.step.stone],
                            world.pose(b.body).multiply(b.offset.inverse()),
                            b.step.course,
                        )
                        for b in built
                    ]
                )
            if on_step is not None:
                on_step(k + 1, len(plan.steps))
        in_place = sum(
            judge(world, b.body, b.intended, {}, config, b.offset)[0] == "success" for b in built
        )
    return TrialResult(trial, tuple(results), time.perf_counter() - t0, in_place)


def _observe(true_pose: Pose, config: ReplanConfig, rng: np.random.Generator) -> Pose:
    """The true pose seen through the observation error."""
    t = rng.normal(0.0, config.observe_translation_sd_m, 3)
    r = _small_rotation(rng, np.radians(config.observe_rotation_sd_deg))
    return Pose.from_rotation(true_pose.p + t, r * true_pose.rotation)


# ---------------------------------------------------------------------------------------------
# Many trials and their summary


@dataclass(frozen=True)
class ExecutionReport:
    """Trials of one plan in one mode (``open-loop`` or ``closed-loop``)."""

    plan: str
    target: str
    mode: str
    seed: int
    errors: ErrorModel
    config: ExecutionConfig
    replan: ReplanConfig | None
    trials: tuple[TrialResult, ...]
    arm: dict | None = None

    @property
    def by(self) -> str:
        """Rows are courses for walls (Table 3) and stones for towers (Table 2)."""
        return "stone" if self.target == "tower" else "course"

    def groups(self) -> list[dict]:
        return group_rates([self], self.by)

    def to_json(self) -> dict:
        return {
            "format": EXECUTION_FORMAT,
            "plan": self.plan,
            "target": self.target,
            "mode": self.mode,
            "seed": self.seed,
            "trials": len(self.trials),
            "errors": self.errors.to_json(),
            "config": self.config.to_json(),
            "replan": self.replan.to_json() if self.replan else None,
            "arm": self.arm,
            "by": self.by,
            "groups": self.groups(),
            "summary": summary(self.trials),
            "trial_results": [t.to_json() for t in self.trials],
        }


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score 95 % interval of a proportion k / n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def group_rates(reports: list[ExecutionReport], by: str) -> list[dict]:
    """Per course (``by = "course"``) or per stone index (``"stone"``), pooled over the reports'
    trials: placements and the rate of each outcome, with Wilson 95 % intervals."""
    counts: dict[int, dict[str, int]] = {}
    for rep in reports:
        for t in rep.trials:
            for s in t.steps:
                key = s.course if by == "course" else s.index
                c = counts.setdefault(key, dict.fromkeys(OUTCOMES, 0))
                c[s.outcome] += 1
    rows = []
    for key in sorted(counts):
        c = counts[key]
        n = sum(c.values())
        row = {by: key + 1, "placements": n}
        for o in OUTCOMES:
            row[o] = c[o] / n if n else 0.0
            row[f"{o}_ci95"] = list(wilson(c[o], n))
        rows.append(row)
    return rows


def summary(trials) -> dict:
    steps = [s for t in trials for s in t.steps]
    n = len(steps)
    return {
        "trials": len(trials),
        "trials_without_collapse": sum(not t.collapsed for t in trials),
        "placements": n,
        **{f"{o}_rate": (sum(s.outcome == o for s in steps) / n if n else 0.0) for o in OUTCOMES},
        "replanned": sum(s.replan == "replanned" for s in steps),
        "kept": sum(s.replan == "kept" for s in steps),
        "fallback": sum(s.replan == "fallback" for s in steps),
        "set_aside": sum(s.replan == "set_aside" for s in steps),
        "mean_in_place": float(np.mean([t.in_place for t in trials])) if trials else 0.0,
        "arm_touched_placements": sum(s.arm_touched > 0 for s in steps),
        "arm_max_penetration_m": max((s.arm_penetration_m for s in steps), default=0.0),
        "seconds": sum(t.seconds for t in trials),
    }


def execute(
    plan: Plan,
    errors: ErrorModel = ErrorModel(),
    config: ExecutionConfig = ExecutionConfig(),
    trials: int = 10,
    seed: int = 0,
    closed_loop: bool = False,
    replan: ReplanConfig = ReplanConfig(),
    plan_name: str = "plan",
    progress: Callable[[int, int], None] | None = None,
    arm=None,
    programs: list | None = None,
) -> ExecutionReport:
    """Execute ``plan`` ``trials`` times (trial k draws its errors from (seed, k)).

    Raises:
        DrystackError: the plan has no steps.
    """
    if not plan.steps:
        raise DrystackError(f"{plan_name}: the plan has no steps")
    total = trials * len(plan.steps)
    results = []
    for t in range(trials):
        done = t * len(plan.steps)
        results.append(
            execute_trial(
                plan,
                errors,
                config,
                seed,
                t,
                closed_loop,
                replan,
                on_step=None if progress is None else (lambda d, n, b=done: progress(b + d, total)),
                arm=arm,
                programs=programs,
            )
        )
    kind = str((plan.target or {}).get("type", "wall"))
    return ExecutionReport(
        plan_name,
        kind,
        "closed-loop" if closed_loop else "open-loop",
        seed,
        errors,
        config,
        replan if closed_loop else None,
        tuple(results),
        arm.to_json() if arm is not None else None,
    )


# ---------------------------------------------------------------------------------------------
# Tables (the layouts of the paper's Tables 2 and 3)

PAPER_TABLE3 = {
    "poor_placement": (0.14, 0.18, 0.29, 0.48),
    "collapse": (0.0, 0.04, 0.07, 0.05),
    "walls_without_collapse": (7, 13),
}
LABELS = {
    "success": "Success",
    "poor_placement": "Poor placement",
    "collapse": "Structure collapse",
    "set_aside": "Set aside",
}


def _pct(rate: float, ci=None) -> str:
    if ci is None:
        return f"{rate:.2f}"
    return f"{rate:.2f} ({ci[0]:.2f}-{ci[1]:.2f})"


def course_table(groups: list[dict], paper: bool = True, label: str = "") -> list[str]:
    """Table 3's layout: a column per course, a row per outcome (rate and Wilson 95 % CI), and
    the paper's rows beside ours."""
    n = len(groups)
    head = (
        "| "
        + (label or "rate")
        + " | "
        + " | ".join(f"Course {g['course']}" for g in groups)
        + " |"
    )
    lines = [head, "|---" * (n + 1) + "|"]
    lines.append("| placements | " + " | ".join(str(g["placements"]) for g in groups) + " |")
    shown = ("poor_placement", "collapse", "success")
    if any(g["set_aside"] for g in groups):
        shown += ("set_aside",)
    for o in shown:
        lines.append(
            f"| {LABELS[o]} | " + " | ".join(_pct(g[o], g[f"{o}_ci95"]) for g in groups) + " |"
        )
        if paper and o in PAPER_TABLE3:
            ref = PAPER_TABLE3[o]
            lines.append(
                f"| {LABELS[o]}, paper | "
                + " | ".join(
                    f"{ref[g['course'] - 1]:.2f}" if g["course"] <= 4 else "-" for g in groups
                )
                + " |"
            )
    return lines


def stone_table(groups: list[dict], label: str = "") -> list[str]:
    """Per stone of a tower: placements and outcome rates (Table 2's rows)."""
    shown = OUTCOMES if any(g["set_aside"] for g in groups) else OUTCOMES[:3]
    head = ["success", "poor placement (drops)", "collapse", "set aside"][: len(shown)]
    lines = [
        f"| {label or 'stone'} | placements | " + " | ".join(head) + " |",
        "|---" * (len(shown) + 2) + "|",
    ]
    for g in groups:
        lines.append(
            f"| {_ordinal(g['stone'])} | {g['placements']} | "
            + " | ".join(_pct(g[o], g[f"{o}_ci95"]) for o in shown)
            + " |"
        )
    return lines


def trial_grid(report: ExecutionReport, limit: int = 12) -> list[str]:
    """Table 2's grid: a column per trial, a row per stone; ✓ success, × poor placement (the
    stone drops or is off its pose), C structure collapse, - set aside (closed loop)."""
    trials = report.trials[:limit]
    mark = {"success": "✓", "poor_placement": "×", "collapse": "C", "set_aside": "-"}
    n = max((len(t.steps) for t in trials), default=0)
    lines = [
        "| stone | " + " | ".join(f"trial {t.trial + 1}" for t in trials) + " |",
        "|---" * (len(trials) + 1) + "|",
    ]
    for k in range(n):
        cells = [mark[t.steps[k].outcome] if k < len(t.steps) else "∅" for t in trials]
        lines.append(f"| {_ordinal(k + 1)} | " + " | ".join(cells) + " |")
    return lines


def _ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


def markdown(report: ExecutionReport, command: str = "") -> str:
    """The Markdown report of one ``drystack execute`` run."""
    s = summary(report.trials)
    e = report.errors
    lines = [
        f"### Execution of {report.plan} ({report.target}, {report.mode}, {s['trials']} trials, seed {report.seed})",
        "",
    ]
    if report.by == "course":
        lines += course_table(report.groups())
    else:
        lines += stone_table(report.groups())
        lines += ["", *trial_grid(report)]
    lines += [
        "",
        f"{s['trials_without_collapse']} of {s['trials']} executions without collapse"
        + (
            f" (the paper: {PAPER_TABLE3['walls_without_collapse'][0]} of {PAPER_TABLE3['walls_without_collapse'][1]} walls)."
            if report.target != "tower"
            else "."
        ),
        "",
        "Errors: " + describe_errors(e) + f". Tolerance {report.config.tolerance_m * 1000:g} mm / "
        f"{report.config.tolerance_deg:g} deg; collapse: {report.config.collapse_min_moved} or more placed stones moved. "
        "Rates with Wilson 95 % intervals.",
    ]
    if report.arm:
        lines += [
            "",
            f"Arm (simulated Panda): it touched placed stones in {s['arm_touched_placements']} of "
            f"{s['placements']} placements; deepest arm-stone penetration "
            f"{s['arm_max_penetration_m'] * 1000:.2f} mm.",
        ]
    if command:
        lines += ["", f"Command: `{command}`"]
    return "\n".join(lines) + "\n"


def describe_errors(e: ErrorModel) -> str:
    if e.is_zero:
        return "none"
    det = {
        "none": "no detection error",
        "gaussian": f"detection {e.detection_translation_sd_m * 1000:g} mm / {e.detection_rotation_sd_deg:g} deg s.d. per axis",
        "empirical": f"detection errors drawn from {len(e.detection_samples)} perception-benchmark detections",
    }[e.detection]
    return (
        f"{det}; grasp/placement {e.placement_translation_sd_m * 1000:g} mm / {e.placement_rotation_sd_deg:g} deg s.d. per axis; "
        f"release {e.release_height_m * 1000:g} mm up; friction and mass s.d. {100 * e.friction_sd:g} % / {100 * e.mass_sd:g} %; "
        f"mesh noise {e.mesh_noise_m * 1000:g} mm r.m.s."
    )


def paired_mean_difference(
    a: list[float], b: list[float], resamples: int = 4000, seed: int = 0
) -> dict:
    """Mean of ``a`` minus mean of ``b``, paired by index, with a 95 % percentile bootstrap
    interval."""
    if len(a) != len(b) or not a:
        raise ValueError("paired values needed")
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    idx = np.random.default_rng(seed).integers(0, len(d), size=(resamples, len(d)))
    lo, hi = np.percentile(d[idx].mean(1), [2.5, 97.5])
    return {
        "mean_a": float(np.mean(a)),
        "mean_b": float(np.mean(b)),
        "difference": float(d.mean()),
        "ci95": [float(lo), float(hi)],
        "trials": len(d),
    }


def paired_difference(
    a: list[TrialResult],
    b: list[TrialResult],
    outcome: str = "collapse",
    resamples: int = 4000,
    seed: int = 0,
) -> dict:
    """Rate of ``outcome`` in ``a`` minus in ``b``, trials paired (same index, same error draws),
    with a 95 % percentile bootstrap interval over trials."""
    if len(a) != len(b) or not a:
        raise ValueError("paired trials needed")
    ka = np.array([sum(s.outcome == outcome for s in t.steps) for t in a], dtype=float)
    kb = np.array([sum(s.outcome == outcome for s in t.steps) for t in b], dtype=float)
    na = np.array([len(t.steps) for t in a], dtype=float)
    nb = np.array([len(t.steps) for t in b], dtype=float)
    diff = ka.sum() / na.sum() - kb.sum() / nb.sum()
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(a), size=(resamples, len(a)))
    boot = ka[idx].sum(1) / na[idx].sum(1) - kb[idx].sum(1) / nb[idx].sum(1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return {
        "outcome": outcome,
        "rate_a": ka.sum() / na.sum(),
        "rate_b": kb.sum() / nb.sum(),
        "difference": float(diff),
        "ci95": [float(lo), float(hi)],
        "trials": len(a),
    }
