"""Feasible poses (Algorithm 1, Section 3.2.1): drop a stone on the structure, keep where it stays.

For each position of a grid over a region of the structure's top surface and each of N sampled
orientations, the stone is released just above the structure, stepped until it has three
contacts, stopped, and stepped until it is stable; the settled pose is kept when it is within a
distance (and angle) of the release pose. The structure's saved state is restored before every
candidate, because a drop disturbs it (DESIGN.md: a stone moves > 1 mm in 21 % of drops at 5
placed stones).

Beyond the paper, and each a parameter: a rest check (the stone must stay put for a further hold
time; 33-54 % of "settled" stones were still moving here), a limit on how much the drop may move
the structure, and an early exit once a stone is far outside the acceptance distance.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from drystack.geometry import (
    Pose,
    exact_matmul,
    random_rotations,
    rotation_angle,
    translation_distance,
)
from drystack.physics import Contact, World
from drystack.stones import Stone

if TYPE_CHECKING:
    from drystack.parallel import CandidatePool


DYNAMICS = ("full", "local", "frozen")
"""The placed stones simulated while a candidate settles (:class:`FeasibleConfig`)."""


@dataclass(frozen=True)
class FeasibleConfig:
    """Parameters of Algorithm 1, units in the names.

    ``sampler`` chooses the orientations: ``uniform`` on SO(3) (the paper) or ``flat`` (the
    stone's thinnest extent vertical, a random yaw and a tilt of ``flat_tilt_deg`` s.d.).
    ``hold_steps = 0``, ``max_structure_shift_m = max_structure_rotation_deg = inf`` and
    ``early_exit_factor = inf`` give the paper's test exactly.

    ``dynamics = "local"`` simulates, while a candidate settles, only the placed stones it can
    affect: those whose bounding box meets the stone's bounding box at release grown by
    ``local_reach_m`` sideways and downward (as far as an accepted stone can travel) and, with
    ``local_supports``, the stones those touch. The rest of the structure is static, so the cost
    of a candidate depends on its neighbourhood, not on the size of the structure. ``full``
    simulates every placed stone (the paper). ``frozen`` (beyond the paper) simulates none: the
    candidate settles on a static structure, and whether the structure then bears it is left
    to the planner's commit checks, which stand the whole structure dynamic (nothing placed
    moves, so ``max_structure_shift_m`` and ``max_structure_rotation_deg`` reject nothing).

    ``release_heights``: how the release height reads the structure under the stone. ``rays``
    casts the engine's rays (about 200 a candidate, some 50-110 us each on the generated
    stones' hulls); ``hulls`` (beyond the paper) intersects vertical lines with the placed
    stones' convex parts in numpy, once per run, each part grown by the engine's collision
    margin (:data:`HULL_MARGIN_M`) as the rays see it over a level face: about a tenth of the
    cost. The two differ at a stone's edges. The rays (the engine casts them as a sub-simplex
    convex cast) meet a stone up to ~1.7 mm outside its grown hull beside steep faces, so a
    line there can read a stone lower by its whole height; and faces grown flat meet above the
    engine's rounded margin at sharp edges and points, so there the hulls read higher (0.35 mm
    in a scene of shale stones, 6 mm over the point of a steep pyramid). A release height is
    the highest of some 200 lines under the stone: over a planned wall (150 random releases of
    three stones) they were 0.06 mm lower than the rays' at the median, 1.5 mm lower at worst
    and at most 0.05 mm higher. Only Algorithm 1's release heights read it; the tower planner's
    local search and execution's corrected releases read the rays.
    """

    grid_step_m: float = 0.01
    orientations_per_position: int = 8
    sampler: str = "uniform"
    flat_tilt_deg: float = 10.0
    flat_yaw_deg: float = 0.0
    flat_yaw_spread_deg: float = 180.0
    clearance_m: float = 0.003
    min_contacts: int = 3
    max_drop_steps: int = 240
    settle_speed_m_s: float = 0.005
    settle_angular_rad_s: float = 0.05
    settle_run_steps: int = 10
    max_settle_steps: int = 480
    hold_steps: int = 120
    hold_drift_m: float = 0.002
    hold_rotation_deg: float = 2.0
    accept_distance_m: float = 0.03
    accept_angle_deg: float = 45.0
    contact_steps: int = 10
    max_structure_shift_m: float = 0.005
    max_structure_rotation_deg: float = 3.0
    early_exit_factor: float = 2.0
    dynamics: str = "full"
    local_reach_m: float = 0.03
    local_supports: bool = True
    release_heights: str = "rays"

    RETIRED = {"reseed": False, "screen_factor": 1, "screen_gap_m": 0.004, "screen_grid_m": 0.002}
    """The settings retired in issue 43 (a release once more where a candidate came to rest,
    and a screen of the orientations by the support they promise; git tag ``lab-2026-12``),
    each at the value that turned it off. The records of these settings held them (the wall
    planner's ``reseed`` alone): :meth:`to_json` still writes them so that the records (a tower
    run's ``run.json``, the benchmarks' cache names hashed from them) stay what they were, and a
    settings file may hold them at these values (:func:`~drystack.records.settings_from_json`)."""

    STEP_FIELDS = (
        "max_drop_steps",
        "settle_run_steps",
        "max_settle_steps",
        "hold_steps",
        "contact_steps",
    )
    """The parameters counted in engine steps (of :attr:`PhysicsConfig.timestep_s
    <drystack.physics.PhysicsConfig.timestep_s>`, 1/240 s by default)."""

    def to_json(self) -> dict:
        return {**asdict(self), **self.RETIRED}

    def at_rate(self, factor: float) -> FeasibleConfig:
        """These settings for an engine stepped ``factor`` times as often: every step count
        times ``factor`` (rounded; a count above 0 stays above 0), so that each lasts as long."""
        if factor <= 0:
            raise ValueError("the step rate factor must be positive")
        scaled = {}
        for name in self.STEP_FIELDS:
            n = getattr(self, name)
            scaled[name] = max(1, int(round(n * factor))) if n > 0 else 0
        return replace(self, **scaled)

    def __post_init__(self):
        if self.sampler not in SAMPLERS:
            raise ValueError(
                f"unknown orientation sampler '{self.sampler}' (choose from {', '.join(SAMPLERS)})"
            )
        if self.dynamics not in DYNAMICS:
            raise ValueError(
                f"unknown dynamics '{self.dynamics}' (choose from {', '.join(DYNAMICS)})"
            )
        if self.grid_step_m <= 0 or self.orientations_per_position < 1:
            raise ValueError(
                "grid_step_m must be positive and orientations_per_position at least 1"
            )
        if self.release_heights not in ("rays", "hulls"):
            raise ValueError(
                f"unknown release_heights '{self.release_heights}' (choose from rays, hulls)"
            )


def at_engine_rate(config, hz: float, field: str = "feasible"):
    """``config``, a planner's settings (a frozen dataclass with ``physics`` and a
    :class:`FeasibleConfig` named ``field``: a wall's or a tower's), with the engine stepped at
    ``hz`` a second (240 by default): the timestep 1/``hz``, and the feasible test's step counts
    scaled so that each lasts as long as before (the settings in seconds stay as they are)."""
    if not hz > 0:
        raise ValueError("the engine's rate must be positive")
    factor = hz * config.physics.timestep_s
    return replace(
        config,
        physics=replace(config.physics, timestep_s=1.0 / hz),
        **{field: getattr(config, field).at_rate(factor)},
    )


@dataclass(frozen=True)
class Region:
    """An axis-aligned rectangle of the xy plane, m, over which release positions are spread.

    A grid position is where the stone's CoM is released, or, with ``edge`` (``min`` or
    ``max``), where the stone's end toward -x (``min``) or +x (``max``) is: the stone, however
    it is turned, is then released that far from a neighbour (a joint of known width). ``x_step_m``
    overrides the grid's pitch along x.
    """

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    edge: str | None = None
    x_step_m: float | None = None

    def __post_init__(self):
        if self.edge not in (None, "min", "max"):
            raise ValueError(f"unknown region edge '{self.edge}' (choose from min, max)")

    def grid(self, step_m: float) -> np.ndarray:
        """(n, 2) positions on a grid of pitch ``step_m`` (along x, the region's own if it has
        one), centred in the region."""
        x_step = self.x_step_m if self.x_step_m is not None else step_m
        axes = []
        for lo, hi, pitch in ((self.x_min, self.x_max, x_step), (self.y_min, self.y_max, step_m)):
            n = int(np.floor((hi - lo) / pitch + 1e-9)) + 1
            span = (n - 1) * pitch
            axes.append(lo + 0.5 * ((hi - lo) - span) + pitch * np.arange(n))
        gx, gy = np.meshgrid(axes[0], axes[1], indexing="ij")
        return np.stack([gx.ravel(), gy.ravel()], axis=1)

    @property
    def centre(self) -> np.ndarray:
        return np.array([0.5 * (self.x_min + self.x_max), 0.5 * (self.y_min + self.y_max)])


# ---------------------------------------------------------------------------------------------
# Orientation samplers: (rng, stone, n) -> n rotations of the stone frame


def sample_uniform(
    rng: np.random.Generator, stone: Stone, n: int, config: FeasibleConfig
) -> Rotation:
    """Uniform on SO(3), as in the paper."""
    return random_rotations(rng, n)


def sample_flat(rng: np.random.Generator, stone: Stone, n: int, config: FeasibleConfig) -> Rotation:
    """Thinnest extent vertical (either way up), a yaw, and a small random tilt.

    The axes are ranked by extent, not inertia: near-cubes otherwise stand on edge (DESIGN.md).
    The yaw turns the stone's longest axis to ``flat_yaw_deg`` +- ``flat_yaw_spread_deg``
    (uniform), either way round; a spread of 180 deg is a uniform yaw. A wall lays its stones
    along its length this way, as masons lay stretchers.
    """
    extent = stone.vertices.max(axis=0) - stone.vertices.min(axis=0)
    thin = int(np.argmin(extent))
    up = np.zeros(3)
    up[thin] = 1.0
    flips = rng.random(n) < 0.5
    spread = np.radians(min(config.flat_yaw_spread_deg, 180.0))
    yaw = (
        np.radians(config.flat_yaw_deg)
        + rng.uniform(-spread, spread, n)
        + np.pi * (rng.random(n) < 0.5)
    )

    tilt_axis = rng.uniform(0, 2 * np.pi, n)
    tilt = np.radians(config.flat_tilt_deg) * np.abs(rng.normal(size=n))
    base = Rotation.align_vectors([[0, 0, 1]], [up])[0]
    flip = Rotation.from_rotvec(np.outer(flips * np.pi, [1.0, 0.0, 0.0]))
    yaw_r = Rotation.from_euler("z", yaw[:, None])
    tilt_r = Rotation.from_rotvec(
        np.stack([np.cos(tilt_axis), np.sin(tilt_axis), np.zeros(n)], axis=1) * tilt[:, None]
    )
    return tilt_r * yaw_r * flip * base


def resting_orientations(stone: Stone) -> tuple[Rotation, np.ndarray]:
    """The stone's stable resting orientations on a plane and their probabilities (trimesh's
    quasi-static analysis of its convex hull about the CoM), most likely first."""
    import trimesh

    cached = _RESTING.get(stone.content_hash)
    if cached is None:
        hull = trimesh.convex.convex_hull(np.vstack(stone.parts))
        transforms, probs = trimesh.poses.compute_stable_poses(
            hull, center_mass=np.zeros(3), n_samples=1, threshold=0.0
        )
        probs = np.asarray(probs, dtype=float)
        cached = (Rotation.from_matrix(np.asarray(transforms)[:, :3, :3]), probs / probs.sum())
        _RESTING[stone.content_hash] = cached
    return cached


_RESTING: dict[str, tuple[Rotation, np.ndarray]] = {}


def sample_resting(
    rng: np.random.Generator, stone: Stone, n: int, config: FeasibleConfig
) -> Rotation:
    """A resting orientation of the stone's hull (drawn by its probability), then a yaw as in
    :func:`sample_flat`: the stone arrives on a face it can lie on."""
    rests, probs = resting_orientations(stone)
    pick = rng.choice(len(probs), size=n, p=probs)
    spread = np.radians(min(config.flat_yaw_spread_deg, 180.0))
    yaw = (
        np.radians(config.flat_yaw_deg)
        + rng.uniform(-spread, spread, n)
        + np.pi * (rng.random(n) < 0.5)
    )
    return Rotation.from_euler("z", yaw[:, None]) * rests[pick]


SAMPLERS: dict[str, Callable[[np.random.Generator, Stone, int, FeasibleConfig], Rotation]] = {
    "uniform": sample_uniform,
    "flat": sample_flat,
    "resting": sample_resting,
}


# ---------------------------------------------------------------------------------------------
# One candidate


@dataclass(frozen=True)
class Outcome:
    """What happened to one released candidate. ``reason`` is ``accepted`` or why it was not."""

    reason: str
    start: Pose
    pose: Pose
    steps: int
    contacts: tuple[Contact, ...] = ()
    touching: frozenset[int] = frozenset()
    kinetic_energy_j: float = 0.0
    structure_shift_m: float = 0.0
    settled: bool = False

    @property
    def accepted(self) -> bool:
        return self.reason == "accepted"


@dataclass(frozen=True)
class FeasiblePose:
    """A stable pose of a stone on the structure (an element of X_F).

    ``pose`` is the settled pose of the stone's CoM frame; ``contacts`` are the contact points
    gathered over ``contact_steps`` further steps (Section 3.2.2: the support polygon needs them);
    ``touching`` the bodies it rests on or against; ``index`` the candidate's number in its run,
    so that it can be replayed exactly.
    """

    stone_id: str
    index: int
    start: Pose
    pose: Pose
    contacts: tuple[Contact, ...]
    touching: frozenset[int]
    steps: int
    kinetic_energy_j: float
    structure_shift_m: float
    dynamic: frozenset[int] | None = None


def local_bodies(
    stone: Stone,
    start: Pose,
    config: FeasibleConfig,
    boxes: dict[int, tuple[np.ndarray, np.ndarray]],
    touching: dict[int, set[int]],
) -> frozenset[int]:
    """The placed stones a candidate released at ``start`` can affect (see
    :class:`FeasibleConfig`, ``dynamics``).

    Args:
        boxes: each placed stone's bounding box (min, max).
        touching: each placed stone's neighbours in contact.
    """
    hull = start.rotation.apply(np.vstack(stone.parts)) + start.p
    lo = hull.min(axis=0) - config.local_reach_m
    hi = hull.max(axis=0) + [config.local_reach_m, config.local_reach_m, 0.0]
    near = {b for b, (mn, mx) in boxes.items() if np.all(mx >= lo) and np.all(mn <= hi)}
    if config.local_supports:
        near |= {o for b in near for o in touching.get(b, ()) if o in boxes}
    return frozenset(near)


TOUCH_M = 0.001
"""Placed stones closer than this count as touching for :func:`structure_layout`."""


def structure_layout(
    world: World, body: int
) -> tuple[dict[int, tuple[np.ndarray, np.ndarray]], dict[int, set[int]]]:
    """The bounding boxes and neighbours (closer than :data:`TOUCH_M`) of the placed stones
    other than ``body``, from their shapes and poses alone."""
    placed = [b for b in world.placed() if b != body]
    return {b: world.aabb(b) for b in placed}, {b: world.near(b, TOUCH_M) for b in placed}


EARLY_EXIT_EVERY_S = 8 / 240
"""How often (s) a falling or settling candidate is checked for having gone beyond the early
exit's distance."""


def _moved_far(start: Pose, now: Pose, config: FeasibleConfig, factor: float) -> bool:
    return translation_distance(start, now) > factor * config.accept_distance_m or rotation_angle(
        start, now
    ) > factor * np.radians(config.accept_angle_deg)


def _is_slow(world: World, body: int, config: FeasibleConfig) -> bool:
    v, w = world.speeds(body)
    return v < config.settle_speed_m_s and w < config.settle_angular_rad_s


def drop_and_settle(
    world: World,
    body: int,
    start: Pose,
    config: FeasibleConfig,
    structure: dict[int, Pose] | None = None,
) -> Outcome:
    """Release ``body`` at ``start`` and run Algorithm 1's test on it (lines 5-19), plus the rest
    check. Leaves the world in the state the candidate ended in.

    Args:
        structure: poses of the other placed bodies before the drop, to measure how far the drop
            moved them.
    """
    world.set_pose(body, start)
    steps = 0

    def outcome(reason: str, **kw) -> Outcome:
        return Outcome(reason, start, world.pose(body), steps, **kw)

    # The early exit looks every 1/30 s (8 steps at the default 240 Hz).
    every = max(1, int(round(EARLY_EXIT_EVERY_S / world.config.timestep_s)))
    # Lines 6-8: fall until three contact points.
    while len(world.contacts(body)) < config.min_contacts:
        if steps >= config.max_drop_steps:
            return outcome("no_contact")
        world.step()
        steps += 1
        if (
            config.early_exit_factor < np.inf
            and steps % every == 0
            and _moved_far(start, world.pose(body), config, config.early_exit_factor)
        ):
            return outcome("moved")
    # Lines 9-11: stop it and step once.
    world.zero_velocity(body)
    world.step()
    steps += 1
    # Lines 12-14: until stable (slow for a run of steps), with a cap.
    run = 0
    settle = 0
    while run < config.settle_run_steps:
        if settle >= config.max_settle_steps:
            return outcome("unsettled")
        world.step()
        steps += 1
        settle += 1
        run = run + 1 if _is_slow(world, body, config) else 0
        if (
            config.early_exit_factor < np.inf
            and settle % every == 0
            and _moved_far(start, world.pose(body), config, config.early_exit_factor)
        ):
            return outcome("moved")
    # Line 15: close enough to where it was released?
    if _moved_far(start, world.pose(body), config, 1.0):
        return outcome("moved", settled=True)
    # Rest check: it must stay put for the hold time.
    if config.hold_steps > 0:
        held = world.pose(body)
        world.step(config.hold_steps)
        steps += config.hold_steps
        now = world.pose(body)
        if translation_distance(held, now) > config.hold_drift_m or rotation_angle(
            held, now
        ) > np.radians(config.hold_rotation_deg):
            return outcome("not_at_rest")
        if _moved_far(start, now, config, 1.0):
            return outcome("moved", settled=True)
    # Contacts over a few more steps (Section 3.2.2).
    contacts: list[Contact] = []
    for _ in range(config.contact_steps):
        world.step()
        steps += 1
        contacts.extend(world.contacts(body))
    touching = frozenset(c.other for c in contacts)
    shift, turn = 0.0, 0.0
    for b, p in (structure or {}).items():
        now = world.pose(b)
        shift = max(shift, translation_distance(p, now))
        turn = max(turn, rotation_angle(p, now))
    ke = world.kinetic_energy(body)
    if shift > config.max_structure_shift_m or turn > np.radians(config.max_structure_rotation_deg):
        return outcome(
            "disturbed",
            contacts=tuple(contacts),
            touching=touching,
            kinetic_energy_j=ke,
            structure_shift_m=shift,
        )
    return outcome(
        "accepted",
        contacts=tuple(contacts),
        touching=touching,
        kinetic_energy_j=ke,
        structure_shift_m=shift,
    )


# ---------------------------------------------------------------------------------------------
# A whole run of Algorithm 1


@dataclass
class FeasibleRun:
    """The result of Algorithm 1 for one stone: the feasible set X_F and how the rest failed."""

    stone_id: str
    poses: list[FeasiblePose]
    starts: list[Pose]
    reasons: Counter = field(default_factory=Counter)
    steps: int = 0
    seconds: float = 0.0
    settled: list[tuple[int, Pose]] = field(default_factory=list)
    """Candidates that came to rest too far from their release ("moved"): index, pose."""

    @property
    def tried(self) -> int:
        return len(self.starts)

    @property
    def acceptance(self) -> float:
        return len(self.poses) / self.tried if self.tried else 0.0


def release_poses(
    world: World, stone: Stone, region: Region, config: FeasibleConfig, rng: np.random.Generator
) -> list[Pose]:
    """Line 1 of Algorithm 1 and the orientations: a release pose per grid position and sample.

    The height puts the rotated stone ``clearance_m`` above the structure where they are
    closest: for points spread over the lower half of the stone's surface, the structure's
    height under each point (a vertical ray) less the point's height below the CoM; the largest
    of these plus the clearance. The stone then meets the structure after a short fall, wherever the structure is
    uneven, instead of dropping onto its highest point. Must be called with the stone parked.
    """
    grid = region.grid(config.grid_step_m)
    n = config.orientations_per_position
    rotations = SAMPLERS[config.sampler](rng, stone, len(grid) * n, config)
    xy = np.repeat(grid, n, axis=0)
    if region.edge is not None:  # grid x is where the turned stone's end goes, not its CoM
        lo, hi = _x_extents(rotations, np.vstack(stone.parts))
        xy[:, 0] -= lo if region.edge == "min" else hi
    heights = _release_heights(world, config)
    return [
        release_pose(world, stone, xy[k], rotations[k], config.clearance_m, heights)
        for k in range(len(xy))
    ]


def _x_extents(rotations: Rotation, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The least and greatest x (n,) of ``points`` (m, 3) turned by each of ``rotations`` (one
    ``apply`` each: a batched product rounds differently, and release poses must not change)."""
    x = np.array([r.apply(points)[:, 0] for r in rotations])
    return x.min(axis=1), x.max(axis=1)


def release_pose(
    world: World,
    stone: Stone,
    xy: np.ndarray,
    rotation: Rotation,
    clearance_m: float,
    heights: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Pose:
    """The release pose of the stone turned by ``rotation`` over ``xy`` (2,): ``clearance_m``
    above the structure where they come closest (see :func:`release_poses`), its heights read
    by ``heights`` ((n, 2) positions to (n,) heights; None: the world's rays). The stone must
    be parked."""
    local = rotation.apply(_surface_probe(stone))
    # Only the lower half can be the lowest over the structure (an upper point would need the
    # structure under it higher by the stone's half thickness): half the rays.
    local = local[local[:, 2] <= np.median(local[:, 2])]
    xy = np.asarray(xy, dtype=float)[:2]
    below = (heights or world.heights)(xy[None, :] + local[:, :2])
    z = float(np.max(below - local[:, 2])) + clearance_m
    return Pose.from_rotation([float(xy[0]), float(xy[1]), z], rotation)


HULL_MARGIN_M = 0.001
"""The collision margin PyBullet gives a mesh's convex hulls (its URDF default, 1 mm): the
engine's rays meet a hull that far outside its faces (measured on a planned wall: a vertical
ray meets a stone 0.97-1.5 mm above its hull's top, 1 mm over a level face)."""


class HullTops:
    """The structure's top under vertical lines, from its placed stones' convex parts (the
    shapes the engine collides), each grown by ``margin_m``; as :meth:`World.heights
    <drystack.physics.World.heights>` (0 on bare ground), without the engine's rays. Read off
    the world when made: the structure must not move while it is used."""

    def __init__(self, world: World, margin_m: float = HULL_MARGIN_M):
        self.parts = []
        for body in world.placed():
            pose = world.pose(body)
            turn = pose.rotation.as_matrix()
            for normals, offsets, points in _part_planes(world.stone_of(body)):
                n = exact_matmul(normals, turn.T)
                v = exact_matmul(points, turn.T) + pose.p
                # n . x + d <= 0 inside; grown by the margin along every face normal
                d = offsets - exact_matmul(n, pose.p[:, None])[:, 0] - margin_m
                lo, hi = v[:, :2].min(axis=0) - margin_m, v[:, :2].max(axis=0) + margin_m
                self.parts.append((n, d, lo, hi))

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        out = np.zeros(len(xy))
        for n, d, lo, hi in self.parts:
            over = np.flatnonzero(np.all((xy >= lo) & (xy <= hi), axis=1))
            if len(over) == 0:
                continue
            # a vertical line (x, y, z) is inside a face's half-space where n_z z <= rhs
            rhs = -(d + exact_matmul(xy[over], n[:, :2].T))
            up, down = n[:, 2] > 1e-9, n[:, 2] < -1e-9
            top = (rhs[:, up] / n[up, 2]).min(axis=1)
            inside = np.ones(len(over), dtype=bool)
            if down.any():
                inside &= top >= (rhs[:, down] / n[down, 2]).max(axis=1)
            side = ~(up | down)
            if side.any():
                inside &= (rhs[:, side] >= 0).all(axis=1)
            hit = over[inside]
            out[hit] = np.maximum(out[hit], top[inside])
        return out


def _release_heights(world: World, config: FeasibleConfig) -> HullTops | None:
    """What reads the release heights of ``config`` (None: the world's rays)."""
    return HullTops(world) if config.release_heights == "hulls" else None


_PART_PLANES: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}


def _part_planes(stone: Stone) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per convex part of ``stone``: its faces' unit normals (F, 3) and offsets (F,) (n . x + d
    <= 0 inside) and its vertices, in the stone's frame; kept per mesh."""
    planes = _PART_PLANES.get(stone.content_hash)
    if planes is None:
        planes = []
        for part in stone.parts:
            eq = ConvexHull(part).equations
            planes.append((eq[:, :3], eq[:, 3], np.asarray(part, dtype=float)))
        _PART_PLANES[stone.content_hash] = planes
    return planes


def _surface_probe(stone: Stone, count: int = 384) -> np.ndarray:
    """About ``count`` points of the stone's surface (hull vertices first), stone frame."""
    hull = np.vstack(stone.parts)
    step = max(1, len(stone.vertices) // max(1, count - len(hull)))
    return np.vstack([hull, stone.vertices[::step]])


def feasible_poses(
    world: World,
    stone: Stone,
    region: Region,
    config: FeasibleConfig = FeasibleConfig(),
    rng: np.random.Generator | None = None,
    progress: Callable[[int, int], None] | None = None,
    pool: CandidatePool | None = None,
    releases: int | None = None,
) -> FeasibleRun:
    """Algorithm 1: the feasible poses of ``stone`` over ``region`` of the current structure.

    The structure is every stone placed in ``world``; it is restored after each candidate and
    left as it was (the world is rebuilt first, see :func:`evaluate_starts`: saved states are
    lost). The stone must not be placed already. Same world, same rng state, same result, bit
    for bit, with or without a ``pool`` of workers. ``releases``: release only that many of the
    grid's poses, drawn at random (None: all).
    """
    rng = rng if rng is not None else np.random.default_rng(0)
    t0 = time.perf_counter()
    _park(world, stone)
    starts = release_poses(world, stone, region, config, rng)
    if releases is not None and releases < len(starts):
        starts = [starts[i] for i in np.sort(rng.choice(len(starts), releases, replace=False))]
    run = evaluate_starts(world, stone, starts, config, progress, pool)
    run.seconds = time.perf_counter() - t0
    return run


def evaluate_starts(
    world: World,
    stone: Stone,
    starts: list[Pose],
    config: FeasibleConfig = FeasibleConfig(),
    progress: Callable[[int, int], None] | None = None,
    pool: CandidatePool | None = None,
    refresh: bool = True,
) -> FeasibleRun:
    """Lines 2-19 of Algorithm 1 for given release poses: release the stone at each, keep the
    poses where it stays. The structure is left as it was; a kept pose's ``index`` is its
    position in ``starts``.

    With ``refresh`` the world is first rebuilt from its stones' state (:meth:`World.refresh`),
    so that each candidate's outcome depends on the structure and its release pose alone, not
    on what the engine did before: then a ``pool`` of worker processes, each with a copy of
    the structure, finds the same poses as this process does, bit for bit, whichever worker
    evaluates which candidate.
    """
    t0 = time.perf_counter()
    body = _park(world, stone)
    if pool is not None and not refresh:
        raise ValueError("a pool needs the world refreshed from the snapshot its workers get")
    snapshot = world.refresh() if refresh else None
    state = world.save_state()
    try:
        if pool is not None and len(starts) > 1:
            run = pool.evaluate(world, snapshot, stone, starts, config, progress)
        else:
            run = _evaluate_here(world, body, stone, starts, config, state, progress)
        # Whoever evaluated, the world ends in the same state (a restore rounds the stones'
        # orientations, so it is done either way).
        world.restore_state(state)
    finally:
        world.set_dynamic_only(None)
        world.remove_state(state)
    run.seconds = time.perf_counter() - t0
    return run


def _evaluate_here(
    world: World,
    body: int,
    stone: Stone,
    starts: list[Pose],
    config: FeasibleConfig,
    state: int,
    progress: Callable[[int, int], None] | None,
) -> FeasibleRun:
    local = config.dynamics == "local"
    layout = structure_layout(world, body) if local else None
    frozen = frozenset() if config.dynamics == "frozen" else None
    # the placed stones' poses, to measure how far a candidate moves them (none can, frozen)
    structure = (
        None if frozen is not None else {b: world.pose(b) for b in world.placed() if b != body}
    )
    run = FeasibleRun(stone.id, [], list(starts))
    for i, start in enumerate(starts):
        # Every candidate, and a later replay by place(), starts the same way: from the saved
        # state with every placed stone switched to static and the simulated ones back to
        # dynamic, then the stone switched from static to dynamic (a switch changes the
        # engine's state, so none may be skipped for some candidates).
        world.restore_state(state)
        dynamic = local_bodies(stone, start, config, *layout) if local else frozen
        world.set_dynamic_only(dynamic)
        world.set_static(body, False)
        out = drop_and_settle(world, body, start, config, structure)
        world.set_static(body, True)
        run.steps += out.steps
        run.reasons[out.reason] += 1
        if out.settled:
            run.settled.append((i, out.pose))
        if out.accepted:
            run.poses.append(
                FeasiblePose(
                    stone.id,
                    i,
                    start,
                    out.pose,
                    out.contacts,
                    out.touching,
                    out.steps,
                    out.kinetic_energy_j,
                    out.structure_shift_m,
                    dynamic,
                )
            )
        if progress is not None:
            progress(i + 1, len(starts))
    return run


def _park(world: World, stone: Stone) -> int:
    body = world.body(stone)
    if not world.is_parked(body):
        world.park(body)
    return body


def place(
    world: World, stone: Stone, pose: FeasiblePose, config: FeasibleConfig = FeasibleConfig()
) -> Outcome:
    """Put ``stone`` into the structure at a feasible pose by replaying its drop.

    The replay starts from the same structure state as the run that found it, with the same
    stones dynamic, so it ends in the same pose, bit for bit; then the whole structure is
    dynamic again, and the stone stays dynamic in it, as in the paper.
    """
    body = _park(world, stone)
    structure = {b: world.pose(b) for b in world.placed() if b != body}
    world.set_dynamic_only(pose.dynamic)
    world.set_static(body, False)
    out = drop_and_settle(world, body, pose.start, config, structure)
    if pose.dynamic is not None:
        world.set_dynamic_only(None)
    return out
