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

Its settings and the release region are :mod:`drystack.feasible_config`'s, the orientation
samplers :mod:`drystack.orientations`'; their names are importable from here as before.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from drystack.feasible_config import DYNAMICS, FeasibleConfig, Region, at_engine_rate
from drystack.geometry import Pose, exact_matmul, rotation_angle, translation_distance
from drystack.orientations import (
    SAMPLERS,
    resting_orientations,
    sample_flat,
    sample_resting,
    sample_uniform,
)
from drystack.physics import Contact, World
from drystack.stones import Stone

if TYPE_CHECKING:
    from drystack.parallel import CandidatePool

__all__ = [  # with those of its parts that callers import from here
    "DYNAMICS",
    "EARLY_EXIT_EVERY_S",
    "HULL_MARGIN_M",
    "SAMPLERS",
    "TOUCH_M",
    "FeasibleConfig",
    "FeasiblePose",
    "FeasibleRun",
    "HullTops",
    "Outcome",
    "Region",
    "at_engine_rate",
    "drop_and_settle",
    "evaluate_starts",
    "feasible_poses",
    "local_bodies",
    "place",
    "release_pose",
    "release_poses",
    "resting_orientations",
    "sample_flat",
    "sample_resting",
    "sample_uniform",
    "structure_layout",
]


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
