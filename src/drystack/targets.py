"""Target structures: where stones may go, course by course (Section 3.1's target T).

A :class:`Wall` runs along +x from ``x0_m`` for ``length_m``, centred on y = 0, ``thickness_m``
thick, on the ground (z = 0), built in ``courses`` courses. A :class:`Tower` stacks one stone on
another over a small footprint at the origin.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from drystack.feasible import FeasiblePose, Region

if TYPE_CHECKING:
    from drystack.geometry import Pose
    from drystack.stones import Stone


@dataclass(frozen=True)
class PlacedStone:
    """A stone in the structure as the planner sees it: its body, course, role, and extent."""

    body: int
    stone_id: str
    course: int
    role: str
    com: tuple[float, float, float]
    x_range: tuple[float, float]

    @classmethod
    def at(cls, body: int, stone: Stone, pose: Pose, course: int, role: str) -> PlacedStone:
        """The record of ``stone`` lying at ``pose``: its extent along the wall read from its
        collision parts there."""
        x = pose.apply(np.vstack(stone.parts))[:, 0]
        return cls(
            body, stone.id, course, role, tuple(pose.position), (float(x.min()), float(x.max()))
        )


def supporters(fp: FeasiblePose, min_normal_z: float = 0.5) -> set[int]:
    """Bodies that hold the stone up: contacts whose normal (from them to it) points up."""
    return {c.other for c in fp.contacts if c.normal[2] >= min_normal_z}


@dataclass(frozen=True)
class Wall:
    """A straight dry-stone wall. Lengths in m.

    ``corner_band_m``: how far along the wall from each end a corner stone's CoM is released
    (from ``corner_inset_m``); ``overhang_m``: how far a stone may stick out of the footprint;
    ``min_gap_m``: the smallest gap in a course worth filling; ``corner_offset_m``: how far
    inward of the CoM of the outermost stone below the middle of an upper course's corner band
    lies (None: half the band, so that the band starts over that CoM).

    ``joint_m`` (beyond the paper; None: off): stones are laid tight, as masons lay them. A
    corner stone is released with its outer end at the wall's end (within ``joint_band_m``),
    in every course, instead of over the stone below; a stone filling a course from one side
    with its near end ``joint_m`` to ``joint_m + joint_band_m`` from its neighbour, however it
    is turned (:attr:`~drystack.feasible.Region.edge`), at ``joint_step_m`` pitch. Without it a
    stone is released with its CoM over a band and its end lands anywhere from on the
    neighbour to 4 cm short of it: on the default wall such gaps of 2-5 cm, too narrow for any
    stone lying flat, ran through courses 2-3 and 95 of the 96 candidates of the fourth
    course's corner slid into one and fell to the ground (seed 3).

    With ``fit_spans`` (and tight joints; off by default) a stone is also turned to fit: one
    filling from a side only in orientations that leave a gap of at least ``min_gap_m`` beyond
    it, the stone closing the course only in those that span the gap less its two joints, or
    up to ``closing_slack_m`` less (:attr:`~drystack.feasible.Region.span_m`). Measured on
    seeds 1, 3 and 4 it built 4 / 4 / 4 / 0, 5 / 4 / 1 / 0 (failing verify) and 5 / 4 / 3 / 0
    stones per course, no fourth course on any.

    ``through_fraction`` (beyond the paper; None: off) reads Filter 1's inward slope for a wall
    about one stone thick: a *through-stone*, one that spans at least this fraction of the
    thickness, has no inward side across the wall, so its top may not slope toward either face
    by more than the flat tolerance (see :meth:`top_is_inward`). Without it a through-stone
    whose CoM lies a millimetre off the mid-plane counts as sloping inward when its top falls
    toward the far face: the filter then kept stones off-centre toward the side their tops
    fell from, course after course, and on seed 1 the fourth course's stones, released over
    the mid-plane, slid off the far face (52 of 72 candidates of a corner). Off by default:
    with tight joints, 0.6 built 4 / 4 / 4 / 0, 5 / 4 / 2 / 1 and 6 / 4 / 4 / 1 stones per
    course on seeds 1, 2 and 4, the last two failing verify, against 5 / 4 / 4 / 1,
    4 / 5 / 2 / 0 and 5 / 4 / 2 / 0, all verifying.

    ``bond_m`` (beyond the paper; None: off) asks for broken joints, as masons lay stones one
    over two: of the poses the filter keeps, the planner prefers one whose ends lie at least
    this far along the wall from every joint of the course below, its shortfall
    (:meth:`bond_shortfall`) counted as a miss of the course's line. Without it the demo wall's
    joints ran through courses (a hole at x = 7 cm from its top down to its first course: each
    course's left corner, released at the wall's end, about as long as the one below). Off by
    default: with 20 mm seeds 1-4 built 5 / 4 / 2 / 2 (failing verify), 4 / 5 / 3 / 1, 5 / 4 / 4
    / 0 and 5 / 4 / 4 / 0 against 5 / 4 / 4 / 0, 4 / 5 / 3 / 3, 5 / 4 / 4 / 3 and 5 / 4 / 1 / 1
    (``results/wall-bond0.02.md``, ``results/wall.md``); kept as a hard limit instead (poses that
    do not break joint by 20 or 15 mm out of the target), seed 3 built 5 / 4 / 0 / 0 and
    5 / 4 / 2 / 1: the bonded poses are few and poor beds.

    ``bond_spans_m`` (beyond the paper; None: off) asks for broken joints where the candidates
    are drawn instead: above the first course a stone laid from a side (a corner from the wall's
    end, a middle from its neighbour) is released only turned so that its far end lies at least
    this far along the wall from every joint of the course below (:meth:`bonded`); the stone
    closing a course is released as before. Off by default: with 20 mm seeds 1-5 built
    5 / 4 / 4 / 0, 4 / 4 / 2 / 0, 5 / 4 / 1 / 0, 5 / 1 / 0 / 0 and 4 / 5 / 2 / 0, all verifying,
    5 of 18 joints broken by 2 cm (``results/wall-bondspans0.02.md``): the upper corners'
    outer ends came to rest -4 to 18 mm from the wall's end (released within 5 mm of it), and
    the third and fourth courses starve (86 % and 91 % of their candidates slide off, ``moved``).

    ``bond_corners_m`` (beyond the paper; None: off) breaks joint at the corners only, as a
    mason shifts a course by the length of the stone laid first at its head: above the first
    course a corner stone is released only turned so that its inner end lies at least this far
    along the wall from every joint of the course below (:meth:`bonded`), and it is drawn from
    the stones long or short enough for that (:func:`~drystack.planner.span_misfit`); the
    middle stones are laid tight from it as before, so the course's joints move with it (not
    with ``bond_spans_m``, which bonds the corners already). Off by default: with 20 mm seeds 1 and 3 built
    5 / 4 / 4 / 2 and 5 / 4 / 1 / 4 (failing verify), 1 of 7 and 1 of 6 joints broken by 2 cm
    (``results/wall-bondcorners0.02.md``): the courses shift, but their joints land within
    millimetres of the mark, the first course's joints being gaps up to 2 cm wide.
    """

    length_m: float = 0.32
    thickness_m: float = 0.07
    courses: int = 4
    x0_m: float = 0.0
    corner_inset_m: float = 0.03
    corner_band_m: float = 0.03
    corner_offset_m: float | None = None
    release_half_width_m: float = 0.01
    overhang_m: float = 0.015
    min_gap_m: float = 0.05
    middle_margin_m: float = 0.03
    joint_m: float | None = 0.002
    joint_band_m: float = 0.01
    joint_step_m: float = 0.005
    through_fraction: float | None = None
    fit_spans: bool = False
    closing_slack_m: float = 0.01
    bond_m: float | None = None
    bond_spans_m: float | None = None
    bond_corners_m: float | None = None

    kind = "wall"

    def __post_init__(self):
        if self.length_m <= 0 or self.thickness_m <= 0 or self.courses < 1:
            raise ValueError("a wall needs a positive length and thickness and at least one course")
        if self.bond_m is not None and not self.bond_m > 0:
            raise ValueError("bond_m must be a positive length (None: off)")
        if self.bond_spans_m is not None and not self.bond_spans_m > 0:
            raise ValueError("bond_spans_m must be a positive length (None: off)")
        if self.bond_corners_m is not None and not self.bond_corners_m > 0:
            raise ValueError("bond_corners_m must be a positive length (None: off)")
        if self.bond_spans_m is not None and self.bond_corners_m is not None:
            raise ValueError(
                "bond_spans_m already breaks joint at the corners: set bond_corners_m or it"
            )
        for key in ("bond_spans_m", "bond_corners_m"):
            if getattr(self, key) is not None and self.joint_m is None:
                raise ValueError(
                    f"{key} needs stones laid tight (joint_m): it turns a stone "
                    "laid from its neighbour or the wall's end"
                )

    def to_json(self) -> dict:
        d = asdict(self)
        for key in (
            "bond_m",
            "bond_spans_m",
            "bond_corners_m",
        ):  # added later: left off when off, so that
            if d[key] is None:  # plans record what they did before
                del d[key]
        return {"type": "wall", **d}

    @property
    def x1_m(self) -> float:
        return self.x0_m + self.length_m

    @property
    def centre_x_m(self) -> float:
        return self.x0_m + 0.5 * self.length_m

    # -- regions (line 1 of Algorithm 1, restricted to the target) --------------------------

    def corner_region(self, side: str, below: PlacedStone | None = None) -> Region:
        """Release positions for the corner stone at one end (``left`` = x0, ``right`` = x1).

        Above the first course, the band starts over the CoM of ``below`` (the outermost stone
        of the course below on that side) and runs inward, so the corner stone bears on that
        stone and reaches over its joint with the next one, as masons bond corners, instead of
        stacking a column at the very end (which is a tower, the hardest structure to stack).
        With :attr:`joint_m` the stone's outer end is released at the wall's end instead, in
        every course (the end of the wall is built plumb, as a mason builds a wall head).
        """
        h = self.release_half_width_m
        if self.joint_m is not None:
            b = 0.5 * self.joint_band_m
            if side == "left":
                return Region(self.x0_m - b, self.x0_m + b, -h, h, "min", self.joint_step_m)
            if side == "right":
                return Region(self.x1_m - b, self.x1_m + b, -h, h, "max", self.joint_step_m)
            raise ValueError(side)
        # the band's middle sits corner_offset_m inward of the CoM below (half the band: the
        # band starts over that CoM)
        offset = 0.5 * self.corner_band_m if self.corner_offset_m is None else self.corner_offset_m
        back = 0.5 * self.corner_band_m - offset
        if side == "left":
            lo = self.x0_m + self.corner_inset_m
            if below is not None:
                lo = max(lo, below.com[0] - back)
        elif side == "right":
            lo = self.x1_m - self.corner_inset_m - self.corner_band_m
            if below is not None:
                lo = min(lo, below.com[0] + back - self.corner_band_m)
        else:
            raise ValueError(side)
        return Region(lo, lo + self.corner_band_m, -h, h)

    def gaps(self, course_stones: list[PlacedStone]) -> list[tuple[float, float]]:
        """Free x-intervals of a course, between its stones and the wall's ends, widest first."""
        spans = sorted(s.x_range for s in course_stones)
        free, cursor = [], self.x0_m
        for lo, hi in spans:
            if lo > cursor:
                free.append((cursor, lo))
            cursor = max(cursor, hi)
        if cursor < self.x1_m:
            free.append((cursor, self.x1_m))
        return sorted((g for g in free if g[1] - g[0] >= self.min_gap_m), key=lambda g: g[0] - g[1])

    def closes(self, gap: tuple[float, float]) -> bool:
        """Whether the stone filling ``gap`` is the last of its course: the gap is too narrow to
        be filled from a side with a gap worth filling left beyond the stone."""
        return gap[1] - gap[0] < 2 * self.corner_inset_m + self.corner_band_m + self.min_gap_m

    def middle_region(self, gap: tuple[float, float], side: str = "left") -> Region:
        """Release positions for a stone filling ``gap``: against the stone on its ``side``, as
        a mason closes a course from its ends, so that no gap too small to fill is left between
        stones (with :attr:`joint_m`, its near end that far from the stone); a gap too narrow
        for that is released at its middle."""
        lo, hi = gap
        h = self.release_half_width_m
        if self.closes(gap):
            mid, half = 0.5 * (lo + hi), max(0.0, 0.5 * (hi - lo) - self.middle_margin_m)
            span = None
            if self.joint_m is not None and self.fit_spans:  # it closes the course: as long
                fill = max(0.0, hi - lo - 2 * self.joint_m)
                span = ((max(0.0, fill - self.closing_slack_m), fill),)  # as the gap, or nearly
            return Region(mid - half, mid + half, -h, h, span_m=span)
        if self.joint_m is not None:
            near, far = self.joint_m, self.joint_m + self.joint_band_m
            span = None
            if self.fit_spans:  # short enough to leave a gap worth filling
                span = ((0.0, max(0.0, hi - lo - far - self.joint_m - self.min_gap_m)),)
            if side == "left":
                return Region(lo + near, lo + far, -h, h, "min", self.joint_step_m, span)
            if side == "right":
                return Region(hi - far, hi - near, -h, h, "max", self.joint_step_m, span)
            raise ValueError(side)
        if side == "left":
            x = lo + self.corner_inset_m
        elif side == "right":
            x = hi - self.corner_inset_m - self.corner_band_m
        else:
            raise ValueError(side)
        return Region(x, x + self.corner_band_m, -h, h)

    def top_is_inward(
        self,
        top_normal,
        slope_rad: float,
        com,
        role: str,
        world_hull: np.ndarray,
        flat_tolerance_rad: float,
        max_slope_rad: float,
    ) -> bool:
        """Filter 1's test: whether a stone's top (its normal, slope) at a pose slopes inward.

        Flat tops (within ``flat_tolerance_rad``) pass and tops steeper than ``max_slope_rad``
        fail. Otherwise, for a through-stone (its ``world_hull`` spans ``through_fraction`` of
        the thickness or more) the slope across the wall must be within the flat tolerance and
        a corner's slope along the wall must fall toward the middle (or be within the
        tolerance); any other stone's top must fall toward the interior
        (:func:`~drystack.features.slopes_inward` with :meth:`inward`), as with
        ``through_fraction = None`` for every stone.
        """
        from drystack.features import slopes_inward

        span = float(np.ptp(np.asarray(world_hull)[:, 1]))
        if self.through_fraction is None or span < self.through_fraction * self.thickness_m:
            return slopes_inward(
                top_normal,
                slope_rad,
                self.inward(com, role),
                flat_tolerance_rad,
                max_slope_rad,
            )
        if slope_rad <= flat_tolerance_rad:
            return True
        if slope_rad > max_slope_rad:
            return False
        n = np.asarray(top_normal, dtype=float)
        flat = np.tan(flat_tolerance_rad) * n[2]  # a horizontal part this small is flat
        if abs(n[1]) > flat:
            return False
        if role != "corner" or abs(n[0]) <= flat:
            return True
        return bool(n[0] * np.sign(self.centre_x_m - float(com[0])) > 0.0)

    # -- what counts as in the target ---------------------------------------------------------

    def inward(self, com, role: str) -> np.ndarray:
        """The direction (2,) of the wall's interior from a stone at ``com``.

        Corner stones look toward the middle of the wall along its length and across its
        thickness; the others across the thickness only (toward the vertical mid-plane). A stone
        on the mid-plane has no outward side across it.
        """
        x, y = float(com[0]), float(com[1])
        across = 0.0 if abs(y) < 1e-3 else -np.sign(y)
        along = np.sign(self.centre_x_m - x) if role == "corner" else 0.0
        d = np.array([along, across], dtype=float)
        n = np.linalg.norm(d)
        return d / n if n > 0 else d

    def admits(
        self,
        fp: FeasiblePose,
        world_hull: np.ndarray,
        course: int,
        placed: dict[int, PlacedStone],
        ground: int | None,
    ) -> bool:
        """Whether a feasible pose lies in the target for ``course`` (the CoM in the free space E).

        The stone must stay within the footprint (plus the overhang), rest on the ground in the
        first course and on stones above it, and never rest on a stone of its own course
        (that would start the next course).
        """
        com = fp.pose.p
        half = 0.5 * self.thickness_m
        if abs(com[1]) > half or not (self.x0_m <= com[0] <= self.x1_m):
            return False
        lo, hi = world_hull.min(axis=0), world_hull.max(axis=0)
        o = self.overhang_m
        if lo[0] < self.x0_m - o or hi[0] > self.x1_m + o or lo[1] < -half - o or hi[1] > half + o:
            return False
        below = supporters(fp)
        if any(placed[b].course >= course for b in below if b in placed):
            return False
        if course == 0:
            return ground is not None and ground in fp.touching
        return any(b in placed for b in below)

    # -- bond (beyond the paper) -----------------------------------------------------------------

    def joints(self, course_stones: list[PlacedStone]) -> list[tuple[float, float]]:
        """The vertical joints of a course, left to right: between each stone and the next one
        along the wall, the x-interval from the one's end (the farthest end so far) to the
        other's start (either way round where their ends overlap), a stone lying within
        another's extent (beside it across the wall) making none; and a gap at an end of the
        wall wider than :attr:`joint_m` (or 2 mm)."""
        spans = sorted(s.x_range for s in course_stones)
        if not spans:
            return []
        out, reach = [], spans[0][1]
        for lo, hi in spans[1:]:
            if hi <= reach:
                continue  # within the extent of the stones before it
            out.append((min(reach, lo), max(reach, lo)))
            reach = hi
        tight = self.joint_m if self.joint_m is not None else 0.002
        if spans[0][0] - self.x0_m > tight:
            out.insert(0, (self.x0_m, spans[0][0]))
        if self.x1_m - reach > tight:
            out.append((reach, self.x1_m))
        return out

    def bonded(self, region: Region, below: list[PlacedStone], role: str = "middle") -> Region:
        """``region`` (a stone's near end, :attr:`~drystack.feasible.Region.edge`) with its
        spans narrowed to those that lay the stone's far end at least :attr:`bond_spans_m`
        (for a ``corner``, without it, :attr:`bond_corners_m`) along the wall from every joint
        of the course below (``below``, its stones; the gaps at the wall's ends are no joints),
        within the spans it had. The near end is taken at the region's middle. ``region``
        itself with neither length set, for a region of CoM positions (the stone that closes a
        course: both its ends are its neighbours') and where no span is left."""
        d = self.bond_spans_m
        if d is None and role == "corner":
            d = self.bond_corners_m
        if d is None or region.edge is None:
            return region
        near = 0.5 * (region.x_min + region.x_max)
        sign = 1.0 if region.edge == "min" else -1.0  # the far end lies at near + sign * span
        joints = [(j0, j1) for j0, j1 in self.joints(below) if j0 > self.x0_m and j1 < self.x1_m]
        shut = sorted(
            tuple(sorted((sign * (j0 - d - near), sign * (j1 + d - near)))) for j0, j1 in joints
        )
        allowed, start = [], 0.0
        for lo, hi in shut:
            if lo > start:
                allowed.append((start, lo))
            start = max(start, hi)
        allowed.append((start, self.length_m))
        spans = []
        for a, b in region.span_m or ((0.0, self.length_m),):
            spans += [(max(a, lo), min(b, hi)) for lo, hi in allowed if max(a, lo) < min(b, hi)]
        return replace(region, span_m=tuple(spans)) if spans else region

    def joint_offsets(self, stones: list[PlacedStone]) -> list[float]:
        """How well a wall's joints are broken: for each joint between two stones of a course
        above the first (:meth:`joints`, less the gaps at the wall's ends), how far (m) along
        the wall it lies from the nearest joint of the course below (0: they overlap; the
        wall's length where the course below has none), course by course, left to right."""
        courses = sorted({p.course for p in stones})
        joints = {c: self.joints([p for p in stones if p.course == c]) for c in courses}
        out = []
        for c in courses:
            if c == 0:
                continue
            below = joints.get(c - 1, [])
            for j0, j1 in joints[c]:
                if j0 <= self.x0_m or j1 >= self.x1_m:
                    continue  # a gap at the wall's end
                out.append(min((_apart((j0, j1), b) for b in below), default=self.length_m))
        return out

    def bond_shortfall(
        self, x_range: tuple[float, float], course: int, placed: dict[int, PlacedStone]
    ) -> float:
        """How far (m) a stone spanning ``x_range`` along the wall in ``course`` falls short of
        breaking joint with the course below, as masons lay stones one over two: 0 when each
        of its ends lies at least :attr:`bond_m` along the wall from every joint of the course
        below (:meth:`joints`), else the most by which an end misses that (``bond_m`` for an
        end within a joint). 0 in the first course and with ``bond_m`` None. An end within
        ``bond_m`` of the wall's end is the wall's head, not a joint. An end against a stone
        of its own course (that stone's facing end within :attr:`joint_m` plus
        :attr:`joint_band_m` and 5 mm of it) is not measured: that joint was, from the other
        stone's end, when it was laid (so, with the defaults, a joint up to 17 mm wider than
        that end is not measured again). Measured for each candidate: cheap beside its drop."""
        if self.bond_m is None or course == 0:
            return 0.0
        d = self.bond_m
        below = self.joints([p for p in placed.values() if p.course == course - 1])
        same = [p.x_range for p in placed.values() if p.course == course]
        reach = (self.joint_m or 0.0) + self.joint_band_m + 0.005
        lo, hi = x_range
        ends = []
        if lo > self.x0_m + d and not any(lo - reach <= s[1] <= lo + reach for s in same):
            ends.append(lo)
        if hi < self.x1_m - d and not any(hi - reach <= s[0] <= hi + reach for s in same):
            ends.append(hi)
        return max([0.0, *(d - _apart((x, x), j) for x in ends for j in below)])


def _apart(a: tuple[float, float], b: tuple[float, float]) -> float:
    """How far apart (m) two intervals of the wall's length lie (0 where they overlap)."""
    return max(b[0] - a[1], a[0] - b[1], 0.0)


@dataclass(frozen=True)
class Tower:
    """A vertical tower on the ground at ``(x_m, y_m)``: each stone on top of the previous one.

    ``footprint_m``: the side of the square over which each stone is released, centred on the
    previous stone's CoM (on the tower's axis for the first stone); ``max_stones``: the height
    at which planning stops. Lengths in m.
    """

    footprint_m: float = 0.02
    max_stones: int = 12
    x_m: float = 0.0
    y_m: float = 0.0

    kind = "tower"

    def __post_init__(self):
        if self.footprint_m < 0 or self.max_stones < 1:
            raise ValueError("a tower needs a footprint >= 0 and room for at least one stone")

    def to_json(self) -> dict:
        return {"type": "tower", **asdict(self)}

    @property
    def base(self) -> np.ndarray:
        """The foot of the tower's axis (3,), m: the "previous stone" of the first stone."""
        return np.array([self.x_m, self.y_m, 0.0])

    def region(self, top_xy=None) -> Region:
        """Release positions over the previous stone's CoM ``top_xy`` (the axis if None)."""
        x, y = (self.x_m, self.y_m) if top_xy is None else (float(top_xy[0]), float(top_xy[1]))
        h = 0.5 * self.footprint_m
        return Region(x - h, x + h, y - h, y + h)

    def admits(self, fp: FeasiblePose, top: PlacedStone | None, ground: int | None) -> bool:
        """Whether a feasible pose continues the tower: the first stone stands on the ground;
        every other touches the top stone ``top``, not the ground, with its CoM above the top
        stone's (it rests on top of it, not beside it)."""
        if top is None:
            return ground is not None and ground in fp.touching
        if ground is not None and ground in fp.touching:
            return False
        return top.body in fp.touching and fp.pose.p[2] > top.com[2]
