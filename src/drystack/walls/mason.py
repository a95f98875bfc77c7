"""The mason's wall planner: courses laid out before they are built, stones chosen among
several, every commit checked as the finished wall will be.

Algorithm 2's order stays (course by course, the two corner stones first, then the middle from
one end until the course closes; from the gap's other end where no middle stone stands, and
from the right corner back where no left corner stands), and Algorithm 1 still decides where a
stone comes to rest (released in PyBullet and kept only where it stays). What differs from
the paper's greedy placement:

- the pile is graded into courses by thickness (:func:`graded`), thickest low;
- each course is first laid out along the wall (:mod:`drystack.walls.layout`): which stones,
  turned which way, so that the course closes at the wall's end with no opening, its joints
  fall over the middles of the stones below, and each stone's thickness fills its bed up to the
  course's line;
- a placement releases the first stone of each of several of the best layouts just over its
  bed, a joint's width from its neighbour, the stones near it dynamic; of the poses where a
  stone stayed, it keeps the one whose top lies nearest the line, flattest, bearing on the
  least steep faces, and from whose far end the rest of the course lays out best;
- a pose is committed only if the wall so far then stands with its stones dynamic, tilted
  toward either face, and, rebuilt from the plan alone (as ``drystack verify`` rebuilds it),
  survives the shake a finished wall is judged by;
- a course left short is laid again (the engine is not asked again what it answered on the
  same structure), and where it stays short the course below is laid again and it on that;
  the finished plan is trimmed until it verifies.

Placed stones are never stepped between placements (candidates settle in runs restored after
each, commits are checked in copies), so the planning world always holds the plan's poses.
``docs/walls.md`` says what each of these bought.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from drystack import __version__
from drystack.commit import Check, CommitContext, first_failure, mason_checks
from drystack.errors import DrystackError
from drystack.feasible import (
    FeasiblePose,
    FeasibleRun,
    HullTops,
    evaluate_starts,
    release_pose,
)
from drystack.physics import Snapshot, World
from drystack.plan import Plan, Step
from drystack.stones import Stone
from drystack.targets import PlacedStone, Wall
from drystack.verify import verify
from drystack.walls.config import MasonConfig
from drystack.walls.layout import Bed, Lay, LayoutConfig, graded, joint_miss, layout, lays
from drystack.walls.quality import COMPLETE_STONES, openings

if TYPE_CHECKING:
    from drystack.parallel import CandidatePool
    from drystack.walls.layout import Layout

Progress = Callable[[int, int, str], None]


@dataclass
class Placement:
    """What one placement did: the candidates released, how many stayed, which failed the
    commit checks, and the step it committed (None: the slot stays open)."""

    course: int
    role: str
    released: int = 0
    stayed: int = 0
    failed: dict[str, int] = field(default_factory=dict)
    layouts: int = 0
    step: Step | None = None


@dataclass(frozen=True)
class _Saved:
    snapshot: object
    placed: dict
    steps: list
    remaining: list
    placements: int
    shortfalls: dict


@dataclass(frozen=True)
class _Candidate:
    lay: Lay
    pose: FeasiblePose
    score: float
    x_range: tuple[float, float]


class MasonPlanner:
    """Plans a :class:`~drystack.targets.Wall` as a mason lays one (see the module)."""

    def __init__(
        self,
        stones: list[Stone],
        wall: Wall,
        config: MasonConfig = MasonConfig(),
        seed: int = 0,
        progress: Progress | None = None,
        pool: CandidatePool | None = None,
        checks: list[Check] | None = None,
    ):
        if len(stones) < 2 * wall.courses:
            raise DrystackError(
                f"too few stones: {len(stones)} for a {wall.courses}-course wall "
                "(each course needs at least its two corner stones)"
            )
        ids = [s.id for s in stones]
        if len(set(ids)) != len(ids):
            raise DrystackError("two stones share an id; stone ids must be unique")
        self.stones = list(stones)
        self.wall = wall
        self.config = config
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.progress = progress
        self.pool = pool
        self.checks = mason_checks(config) if checks is None else list(checks)
        # What a release or a commit check found, by the world's state it started from: a
        # course laid again meets the same structures as it did before, and the engine answers
        # alike from a like state (World.refresh), so it is not asked twice (kept per course while
        # it may be laid again).
        self._runs: dict[tuple, FeasibleRun] = {}
        self._failures: dict[Snapshot, str | None] = {}
        self._memo: dict[int, tuple[dict, dict]] = {}  # the two, per course still to be laid
        self.max_width_m = wall.thickness_m + 2 * wall.overhang_m
        self.layout_config = replace(config.layout, max_width_m=self.max_width_m)

    # -- the wall ------------------------------------------------------------------------

    def plan(self) -> Plan:
        t0 = time.perf_counter()
        wall = self.wall
        self.placements: list[Placement] = []
        self.steps: list[Step] = []
        self.placed: dict[int, PlacedStone] = {}
        self.shortfalls: list[str] = []
        self.retries: list[dict] = []
        # a stone's order in the set is no preference: the rng shuffles it once
        order = self.rng.permutation(len(self.stones))
        self.remaining = [self.stones[i] for i in order]
        self.expected = self._expected_stones()
        self.grade = graded(self.stones, wall.courses)
        with World(self.config.physics) as world:
            self.world = world
            for s in self.stones:  # every body up front, so replays see the same world
                world.body(s)
            self._plan_courses()
            self._trim_to_verify()
            self.shortfalls = [m for c in sorted(self.notes) for m in self.notes[c]]
        seconds = time.perf_counter() - t0
        self._report("done")
        return self._plan(seconds)

    def _plan(self, seconds: float) -> Plan:
        wall = self.wall
        per_course = [sum(p.course == c for p in self.placed.values()) for c in range(wall.courses)]
        released = sum(p.released for p in self.placements)
        stayed = sum(p.stayed for p in self.placements)
        failed: dict[str, int] = {}
        for p in self.placements:
            for k, n in p.failed.items():
                failed[k] = failed.get(k, 0) + n
        metrics = {
            "stones_per_course": per_course,
            "stones_placed": len(self.steps),
            "planning_seconds": seconds,
            "seconds_per_stone": seconds / max(1, len(self.steps)),
            "placements_attempted": len(self.placements),
            "placements_failed": sum(p.step is None for p in self.placements),
            "candidates": released,
            "feasible": stayed,
            "failed_checks": failed,
            "shortfalls": list(self.shortfalls),
            "course_retries": list(self.retries),
            "trimmed": list(self.trimmed),
        }
        return Plan(
            target=wall.to_json(),
            stones={s.id: s for s in self.stones},
            steps=list(self.steps),
            seed=self.seed,
            parameters={
                "policy": "mason",
                "planner": self.config.to_json(),
                "drystack": __version__,
            },
            metrics=metrics,
            unplaced=[s.id for s in self.remaining],
        )

    def _expected_stones(self) -> int:
        mean_len = float(np.mean([s.extents_m[1] for s in self.stones]))
        per = max(2, int(round(self.wall.length_m / mean_len)))
        return min(len(self.stones), per * self.wall.courses)

    def _report(self, what: str) -> None:
        if self.progress is not None:
            total = max(self.expected, len(self.steps))
            self.progress(len(self.steps), total, what)

    def _plan_courses(self) -> None:
        """Algorithm 2's courses. A course left short (:meth:`_course_score`) is laid again
        from where it began, each stone's cost in the layout moved at random
        (``retry_bias_m`` s.d.), up to ``course_retries`` times, and the best attempt kept;
        one still short is laid again on another bed (:meth:`_relay`)."""
        wall = self.wall
        self.bias: dict[str, float] = {}
        self.notes: dict[int, list[str]] = {}
        course = 0
        starts: dict[int, _Saved] = {}
        while course < wall.courses:
            starts[course] = self._save()
            if not self._lay_course(course) and course > 0:
                self._relay(course, starts[course - 1])
            if not any(p.course == course for p in self.placed.values()):
                break
            course += 1
            self._memo.pop(course - 2, None)  # laid again no more
        self.shortfalls = [m for c in sorted(self.notes) for m in self.notes[c]]

    def _trim_to_verify(self) -> None:
        """Take the last stones off until the plan stands rebuilt from its poses as ``drystack
        verify`` checks it (``verify_s``, ``verify_tolerance_m``): a stone that passed its own
        commit (2 s) may still creep past the tolerance over 5 s."""
        cfg = self.config
        self.trimmed: list[str] = []
        while self.steps:
            plan = Plan(self.wall.to_json(), {s.id: s for s in self.stones}, self.steps, self.seed)
            if verify(plan, cfg.verify_s, cfg.verify_tolerance_m, cfg.physics).passed:
                return
            step = self.steps.pop()
            for record in self.placements:
                if record.step is step:
                    record.step = None
            body = self.world.body_of(step.stone)
            del self.placed[body]
            self.world.park(body)
            self.remaining.append(self.world.stone_of(body))
            self.trimmed.append(step.stone)
            self.notes.setdefault(step.course, []).append(
                f"course {step.course + 1}: {step.stone} taken off again (the plan did not "
                f"stand {cfg.verify_s:g} s rebuilt)"
            )

    def _relay(self, course: int, start: _Saved) -> None:
        """Lay the course below ``course`` again from ``start`` (where it began) with random
        costs, then ``course`` on the bed it leaves (unless the course below, complete before,
        is short), up to ``relays`` times while either is short, and keep the best pair: a
        course that does not close on its bed may close on another."""
        best = (self._pair_score(course), self._save())
        for _ in range(self.config.relays):
            self._restore(start)
            if not self._lay_course(course - 1, shuffled=True) and best[0][1]:
                continue  # the course below was complete, and is not: no better pair
            self._lay_course(course)
            score = self._pair_score(course)
            self.retries.append({"course": course, "relay": True, "score": list(score)})
            if score > best[0]:
                best = (score, self._save())
            if score[0]:
                break
        self._restore(best[1])

    def _pair_score(self, course: int) -> tuple:
        """(both complete, the course below complete, then :meth:`_course_score` of
        ``course`` and of the course below) of a course and the one below it."""
        below, here = self._course_score(course - 1), self._course_score(course)
        return (below[0] and here[0], below[0], *here, *below)

    def _lay_course(self, course: int, shuffled: bool = False) -> bool:
        """Lay ``course`` (with random costs from the first attempt where ``shuffled``), and
        again with random costs up to ``course_retries`` more times while it is short; leaves
        the best attempt in place and says whether it is complete."""
        cfg = self.config
        start = self._save()
        self._runs, self._failures = self._memo.setdefault(course, ({}, {}))
        best: tuple[tuple, _Saved] | None = None
        latest = True
        for attempt in range(cfg.course_retries + 1):
            if attempt:
                self._restore(start)
            if attempt or shuffled:
                self.bias = {
                    s.id: float(self.rng.normal(0.0, cfg.retry_bias_m)) for s in self.stones
                }
            self.notes[course] = []
            self._course(course)
            score = self._course_score(course)
            latest = best is None or score > best[0]
            if latest:
                best = (score, self._save())
            if score[0]:
                break
            self.retries.append({"course": course, "attempt": attempt, "score": list(score)})
        if not latest:
            self._restore(best[1])
        self.bias = {}
        return bool(best[0][0])

    def _bias(self) -> dict[str, float]:
        """What laying each stone left costs beyond its fit (m): a stone graded for a higher
        course ``grade_cost_m`` per course between, one graded for a lower course a third of
        that, and a retry's random share."""
        out = {}
        for s in self.remaining:
            d = self.grade[s.id] - self.course_now
            cost = self.config.grade_cost_m * (d if d > 0 else -d / 3)
            out[s.id] = cost + self.bias.get(s.id, 0.0)
        return out

    def _course_score(self, course: int) -> tuple:
        """(complete, stones counted up to :data:`COMPLETE_STONES`, less the widest opening,
        stones) of a course just laid: the larger, the better."""
        stones = [p for p in self.placed.values() if p.course == course]
        widest = max(openings(self.wall, stones))
        n = len(stones)
        ok = n >= COMPLETE_STONES and widest <= self.config.max_opening_m
        return (ok, min(n, COMPLETE_STONES), -round(widest, 3), n)

    def _save(self) -> _Saved:
        saved = _Saved(
            self.world.snapshot(),
            dict(self.placed),
            list(self.steps),
            list(self.remaining),
            len(self.placements),
            {c: list(m) for c, m in self.notes.items()},
        )
        return saved

    def _restore(self, saved: _Saved) -> None:
        self.world.restore(saved.snapshot)
        self.placed = dict(saved.placed)
        self.steps = list(saved.steps)
        self.remaining = list(saved.remaining)
        self.notes = {c: list(m) for c, m in saved.shortfalls.items()}
        self.placements = self.placements[: saved.placements]

    # -- one course (Algorithm 2) -----------------------------------------------------------

    def _course(self, course: int) -> None:
        wall, cfg = self.wall, self.layout_config
        below = [p for p in self.placed.values() if p.course == course - 1]
        self.joints_below = [j for j in wall.joints(below) if j[0] > wall.x0_m and j[1] < wall.x1_m]
        self.bed = self._bed()
        self.line = self._line(course)
        # the stones left shared out over the courses left
        self.ration = min(
            self.config.max_course_stones,
            max(3, len(self.remaining) // (wall.courses - course)),
        )
        self.course_now = course
        self._report(f"course {course + 1}: left corner")
        left = self._place(course, "corner", wall.x0_m, wall.x1_m, "left")
        if left is None:
            self.notes[course].append(f"course {course + 1}: no corner stone stays at the left end")
        self._report(f"course {course + 1}: right corner")
        reach = wall.x0_m - cfg.joint_m if left is None else left[1]
        right = self._place(course, "corner", reach, wall.x1_m, "right")
        if right is None:
            self.notes[course].append(
                f"course {course + 1}: no corner stone stays at the right end"
            )
            if left is None:
                return
            right = (wall.x1_m + cfg.joint_m, wall.x1_m + cfg.joint_m)
        # from the left corner toward the right (without one, from the right corner back);
        # where a stone stands at neither try, on from the gap's other end
        side = "gap" if left is not None else "back"
        turned = side == "back"
        start, end = reach, right[0]
        while end - start > self._shortest():
            self._report(f"course {course + 1}: middle")
            placed = self._place(course, "middle", start, end, side)
            if placed is None:
                if turned:
                    break
                side, turned = "back", True
                continue
            if side == "gap":
                start = placed[1]
            else:
                end = placed[0]
        stones = [p for p in self.placed.values() if p.course == course]
        widest = max(openings(wall, stones))
        if widest > self.config.max_opening_m:
            self.notes[course].append(
                f"course {course + 1}: an opening of {widest * 1000:.0f} mm that no stone left fills"
            )

    def _items(self) -> list[Lay]:
        """The lays of the stones left that this course may use: below the top course only
        those whose top is a bed for the next (:attr:`~drystack.walls.layout.Lay.top_flat` of
        at least ``min_top_flat``), so that peaked stones are kept for the top."""
        out = [lay for s in self.remaining for lay in lays(s)]
        if self.course_now < self.wall.courses - 1:
            out = [lay for lay in out if lay.top_flat >= self.config.min_top_flat]
        return out

    def _budget(self) -> LayoutConfig:
        """The layout's settings with as many stones as the course's ration leaves."""
        laid = sum(p.course == self.course_now for p in self.placed.values())
        return replace(self.layout_config, max_stones=max(1, self.ration - laid))

    def _shortest(self) -> float:
        """The shortest length (m) along the wall any stone left can be laid in."""
        lengths = [
            lay.length_m
            for s in self.remaining
            for lay in lays(s)
            if lay.width_m <= self.max_width_m
        ]
        return min(lengths, default=np.inf) + self.layout_config.joint_m

    def _bed(self) -> Bed:
        """The structure's height along the wall (across its thickness, the highest point)."""
        wall, step = self.wall, 0.002
        xs = np.arange(wall.x0_m - 0.02, wall.x1_m + 0.02, step)
        ys = np.linspace(-0.35 * wall.thickness_m, 0.35 * wall.thickness_m, 7)
        xy = np.array([(x, y) for x in xs for y in ys])
        heights = HullTops(self.world)(xy).reshape(len(xs), len(ys)).max(axis=1)
        return Bed(float(xs[0]), step, heights)

    def _line(self, course: int) -> float:
        """The course's line (m): the bed's typical height along the wall plus a thickness
        graded from the stones left (the thickest share, in proportion to the courses left)."""
        share = [
            min(lay.height_m for lay in lays(s))
            for s in self.remaining
            if self.grade[s.id] == course
        ]
        if not share:
            share = [min(lay.height_m for lay in lays(s)) for s in self.remaining]
        inside = (
            (self.bed.heights_m[10:-10]) if len(self.bed.heights_m) > 20 else self.bed.heights_m
        )
        base = float(np.median(inside)) if course > 0 else 0.0
        return base + float(np.median(share))

    # -- one placement (Algorithm 3, choosing among stones) ----------------------------------

    def _layouts(self, start: float, end: float, side: str) -> list[Layout]:
        """Layouts from ``start`` to ``end`` whose ``side`` stone (``left``: the first,
        ``right``: the last, ``gap``: the first, ``back``: the last) differs, best first, up
        to ``choices``."""
        cfg = self._budget()
        items = self._items()
        at_wall_start = side == "left"
        closes_at_wall = side in ("left", "right")
        close = cfg if closes_at_wall else replace(cfg, close_over_m=0.0)
        stop = end if closes_at_wall else end - cfg.joint_m
        out: list[Layout] = []
        used: set[str] = set()
        for _ in range(self.config.choices):
            lay_out = layout(
                items,
                start,
                stop,
                self.bed,
                self.line,
                self.joints_below,
                close,
                joint_at_start=not at_wall_start,
                used=frozenset(used),
                bias=self._bias(),
            )
            if not lay_out.slots:
                break
            out.append(lay_out)
            used.add(_side_slot(lay_out, side).lay.stone.id)
        return out

    def _place(
        self, course: int, role: str, start: float, end: float, side: str
    ) -> tuple[float, float] | None:
        """Lay one stone between ``start`` and ``end`` along the wall (``side``: ``left``
        corner at ``start``, ``right`` corner at ``end``, or the next stone of the ``gap``
        from ``start``, or laid ``back`` from ``end``); its extent along the wall, or None
        where none stays and stands. Where no stone of the first releases stays and stands, the
        same layouts' stones are released once more ``second_try_m`` farther in from the
        wall's end or the neighbour (a mason sets a stone a little in rather than leave the
        course short)."""
        record = Placement(course, role)
        self.placements.append(record)
        layouts = self._layouts(start, end, side)
        record.layouts = len(layouts)
        tries = [0.0] + ([self.config.second_try_m] if self.config.second_try_m > 0 else [])
        for further in tries if layouts else []:
            placed = self._try(layouts, course, role, start, end, side, further, record)
            if placed is not None:
                return placed
        return None

    def _try(
        self,
        layouts: list[Layout],
        course: int,
        role: str,
        start: float,
        end: float,
        side: str,
        further: float,
        record: Placement,
    ) -> tuple[float, float] | None:
        """Release the first stone of each of ``layouts`` (``further`` m farther in; the stone
        that closes the course: 6 mm either way of the gap's middle) and commit the best pose
        that stands; its extent along the wall, or None."""
        wall, cfg = self.wall, self.layout_config
        candidates: list[_Candidate] = []
        for lay_out in layouts:
            lay = _side_slot(lay_out, side).lay
            if side == "left":
                x = wall.x0_m - lay.x_lo_m + further
                shifts = list(self.config.insets_m)
            elif side == "right":
                x = wall.x1_m - lay.x_hi_m - further
                shifts = [-s for s in self.config.insets_m]
            elif len(lay_out.slots) == 1:  # the stone that closes the course: centred
                x = 0.5 * (start + end) - 0.5 * (lay.x_lo_m + lay.x_hi_m)
                shifts = [0.0, -0.002, 0.002] if not further else [-0.006, 0.006]
            elif side == "back":
                x = end - cfg.joint_m - lay.x_hi_m - further
                shifts = [-s for s in self.config.shifts_m]
            else:
                x = start + cfg.joint_m - lay.x_lo_m + further
                shifts = list(self.config.shifts_m)
            xs = [x + s for s in shifts]
            candidates += self._release(lay, xs, course, side, start, end, record)
        candidates.sort(key=lambda c: c.score)
        for cand in candidates:
            failure = self._commit(cand, course, role, record)
            if failure is None:
                return cand.x_range
            record.failed[failure] = record.failed.get(failure, 0) + 1
        return None

    def _release(
        self,
        lay: Lay,
        xs: list[float],
        course: int,
        side: str,
        start: float,
        end: float,
        record: Placement,
    ) -> list[_Candidate]:
        """Release ``lay``'s stone with its CoM over each of ``xs`` (across the wall, its hull
        centred over :meth:`_bed_middle`, swayed by ``sways_m``), just over the structure;
        score the poses where it stayed."""
        stone, world = lay.stone, self.world
        body = world.body(stone)
        if not world.is_parked(body):
            world.park(body)
        tops = HullTops(world)
        middles = [self._bed_middle(x + lay.x_lo_m, x + lay.x_hi_m) for x in xs]
        starts = [
            release_pose(
                world,
                stone,
                np.array([x, middle + y - lay.y_mid_m]),
                lay.rotation,
                self.config.settle.clearance_m,
                tops,
            )
            for x, middle in zip(xs, middles, strict=True)
            for y in self.config.sways_m
        ]
        key = (world.snapshot(), tuple(starts))
        run = self._runs.get(key)
        if run is None:
            run = evaluate_starts(world, stone, starts, self.config.settle, pool=self.pool)
            self._runs[key] = run
        record.released += len(starts)
        record.stayed += len(run.poses)
        hull = np.vstack(stone.parts)
        up = np.array(lay.top_normal)
        out = []
        for fp in run.poses:
            pts = fp.pose.apply(hull)
            lo, hi = float(pts[:, 0].min()), float(pts[:, 0].max())
            top = float(pts[:, 2].max())
            tilt = float(np.arccos(min(1.0, abs(fp.pose.rotation.apply(up)[2]))))
            score = (
                abs(top - self.line)
                + self.config.flat_weight_m * tilt
                + self.config.slope_weight_m * _bearing_slope(fp)
            )
            if side == "left" or side == "gap":
                score += self._rest_cost(hi, end, side)
            elif side == "back":
                score += self._rest_cost(start, lo, side)
            else:
                score += float(
                    joint_miss(np.array([lo]), self.joints_below, self.layout_config.bond_m)[0]
                    / self.layout_config.bond_m
                    * self.layout_config.joint_cost_m
                )
            out.append(_Candidate(lay, fp, score, (lo, hi)))
        return out

    def _bed_middle(self, lo: float, hi: float) -> float:
        """Where across the wall (m, y) the course below bears a stone laid from ``lo`` to ``hi``
        along it: the middle of the stones below across the wall, weighted by how far each
        runs under it (0 on the ground), kept within ``bed_middle_max_m`` of the wall's
        middle line."""
        world = self.world
        weights, middles = [], []
        for body, p in self.placed.items():
            if p.course != self.course_now - 1:
                continue
            under = min(hi, p.x_range[1]) - max(lo, p.x_range[0])
            if under <= 0:
                continue
            y = world.pose(body).apply(np.vstack(world.stone_of(body).parts))[:, 1]
            weights.append(under)
            middles.append(0.5 * (y.min() + y.max()))
        if not weights:
            return 0.0
        limit = self.config.bed_middle_max_m
        return float(np.clip(np.average(middles, weights=weights), -limit, limit))

    def _rest_cost(self, reach: float, end: float, side: str) -> float:
        """What laying the rest of the course from ``reach`` to ``end`` costs (its layout's),
        the new stone's joint (at ``reach``; laid ``back``, at ``end``) against the joints
        below included."""
        cfg = replace(self._budget(), max_stones=max(1, self._budget().max_stones - 1))
        if end - reach <= cfg.close_under_m + cfg.joint_m:
            return 0.0
        at = end if side == "back" else reach
        joint = float(joint_miss(np.array([at]), self.joints_below, cfg.bond_m)[0])
        close = cfg if side == "left" else replace(cfg, close_over_m=0.0)
        stop = end if side == "left" else end - cfg.joint_m
        rest = layout(
            self._items(),
            reach,
            stop,
            self.bed,
            self.line,
            self.joints_below,
            replace(close, beam=16),
            joint_at_start=True,
            bias=self._bias(),
        )
        cost = rest.cost if np.isfinite(rest.cost) else cfg.opening_cost * (end - reach)
        return cost + cfg.joint_cost_m * joint / cfg.bond_m

    # -- the commit ------------------------------------------------------------------------

    def _commit(self, cand: _Candidate, course: int, role: str, record: Placement) -> str | None:
        """Put the candidate's stone into the wall if the wall then passes the commit checks
        (:func:`~drystack.commit.mason_checks`: with the stones within ``reach_m`` dynamic it
        stands and holds tilted toward either face; the plan so far, rebuilt from its poses
        alone, survives the shake finished walls are judged by); the check that failed
        otherwise (``stand``, ``tilt``, ``shake``)."""
        world, cfg = self.world, self.config
        stone = cand.lay.stone
        body = world.body(stone)
        world.set_static(body, True)
        world.set_pose(body, cand.pose.pose)
        step = Step(
            stone=stone.id,
            pose=cand.pose.pose,
            course=course,
            role=role,
            filter_sizes={"released": record.released, "stayed": record.stayed},
            features={
                "score": cand.score,
                "header": cand.lay.header,
                "x_range_m": list(cand.x_range),
                "line_m": self.line,
            },
            trial=1,
            candidates=record.released,
        )
        context = CommitContext(
            world,
            body,
            [*self.placed, body],
            cfg.physics,
            plan=lambda: self._plan_with(step),
            placed=self.placed,
        )
        state = world.snapshot()
        if state in self._failures:
            failure = self._failures[state]
        else:
            failure = self._failures[state] = first_failure(self.checks, context)
        if failure is not None:
            world.park(body)
            return failure
        self.steps.append(step)
        record.step = step
        self.placed[body] = PlacedStone.at(body, stone, cand.pose.pose, course, role)
        self.remaining.remove(stone)
        self.bed = self._bed()
        return None

    def _plan_with(self, step: Step) -> Plan:
        return Plan(
            target=self.wall.to_json(),
            stones={s.id: s for s in self.stones},
            steps=[*self.steps, step],
            seed=self.seed,
        )


def _side_slot(lay_out: Layout, side: str):
    """The slot of ``lay_out`` a placement on ``side`` lays: the last laid from the right
    (``right``, ``back``), else the first."""
    return lay_out.slots[-1] if side in ("right", "back") else lay_out.slots[0]


def _bearing_slope(fp: FeasiblePose) -> float:
    """How steep (rad) the faces a settled stone bears on are: the angle of its contacts'
    normals from vertical, averaged by their normal forces (0 for a stone on level beds; a
    stone wedged on the shoulders of the stones below rocks or slides when the wall tilts)."""
    forces = np.array([c.normal_force_n for c in fp.contacts])
    if len(forces) == 0 or forces.sum() <= 0:
        return np.pi / 2
    angles = np.arccos(np.clip([abs(c.normal[2]) for c in fp.contacts], 0.0, 1.0))
    return float(np.dot(forces, angles) / forces.sum())


def plan_mason_wall(
    stones: list[Stone],
    wall: Wall = Wall(),
    config: MasonConfig = MasonConfig(),
    seed: int = 0,
    progress: Progress | None = None,
    pool: CandidatePool | None = None,
    checks: list[Check] | None = None,
) -> Plan:
    """Plan a wall as a mason lays one (:class:`MasonPlanner`; ``checks``: the commit's
    checks instead of those of ``config``, :func:`~drystack.commit.mason_checks`)."""
    return MasonPlanner(stones, wall, config, seed, progress, pool, checks).plan()
