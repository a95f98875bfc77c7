"""Target structures: where stones may go, course by course (Section 3.1's target T).

A :class:`Wall` runs along +x from ``x0_m`` for ``length_m``, centred on y = 0, ``thickness_m``
thick, on the ground (z = 0), built in ``courses`` courses. A :class:`Tower` stacks one stone on
another over a small footprint at the origin.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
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
    """A straight dry-stone wall. Lengths in m. ``joint_m`` (beyond the paper; None: off) lays
    stones tight, as masons lay them: corners with their outer end at the wall's end, a stone
    filling a course from one side with its near end ``joint_m`` to ``joint_m + joint_band_m``
    from its neighbour (:attr:`~drystack.feasible.Region.edge`). The wall options that did not
    pay were retired in issue 43 (git tag ``lab-2026-12``); what the settings were measured to
    do: ``docs/walls-greedy.md``, "Settings and what they were measured to do (Wall)"."""

    length_m: float = 0.32
    """Length of the wall along +x, m."""
    thickness_m: float = 0.07
    """Thickness of the wall across (y), m."""
    courses: int = 4
    """Courses the wall is built in."""
    x0_m: float = 0.0
    """Where the wall starts along x, m."""
    corner_inset_m: float = 0.03
    """How far in from a wall end (or a neighbour) a release band starts, m."""
    corner_band_m: float = 0.03
    """Length of the band along the wall over which a corner's CoM is released, m."""
    corner_offset_m: float | None = None
    """Upper corner band's middle inward of the stone below's CoM, m (None: half band)."""
    release_half_width_m: float = 0.01
    """Half-width across the wall of the band over which stones are released, m."""
    overhang_m: float = 0.015
    """How far a stone may stick out of the wall's footprint, m."""
    min_gap_m: float = 0.05
    """Smallest gap in a course worth filling, m."""
    middle_margin_m: float = 0.03
    """How much narrower, each side, than its gap a closing stone's release band is, m."""
    joint_m: float | None = 0.002
    """Width of the joint a stone is laid from its neighbour, m (None: off, CoM bands)."""
    joint_band_m: float = 0.01
    """Range beyond ``joint_m`` over which a tight-laid stone's near end is released, m."""
    joint_step_m: float = 0.005
    """Pitch of the release positions of a tight-laid stone along the wall, m."""

    kind = "wall"
    RETIRED = {
        "through_fraction": None,
        "fit_spans": False,
        "closing_slack_m": 0.01,
        "bond_m": None,
        "bond_spans_m": None,
        "bond_corners_m": None,
    }
    """The fields retired in issue 43 (git tag ``lab-2026-12``), each at the value that turned
    it off: a wall record may hold any of them at that value
    (:func:`~drystack.records.settings_from_json`); :meth:`to_json` still writes the first three,
    which every plan's target recorded, so that the record (and the benchmarks' cache names
    hashed from it) stays what it was."""

    def __post_init__(self):
        if self.length_m <= 0 or self.thickness_m <= 0 or self.courses < 1:
            raise ValueError("a wall needs a positive length and thickness and at least one course")

    def to_json(self) -> dict:
        retired = ("through_fraction", "fit_spans", "closing_slack_m")
        return {"type": "wall", **asdict(self), **{k: self.RETIRED[k] for k in retired}}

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
            return Region(mid - half, mid + half, -h, h)
        if self.joint_m is not None:
            near, far = self.joint_m, self.joint_m + self.joint_band_m
            if side == "left":
                return Region(lo + near, lo + far, -h, h, "min", self.joint_step_m)
            if side == "right":
                return Region(hi - far, hi - near, -h, h, "max", self.joint_step_m)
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
        flat_tolerance_rad: float,
        max_slope_rad: float,
    ) -> bool:
        """Filter 1's test: whether a stone's top (its normal, slope) at a pose slopes inward.

        Flat tops (within ``flat_tolerance_rad``) pass and tops steeper than ``max_slope_rad``
        fail; any other top must fall toward the interior
        (:func:`~drystack.features.slopes_inward` with :meth:`inward`).
        """
        from drystack.features import slopes_inward

        return slopes_inward(
            top_normal, slope_rad, self.inward(com, role), flat_tolerance_rad, max_slope_rad
        )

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
