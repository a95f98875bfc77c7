"""A course laid out along the wall before it is built: which stones, turned which way, in
which order, so that the course closes at the wall's end and its joints fall over the middles
of the stones below (one over two), each stone's thickness filling its bed to the course line.

A stone offers a few *lays* (:func:`lays`): lying on one of its broadest stable faces, its
length along the wall (a stretcher) or across it (a header, a through-stone where it spans the
wall). :func:`layout` searches sequences of lays (a beam search over the stones left) for the
one of least cost.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

from drystack.feasible import resting_orientations
from drystack.stones import Stone

TOP_BAND_M = 0.003
"""How far below a lay's highest point its top face reaches (:attr:`Lay.top_flat`)."""

BOTTOM_BAND_M = 0.002
"""How far above a lay's lowest point its bottom face reaches (:attr:`Lay.bottom_flat`)."""

YAW_STEPS = 36
"""Yaws (over half a turn) tried to find a lay's narrowest footprint across the wall."""


@dataclass(frozen=True)
class Lay:
    """A stone lying one way (``rotation``: world from stone frame, its CoM at the origin),
    with its hull's extent along the wall (``x_lo_m`` .. ``x_hi_m`` from the CoM), across it
    (``width_m``, its middle ``y_mid_m`` from the CoM), its height ``height_m`` and the depth
    of its lowest point below the CoM, ``z_lo_m`` (negative); ``header`` when its longest
    footprint axis lies across the wall; ``top_flat`` the share (0-1) of its footprint that
    its top face covers within :data:`TOP_BAND_M` of its highest point (the bed it offers the
    next course), ``bottom_flat`` the share its bottom face covers within
    :data:`BOTTOM_BAND_M` of its lowest (what it stands on); ``top_normal`` its top face's
    normal in the stone's frame (the area-weighted normal of the hull's faces that face up
    within :data:`TOP_BAND_M` of its highest point)."""

    stone: Stone
    rotation: Rotation
    x_lo_m: float
    x_hi_m: float
    width_m: float
    y_mid_m: float
    height_m: float
    z_lo_m: float
    header: bool
    top_flat: float = 1.0
    bottom_flat: float = 1.0
    top_normal: tuple[float, float, float] = (0.0, 0.0, 1.0)

    @property
    def length_m(self) -> float:
        return self.x_hi_m - self.x_lo_m


def _area(xy: np.ndarray) -> float:
    if len(xy) < 3:
        return 0.0
    try:
        return float(ConvexHull(xy).volume)
    except QhullError:
        return 0.0


def _lay(stone: Stone, rotation: Rotation, header: bool) -> Lay:
    hull = rotation.apply(np.vstack(stone.parts))
    lo, hi = hull.min(axis=0), hull.max(axis=0)
    surface = rotation.apply(stone.vertices)
    top = surface[surface[:, 2] >= hi[2] - TOP_BAND_M, :2]
    bottom = surface[surface[:, 2] <= lo[2] + BOTTOM_BAND_M, :2]
    footprint = max(_area(hull[:, :2]), 1e-12)
    normal = _top_normal(hull, hi[2])
    if normal is not None:
        normal = rotation.inv().apply(normal)
    return Lay(
        stone,
        rotation,
        float(lo[0]),
        float(hi[0]),
        float(hi[1] - lo[1]),
        float(0.5 * (lo[1] + hi[1])),
        float(hi[2] - lo[2]),
        float(lo[2]),
        header,
        _area(top) / footprint,
        _area(bottom) / footprint,
        (0.0, 0.0, 1.0) if normal is None else tuple(float(v) for v in normal),
    )


def _top_normal(points: np.ndarray, top_z: float) -> np.ndarray | None:
    """The area-weighted unit normal of the faces of ``points``' convex hull that face up
    (normal z over 0.5) and reach within :data:`TOP_BAND_M` of ``top_z``."""
    hull = ConvexHull(points)
    n = hull.equations[:, :3]
    tri = points[hull.simplices]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    keep = (n[:, 2] > 0.5) & (tri[:, :, 2].max(axis=1) >= top_z - TOP_BAND_M)
    if not keep.any():
        return None
    v = (n[keep] * area[keep, None]).sum(axis=0)
    return v / np.linalg.norm(v)


_LAYS: dict[str, list[Lay]] = {}


def lays(stone: Stone, rests: int = 2, flat_factor: float = 1.3) -> list[Lay]:
    """The ways ``stone`` is laid in a wall: on each of the ``rests`` stable faces of its hull
    (trimesh's stable poses) that leave it no taller than ``flat_factor`` times its thinnest
    extent, those whose top and bottom faces together cover most of its footprint
    (:attr:`Lay.top_flat` + :attr:`Lay.bottom_flat`) first, turned as a stretcher (narrowest across
    the wall) and as a header (shortest along it), each either way round: up to ``4 * rests``
    lays, the best bedded first."""
    key = f"{stone.content_hash}:{rests}:{flat_factor}"
    if key in _LAYS:  # the same shape: its lays, of this stone
        return [lay if lay.stone is stone else replace(lay, stone=stone) for lay in _LAYS[key]]
    rotations, _ = resting_orientations(stone)
    hull = np.vstack(stone.parts)
    thin = min(stone.extents_m)
    yaws = np.linspace(0.0, np.pi, YAW_STEPS, endpoint=False)
    c, s = np.cos(yaws), np.sin(yaws)
    faces: list[tuple[float, list[Lay]]] = []
    for rest in rotations:
        pts = rest.apply(hull)
        if pts[:, 2].max() - pts[:, 2].min() > flat_factor * thin:
            continue
        x = np.outer(c, pts[:, 0]) - np.outer(s, pts[:, 1])
        y = np.outer(s, pts[:, 0]) + np.outer(c, pts[:, 1])
        stretcher = float(yaws[np.argmin(y.max(axis=1) - y.min(axis=1))])
        header = float(yaws[np.argmin(x.max(axis=1) - x.min(axis=1))])
        four = [
            _lay(stone, Rotation.from_euler("z", yaw + turn) * rest, is_header)
            for yaw, is_header in ((stretcher, False), (header, True))
            for turn in (0.0, np.pi)
        ]
        faces.append((four[0].top_flat + four[0].bottom_flat, four))
    faces.sort(key=lambda f: -f[0])  # stable: ties keep trimesh's order
    out = [lay for _, four in faces[:rests] for lay in four]
    if not out:  # no flat stable face: the principal frame, thinnest extent up
        for yaw, is_header in ((0.0, False), (np.pi / 2, True)):
            for turn in (0.0, np.pi):
                out.append(_lay(stone, Rotation.from_euler("z", yaw + turn), is_header))
    _LAYS[key] = out
    return out


@dataclass(frozen=True)
class Bed:
    """The structure's height along the wall: ``heights_m`` (n,) at ``x0_m + i * step_m``, the
    highest point across the wall at each."""

    x0_m: float
    step_m: float
    heights_m: np.ndarray

    def index(self, x: np.ndarray | float) -> np.ndarray:
        i = np.floor((np.asarray(x, dtype=float) - self.x0_m) / self.step_m).astype(int)
        return np.clip(i, 0, len(self.heights_m) - 1)

    def highest(self, lo: float, hi: float) -> float:
        """The highest point (m) of the bed between ``lo`` and ``hi`` along the wall."""
        i, j = int(self.index(lo)), int(self.index(hi))
        return float(self.heights_m[i : max(i, j) + 1].max())


BEAM_BIN_M = 0.001
"""The layout search keeps one partial layout per this much of the wall's length reached."""

FLAT_TOP = 0.35
"""The share of its footprint a stone's top face covers where it counts as a flat bed."""


@dataclass(frozen=True)
class LayoutConfig:
    """Costs and limits of a course's layout (lengths in m). Costs are in metres of
    thickness misfit: ``joint_cost_m`` for a joint nearer than ``bond_m`` to a joint below
    (in proportion), ``stone_cost_m`` for each stone laid (fewer, longer stones fill more), and
    ``opening_cost`` per metre of opening left where the course closes, ``peak_cost_m`` times
    how far a stone's top face falls short of covering :data:`FLAT_TOP` of its footprint
    (:attr:`Lay.top_flat`; in proportion)."""

    joint_m: float = 0.002
    """Width of a joint between neighbours, m."""
    bond_m: float = 0.025
    """Joints this far or farther along the wall from every joint below cost nothing, m."""
    max_width_m: float = 0.1
    """Widest a stone may lie across the wall, m (the planner sets it from the wall)."""
    close_under_m: float = 0.006
    """Most a course may end short of its end and still close, m."""
    close_over_m: float = 0.004
    """Most a course's last stone may stick out past the wall's end, m."""
    joint_cost_m: float = 0.02
    """Cost of a joint right over a joint below (in proportion to ``bond_m``), m."""
    stone_cost_m: float = 0.004
    """Cost of each stone laid, m."""
    header_cost_m: float = -0.004
    """Cost of a stone laid as a header (negative: preferred), m."""
    peak_cost_m: float = 0.015
    """Cost of a top face covering none of :data:`FLAT_TOP` (in proportion), m."""
    opening_cost: float = 5.0
    """Cost per metre of opening left where the course closes, m/m."""
    max_misfit_m: float = 0.025
    """Most a stone's thickness may miss its bed's height up to the line, m."""
    beam: int = 48
    """Partial layouts the beam search keeps."""
    max_stones: int = 9
    """Most stones in a layout."""


@dataclass(frozen=True)
class Slot:
    """One stone of a layout: the lay, and where along the wall its extent runs (m)."""

    lay: Lay
    x_lo_m: float
    x_hi_m: float
    misfit_m: float


@dataclass(frozen=True)
class Layout:
    """A course's layout from ``start_m`` to ``end_m``: its slots left to right, the opening
    left where it closes, and its cost."""

    slots: tuple[Slot, ...]
    start_m: float
    end_m: float
    opening_m: float
    cost: float


def joint_miss(x: np.ndarray, joints: list[tuple[float, float]], bond_m: float) -> np.ndarray:
    """How far (m, 0 to ``bond_m``) each joint at ``x`` (n,) falls short of lying ``bond_m``
    along the wall from every joint of ``joints`` (intervals) below."""
    x = np.asarray(x, dtype=float)
    if not joints:
        return np.zeros_like(x)
    lo = np.array([j[0] for j in joints])
    hi = np.array([j[1] for j in joints])
    apart = np.maximum(np.maximum(lo[None, :] - x[:, None], x[:, None] - hi[None, :]), 0.0)
    return np.maximum(0.0, bond_m - apart.min(axis=1))


def layout(
    items: list[Lay],
    start_m: float,
    end_m: float,
    bed: Bed,
    line_m: float,
    joints_below: list[tuple[float, float]],
    config: LayoutConfig = LayoutConfig(),
    joint_at_start: bool = True,
    used: frozenset[str] = frozenset(),
    bias: dict[str, float] | None = None,
) -> Layout:
    """The least-cost layout of ``items`` (lays of the stones left; a stone is laid once) from
    ``start_m`` to ``end_m`` along the wall: each stone's thickness against its bed up to
    ``line_m`` (:class:`Bed`), its joints against ``joints_below``, and the opening left at
    ``end_m``. With ``joint_at_start`` the first stone is laid a joint's width from ``start_m``
    (a neighbour), else at it (the wall's end). Stones in ``used`` are not laid; ``bias``
    adds to the cost of laying a stone (m, by id)."""
    cfg = config
    items = [it for it in items if it.width_m <= cfg.max_width_m and it.stone.id not in used]
    empty = Layout((), start_m, end_m, max(0.0, end_m - start_m), np.inf)
    if not items or end_m - start_m <= cfg.close_under_m:
        return Layout((), start_m, end_m, max(0.0, end_m - start_m), 0.0)
    lengths = np.array([it.length_m for it in items])
    heights = np.array([it.height_m for it in items])
    ids = [it.stone.id for it in items]
    header = np.array([it.header for it in items], dtype=float)
    extra = np.array([(bias or {}).get(i, 0.0) for i in ids])
    peaked = np.clip(1.0 - np.array([it.top_flat for it in items]) / FLAT_TOP, 0.0, 1.0)
    stone_of = {sid: i for i, sid in enumerate(dict.fromkeys(ids))}
    stone_index = np.array([stone_of[i] for i in ids])
    # a beam of partial layouts: (position reached, cost, slots, stones used)
    beam: list[tuple[float, float, tuple[Slot, ...], frozenset[int]]] = [
        (start_m, 0.0, (), frozenset())
    ]
    best = empty
    mean_len = float(np.median(lengths))
    for _ in range(cfg.max_stones):
        # every way to grow every partial layout, in the beam's order then the items'
        ranks, his, costs, fits_of, froms, picks = [], [], [], [], [], []
        for b, (pos, cost, slots, taken) in enumerate(beam):
            gap = cfg.joint_m if (slots or joint_at_start) else 0.0
            lo = pos + gap
            hi = lo + lengths
            fits = hi <= end_m + cfg.close_over_m
            if not fits.any():
                continue
            i0 = int(bed.index(lo))
            top = np.maximum.accumulate(bed.heights_m[i0:])
            under = top[np.clip(bed.index(hi) - i0, 0, len(top) - 1)]
            misfit = np.abs(heights - (line_m - under))
            closes = hi >= end_m - cfg.close_under_m
            miss = np.where(closes, 0.0, joint_miss(hi, joints_below, cfg.bond_m))
            step = (
                misfit
                + cfg.joint_cost_m * miss / cfg.bond_m
                + cfg.stone_cost_m
                + cfg.header_cost_m * header
                + cfg.peak_cost_m * peaked
                + extra
            )
            ok = fits & (misfit <= cfg.max_misfit_m)
            if taken:
                ok &= ~np.isin(stone_index, list(taken))
            c = cost + step
            done = ok & closes
            if done.any():
                k = int(np.flatnonzero(done)[np.argmin(c[done])])
                if c[k] < best.cost:
                    slot = Slot(items[k], float(lo), float(hi[k]), float(misfit[k]))
                    opening = max(0.0, end_m - float(hi[k]))
                    best = Layout(slots + (slot,), start_m, end_m, opening, float(c[k]))
            grow = np.flatnonzero(ok & ~closes)
            if len(grow):
                # an estimate of what the rest costs: a stone's cost per median length
                ranks.append(c[grow] + cfg.stone_cost_m * (end_m - hi[grow]) / mean_len)
                his.append(hi[grow])
                costs.append(c[grow])
                fits_of.append(misfit[grow])
                froms.append(np.full(len(grow), b))
                picks.append(grow)
        if not ranks:
            break
        rank, reach, cost_of = np.concatenate(ranks), np.concatenate(his), np.concatenate(costs)
        origin, pick, misfits = (
            np.concatenate(froms),
            np.concatenate(picks),
            np.concatenate(fits_of),
        )
        # the best partial layout reaching each millimetre bin, then the best of those: a beam
        # of one kind of stone alone (all headers, say) would never reach some lengths
        order = np.argsort(rank, kind="stable")
        bins = np.round(reach[order] / BEAM_BIN_M).astype(np.int64)
        _, first = np.unique(bins, return_index=True)
        keep = order[np.sort(first)][: cfg.beam]
        grown = []
        for j in keep:
            pos, _, slots, taken = beam[origin[j]]
            gap = cfg.joint_m if (slots or joint_at_start) else 0.0
            k = int(pick[j])
            slot = Slot(items[k], float(pos + gap), float(reach[j]), float(misfits[j]))
            grown.append(
                (float(reach[j]), float(cost_of[j]), slots + (slot,), taken | {int(stone_index[k])})
            )
        beam = grown
        # a partial layout closed with an opening where it stops
        for pos, cost, slots, _ in beam:
            c = cost + cfg.opening_cost * (end_m - pos)
            if c < best.cost:
                best = Layout(slots, start_m, end_m, end_m - pos, c)
    if best.slots or np.isfinite(best.cost):
        return best
    return empty


def graded(stones: list[Stone], courses: int) -> dict[str, int]:
    """The course (0: the first) each stone is graded for: the stones sorted by how thick they
    lie (their thinnest lay), thickest first, shared out evenly over the courses, as a mason
    sorts the pile (large stones low)."""
    order = sorted(stones, key=lambda s: (-min(lay.height_m for lay in lays(s)), s.id))
    per = len(order) / courses
    return {s.id: min(courses - 1, int(i / per)) for i, s in enumerate(order)}
