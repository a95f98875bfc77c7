"""Algorithm 2 of the paper, the greedy wall planner's courses: each course's two corners, then
its middle until no gap worth filling is left; where a course lies (its bed and the line it is
levelled to) and which stones fit it (:func:`fit_bin`, :func:`span_misfit`). The placements
themselves (Algorithm 3) and their commit checks are :class:`drystack.planner.WallPlanner`'s."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from drystack.feasible_config import Region
from drystack.stones import Stone
from drystack.targets import PlacedStone


def fit_bin(stone: Stone, need_m: float, bin_m: float, span_m: float | None = None) -> int:
    """How far ``stone``'s thickness (its smallest extent) is from ``need_m``, in bins of
    ``bin_m``: the order in which a levelled course tries its stones. With ``span_m``, plus how
    far the length it can span along the wall is from ``span_m``: lying flat and turned, from
    its middle extent (across the wall) to the diagonal of its two largest (turned diagonally)."""
    thin, middle, long = sorted(stone.extents_m)
    misfit = abs(thin - need_m)
    if span_m is not None:
        misfit += span_misfit(stone, ((span_m, span_m),))
    return round(misfit / bin_m)


def span_misfit(stone: Stone, spans_m: tuple[tuple[float, float], ...]) -> float:
    """How far (m) the lengths ``stone`` can span along the wall, lying flat and turned (from
    its middle extent, across the wall, to the diagonal of its two largest), are from the
    nearest of the intervals ``spans_m``: 0 where it can span one of them."""
    _, middle, long = sorted(stone.extents_m)
    reach = float(np.hypot(middle, long))
    return min(max(0.0, middle - hi, lo - reach) for lo, hi in spans_m)


def _overlaps(a: tuple[float, float], b: tuple[float, float]) -> bool:
    return a[0] < b[1] and b[0] < a[1]


class CourseLayout:
    """Algorithm 2 for :class:`~drystack.planner.WallPlanner`, which it is a part of: the
    courses one after the other, each its two corners and then its middle, and where a course
    lies. It reads the planner's ``wall``, ``config``, ``world``, ``stones``, ``remaining`` and
    ``placed`` ({body: :class:`~drystack.targets.PlacedStone`}), and places with its
    ``_place(course, role, region, gap)`` (Algorithm 3) and reports with its ``_report``."""

    def _plan_courses(self, expected: int) -> None:
        """Algorithm 2's courses, up to the first that gets no stone."""
        self.reseated_m = 0.0  # with reseat: the farthest a stone was put back (m)
        for course in range(self.wall.courses):
            self._plan_course(course, expected)
            if not self._course(course):
                break  # a course with no stone: nothing to lay the next one on

    def _plan_course(self, course: int, expected: int) -> None:
        """One course of Algorithm 2: its two corners, then the middle until no gap is left."""
        wall = self.wall
        for side in ("left", "right"):
            self._report(expected, f"course {course + 1}: {side} corner")
            self._place(
                course, "corner", wall.corner_region(side, self._outermost(course - 1, side))
            )
        blocked: list[tuple[float, float]] = []
        while self.remaining:
            gaps = [
                g
                for g in wall.gaps(self._course(course))
                if not any(_overlaps(g, b) for b in blocked)
            ]
            if not gaps:
                break
            self._report(expected, f"course {course + 1}: middle")
            # Close the gap from one end, else from the other, before giving it up.
            first = ("left", "right")[len(self._course(course)) % 2]
            regions = [
                wall.middle_region(gaps[0], s)
                for s in (first, "right" if first == "left" else "left")
            ]
            if all(
                self._place(course, "middle", r, gaps[0]) is None for r in dict.fromkeys(regions)
            ):
                blocked.append(gaps[0])

    def _expected_stones(self) -> int:
        mean_len = float(np.mean([s.extents_m[0] for s in self.stones]))
        per = max(2, int(round(self.wall.length_m / mean_len)))
        return min(len(self.stones), per * self.wall.courses)

    def _hull(self, body: int) -> np.ndarray:
        """The vertices (n, 3) of ``body``'s collision parts where it lies now, m."""
        return self.world.pose(body).apply(np.vstack(self.world.stone_of(body).parts))

    def _lies_over(self, region: Region) -> Region:
        """Where along the wall a stone released over ``region`` comes to lie: the region
        itself, or, for a region of the stones' ends (:attr:`~drystack.feasible.Region.edge`),
        the region grown by the remaining stones' median length the way the stones reach."""
        if region.edge is None:
            return region
        length = float(np.median([max(s.extents_m) for s in self.remaining]))
        if region.edge == "min":
            return replace(region, x_max=region.x_max + length, edge=None)
        return replace(region, x_min=region.x_min - length, edge=None)

    def _bed_height(self, course: int, region: Region) -> float:
        """The highest point (m; 0 on the ground) of the courses below ``course`` within
        ``bed_margin_m`` of ``region`` along the wall: where a stone released there comes to
        rest."""
        m, z = self.config.bed_margin_m, 0.0
        for b, p in self.placed.items():
            if p.course < course:
                v = self._hull(b)
                near = (v[:, 0] >= region.x_min - m) & (v[:, 0] <= region.x_max + m)
                if near.any():
                    z = max(z, float(v[near, 2].max()))
        return z

    def _course_line(self, course: int, region: Region) -> float:
        """The top (m) that ``course`` is levelled to: the mean top of its corner stones placed
        so far; before any, the bed under ``region`` plus the remaining stones' median thickness."""
        tops = [
            float(self._hull(b)[:, 2].max())
            for b, p in self.placed.items()
            if p.course == course and p.role == "corner"
        ]
        if tops:
            return float(np.mean(tops))
        thickness = np.median([min(s.extents_m) for s in self.remaining])
        return self._bed_height(course, region) + float(thickness)

    def _course(self, course: int) -> list[PlacedStone]:
        return [p for p in self.placed.values() if p.course == course]

    def _outermost(self, course: int, side: str) -> PlacedStone | None:
        """The stone of ``course`` nearest the wall's ``side`` end (None below the first course)."""
        stones = self._course(course)
        if course < 0 or not stones:
            return None
        return (
            min(stones, key=lambda p: p.com[0])
            if side == "left"
            else max(stones, key=lambda p: p.com[0])
        )
