"""Planning (Algorithms 2 and 3 of the paper): walls course by course, corners first.

In parts: the settings (:mod:`drystack.planner_config`), the courses (Algorithm 2,
:mod:`drystack.wall_courses`), the structure's own motion in the commit's tests
(:mod:`drystack.motion`), the commit's checks (:mod:`drystack.commit`); here the placements
(Algorithm 3), what their commits check the checks on, and :func:`plan_wall`. Every name of those parts that was imported from here still is.

Algorithm 2: for each course, place the two corner stones at the course's extrema, then fill the
middle of the course until no gap worth filling is left. Algorithm 3, for each placement: draw a
random remaining stone, generate its feasible poses (Algorithm 1) over the placement's region,
keep those in the target, filter them (the policy), place one of the survivors; else try another
stone, up to a maximum number of trials. Placed stones stay dynamic in the structure.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from drystack import __version__
from drystack.commit import Check, commit_drop, wall_checks
from drystack.errors import DrystackError
from drystack.feasible import FeasiblePose, Region, feasible_poses
from drystack.features import pose_features
from drystack.geometry import Pose, rotation_angle, translation_distance
from drystack.motion import BareMotion, MeasuredMotion, bare_motion, tilt_test
from drystack.physics import World
from drystack.plan import Plan, Step
from drystack.planner_config import HEADER_YAW_SPREAD_DEG, PlannerConfig
from drystack.policies import WALL_FILTERS, Candidate, PlacementContext, Policy, WallFilter
from drystack.stones import Stone
from drystack.targets import PlacedStone, Wall
from drystack.wall_courses import CourseLayout, fit_bin, span_misfit

if TYPE_CHECKING:
    from drystack.parallel import CandidatePool

__all__ = [  # with those of its parts that callers import from here
    "HEADER_YAW_SPREAD_DEG",
    "BareMotion",
    "MeasuredMotion",
    "PlacementRecord",
    "PlannerConfig",
    "Progress",
    "WallPlanner",
    "bare_motion",
    "fit_bin",
    "plan_wall",
    "span_misfit",
    "tilt_test",
]

Progress = Callable[[int, int, str], None]


@dataclass
class PlacementRecord:
    """What one call of Algorithm 3 did: per trial, the stone, candidates, feasible, in-target
    and filter set sizes."""

    course: int
    role: str
    trials: list[dict] = field(default_factory=list)
    step: Step | None = None
    budget_exhausted: bool = False
    gave_up: bool = False
    line_m: float | None = None
    need_m: float | None = None
    span_m: float | None = None


class WallPlanner(CourseLayout):
    """Plans a :class:`~drystack.targets.Wall` from a stone set: Algorithm 2's courses
    (:class:`~drystack.wall_courses.CourseLayout`), Algorithm 3's placements (here) and their
    commits (:mod:`drystack.commit`)."""

    def __init__(
        self,
        stones: list[Stone],
        wall: Wall,
        policy: Policy | None = None,
        config: PlannerConfig = PlannerConfig(),
        seed: int = 0,
        progress: Progress | None = None,
        pool: CandidatePool | None = None,
        checks: list[Check] | None = None,
    ):
        if len(stones) < 2 * wall.courses:
            raise DrystackError(
                f"too few stones: {len(stones)} for a {wall.courses}-course wall (each course needs at least its two corner stones)"
            )
        ids = [s.id for s in stones]
        if len(set(ids)) != len(ids):
            raise DrystackError("two stones share an id; stone ids must be unique")
        self.stones = list(stones)
        self.wall = wall
        self.policy = policy or WallFilter()
        self.config = config
        self.seed = seed
        self.progress = progress
        self.pool = pool
        self.checks = wall_checks(config) if checks is None else list(checks)
        self.rng = np.random.default_rng(seed)
        self.records: list[PlacementRecord] = []
        self._bare: BareMotion | None = None

    # -- Algorithm 2 --------------------------------------------------------------------------

    def plan(self) -> Plan:
        t0 = time.perf_counter()
        wall = self.wall
        with World(self.config.physics) as world:
            self.world = world
            for s in self.stones:  # every body up front, so replays see the same world
                world.body(s)
            self.remaining = list(self.stones)
            self.placed: dict[int, PlacedStone] = {}
            self.steps: list[Step] = []
            expected = self._expected_stones()
            self._plan_courses(expected)

            self._report(len(self.steps), "done")
            drift = [
                (
                    translation_distance(st.pose, world.pose(world.body_of(st.stone))),
                    rotation_angle(st.pose, world.pose(world.body_of(st.stone))),
                )
                for st in self.steps
            ]
            height = max(
                (
                    float(world.pose(b).apply(world.stone_of(b).vertices)[:, 2].max())
                    for b in self.placed
                ),
                default=0.0,
            )
        seconds = time.perf_counter() - t0
        per_course = [len(self._course(c)) for c in range(wall.courses)]
        trials = [t for r in self.records for t in r.trials]
        metrics = {
            "stones_per_course": per_course,
            "stones_placed": len(self.steps),
            "height_m": height,
            "planning_seconds": seconds,
            "seconds_per_stone": seconds / max(1, len(self.steps)),
            "placements_attempted": len(self.records),
            "placements_failed": sum(r.step is None for r in self.records),
            "trials": len(trials),
            "candidates": sum(t["candidates"] for t in trials),
            "feasible": sum(t["feasible"] for t in trials),
            "in_target": sum(t["in_target"] for t in trials),
            # how far placed stones moved while the rest of the wall was planned on them
            "max_settling_m": max((d for d, _ in drift), default=0.0),
            "max_settling_rad": max((a for _, a in drift), default=0.0),
            "settling_m": [d for d, _ in drift],
            # (with reseat the stones end where the plan puts them, so the settling above is
            # nil; what they crept is what reseating undid)
            **({"max_reseated_m": self.reseated_m} if self.config.reseat else {}),
            # every call of Algorithm 3: per trial, the stone and what became of its candidates
            "placements": [
                {
                    "course": r.course,
                    "role": r.role,
                    "placed": r.step.stone if r.step else None,
                    "trials": r.trials,
                    "budget_exhausted": r.budget_exhausted,
                    **({"gave_up": True} if r.gave_up else {}),
                    "line_m": r.line_m,
                    "need_m": r.need_m,
                    "span_m": r.span_m,
                }
                for r in self.records
            ],
        }

        parameters = {"policy": self.policy.name}
        filters = getattr(self.policy, "filters", WALL_FILTERS)
        if filters != WALL_FILTERS:  # the ablation's: recorded only where not the paper's
            parameters["filters"] = list(filters)
        return Plan(
            target=wall.to_json(),
            stones={s.id: s for s in self.stones},
            steps=list(self.steps),
            seed=self.seed,
            parameters={**parameters, "planner": self.config.to_json(), "drystack": __version__},
            metrics=metrics,
            unplaced=[s.id for s in self.remaining],
        )

    def _report(self, total: int, what: str) -> None:
        if self.progress is not None:
            self.progress(len(self.steps), max(total, len(self.steps)), what)

    # -- Algorithm 3 --------------------------------------------------------------------------

    def _place(
        self, course: int, role: str, region: Region, gap: tuple[float, float] | None = None
    ) -> Step | None:
        record = PlacementRecord(course, role)
        self.records.append(record)
        self._bare = None  # the structure's own motion, measured at the first commit
        over = self._lies_over(region)
        line = self._course_line(course, over) if self.config.level_courses else None
        context = PlacementContext(
            role=role,
            course=course,
            corner_heights_m=tuple(p.com[2] for p in self._course(course) if p.role == "corner"),
            course_line_m=line,
        )
        # Line 3 of Algorithm 3: a random stone (or, broad-first, the broadest); each stone is
        # tried at most once per placement.
        pool = self.remaining
        order = [pool[i] for i in self.rng.permutation(len(pool))]
        if self.config.stone_order == "broad-first":
            order.sort(key=lambda s: -s.footprint_m2)
        order = order[: self.config.max_trials]
        if line is not None:
            bin_m = self.config.fit_bin_m
            need = line - self._bed_height(course, over) - (bin_m if role == "middle" else 0.0)
            span = None
            if self.wall.joint_m is not None and gap is not None and self.wall.closes(gap):
                # the stone that closes the course: it should also fill the gap's length
                span = gap[1] - gap[0] - 2 * self.wall.joint_m
            # stable: stones that fit equally well stay in random (or broadest-first) order
            order.sort(key=lambda s: fit_bin(s, need, bin_m, span))
            record.line_m, record.need_m, record.span_m = line, need, span
            if span is not None:
                context = replace(context, closing_gap_m=gap)
        spent, t0, empty = 0, time.perf_counter(), 0
        for trial, stone in enumerate(order, start=1):
            if self._over_budget(spent, time.perf_counter() - t0):
                record.budget_exhausted = True
                break
            if self.config.max_empty_trials is not None and empty >= self.config.max_empty_trials:
                record.gave_up = True
                break
            run_rng = np.random.default_rng(self.rng.integers(2**63))
            run = feasible_poses(
                self.world,
                stone,
                region,
                self.config.feasible_for(course),
                run_rng,
                pool=self.pool,
            )
            candidates = self._candidates(stone, run.poses, course, role)
            decision = self.policy.choose(candidates, context, self.rng)
            spent += run.tried
            trace = {
                "stone": stone.id,
                "candidates": run.tried,
                "feasible": len(run.poses),
                "in_target": len(candidates),
                "sizes": decision.sizes,
                "outcomes": dict(run.reasons),
                "unstable": 0,
                "failed_checks": {},
            }
            record.trials.append(trace)
            empty = 0 if candidates else empty + 1
            pool = list(candidates)
            for _ in range(self.config.max_commits):
                if decision.index is None:
                    break
                chosen = pool[decision.index]
                failure = self._commit(stone, chosen, course)
                if failure is None:
                    body = self.world.body(stone)
                    if self.config.reseat:
                        self._reseat({body: chosen.pose.pose})
                    self.placed[body] = self._placed_stone(body, course, role)
                    self._refresh_placed()
                    self.remaining.remove(stone)
                    step = Step(
                        stone=stone.id,
                        pose=chosen.pose.pose,
                        course=course,
                        role=role,
                        filter_sizes=decision.sizes,
                        features=chosen.features.to_json() | {"inward": chosen.inward},
                        trial=trial,
                        candidates=run.tried,
                    )
                    self.steps.append(step)
                    record.step = step
                    return step
                # It passed the feasible test but failed a commit check: choose again among
                # the others.
                trace["unstable"] += 1
                checks = trace["failed_checks"]
                checks[failure] = checks.get(failure, 0) + 1
                pool.pop(decision.index)
                decision = self.policy.choose(pool, context, self.rng)
        return None

    def _over_budget(self, candidates: int, seconds: float) -> bool:
        cfg = self.config
        return (
            cfg.max_candidates_per_placement is not None
            and candidates >= cfg.max_candidates_per_placement
        ) or (
            cfg.max_seconds_per_placement is not None and seconds >= cfg.max_seconds_per_placement
        )

    def _commit(self, stone: Stone, chosen: Candidate, course: int) -> str | None:
        """Place ``stone`` at the chosen pose and keep it there only if the structure is sound:
        if it passes the planner's commit checks (:func:`~drystack.commit.wall_checks` of its
        settings, or the ``checks`` it was given); returns None if kept, else the check it
        failed (``stand``, ``tilt``, ``fresh``, ``drift`` or ``shake``), the structure restored
        as it was before the placement.

        Sound: after standing ``commit_seconds``, no placed stone has moved more than
        ``commit_tolerance_m``; and under a base tilt of ``tilt_test_deg`` toward each of the
        four horizontal directions in turn (a lateral pull of g sin(tilt), ``tilt_test_s``
        each), none moves more than that either. The tilt test probes how marginal a balance is
        (a pose that stands only exactly as simulated falls when rebuilt a millimetre off); the
        structure is restored to its state before the test, so the test leaves no trace in the
        plan. It must also stand ``fresh_stand_s`` in a fresh copy of the world
        (:meth:`~drystack.physics.World.stands_rebuilt`; with a pool, on a worker while this
        process runs the tilts). No placed stone's CoM (the new one's included) may then lie
        more than ``plan_drift_m`` from its pose in the plan; and with ``shake_commit_m`` the
        plan so far, rebuilt from its poses, must survive a shake
        (:class:`~drystack.commit.Shake`). With ``commit_baseline`` each test allows each stone
        the structure's own motion in it (:meth:`_bare_motion`).
        """
        world = self.world
        cfg = self.config
        bare = self._bare_motion() if cfg.commit_baseline else None  # before the stone is in
        body = world.body(stone)

        def allowance(k: int) -> dict[int, float]:
            """The structure's own motion in the k-th test (0 the stand, 1-4 the tilts), and
            for the new stone as much as the most of the stones it rests on."""
            d = bare.stand() if k == 0 else bare.all()[k]
            return d | {body: max((d.get(t, 0.0) for t in chosen.pose.touching), default=0.0)}

        def planned() -> dict[int, Pose]:
            out = {world.body_of(st.stone): st.pose for st in self.steps}
            out[body] = chosen.pose.pose
            return out

        return commit_drop(
            world,
            stone,
            chosen.pose,
            cfg.feasible_for(course),
            list(self.placed),
            self.checks,
            physics=cfg.physics,
            plan=lambda: self._plan_so_far(stone, chosen.pose.pose, course),
            planned=planned,
            allowance=allowance if bare is not None else None,
            pool=self.pool,
        )

    def _plan_so_far(self, stone: Stone, pose: Pose, course: int) -> Plan:
        """The plan of the steps so far and ``stone`` at ``pose``, to rebuild."""
        steps = [*self.steps, Step(stone=stone.id, pose=pose, course=course)]
        return Plan(target={}, stones={s.id: s for s in self.stones}, steps=steps, seed=self.seed)

    def _world_copy(self) -> World:
        """A copy of the planning world built from its stones' state
        (:meth:`~drystack.physics.World.from_snapshot`), for tests that must leave it as it is."""
        stones = {s.id: s for s in self.stones}
        return World.from_snapshot(self.world.snapshot(), stones, self.config.physics)

    def _bare_motion(self) -> BareMotion:
        """With ``commit_baseline``: how far (m) each placed stone moves when the structure as
        it is, without the stone being committed, is put through the commit's stand test and
        then each of its tilts (:func:`bare_motion`, in a copy of the world built from its
        stones' state); measured once a placement (the structure is the same for all its
        commits). A commit's checks then allow each placed stone that much more than
        ``commit_tolerance_m`` (``plan_drift_m`` for the drift check), and the new stone as
        much as the most of those it touches, so that they judge what the new stone changes,
        not the creep the engine gives a tall structure by itself. With a pool of workers it is
        measured by one of them (:meth:`~drystack.parallel.CandidatePool.start_bare_motion`)
        while this process runs the commit's own tests: the same numbers, from the same
        snapshot."""
        if self._bare is None:
            bodies = list(self.placed)
            if self.pool is not None:
                self._bare = self.pool.start_bare_motion(self.world, bodies, self.config)
            else:
                with self._world_copy() as copy:
                    self._bare = MeasuredMotion(bare_motion(copy, bodies, self.config))
        return self._bare

    def _candidates(
        self, stone: Stone, poses: list[FeasiblePose], course: int, role: str
    ) -> list[Candidate]:
        hull = np.vstack(stone.parts)
        placed_com = {b: np.array(p.com) for b, p in self.placed.items()}
        previous = (
            np.array(self.placed[self.world.body_of(self.steps[-1].stone)].com)
            if self.steps
            else None
        )
        course_stones = self._course(course)
        tol = np.radians(self.config.flat_tolerance_deg)
        out = []
        for fp in poses:
            world_hull = fp.pose.apply(hull)
            if not self.wall.admits(fp, world_hull, course, self.placed, self.world.ground):
                continue
            x = fp.pose.position[0]
            left = max(
                (p for p in course_stones if p.com[0] < x), key=lambda p: p.com[0], default=None
            )
            right = min(
                (p for p in course_stones if p.com[0] >= x), key=lambda p: p.com[0], default=None
            )
            feats = pose_features(
                stone,
                fp,
                ground=self.world.ground,
                placed_com=placed_com,
                previous_com=previous,
                left_com=None if left is None else np.array(left.com),
                right_com=None if right is None else np.array(right.com),
                support=self.config.support,
                world=self.world,
            )
            inward = self.wall.top_is_inward(
                feats.top_normal,
                feats.top_slope_rad,
                feats.com,
                role,
                tol,
                np.radians(self.config.max_top_slope_deg),
            )
            x_range = (float(world_hull[:, 0].min()), float(world_hull[:, 0].max()))
            out.append(Candidate(fp, feats, inward, x_range))
        return out

    def _placed_stone(self, body: int, course: int, role: str) -> PlacedStone:
        return PlacedStone.at(body, self.world.stone_of(body), self.world.pose(body), course, role)

    def _reseat(self, new: dict[int, Pose]) -> None:
        """Put every placed stone back at its pose in the plan (``new``: the stone just
        committed, not yet in it), at rest: what the next placement sees is then the structure
        the plan describes and ``drystack verify`` rebuilds, and the engine's creep (a stone
        sliding a little in every second simulated) does not add up over the placements."""
        planned = {self.world.body_of(st.stone): st.pose for st in self.steps} | new
        for body, pose in planned.items():
            crept = translation_distance(pose, self.world.pose(body))
            self.reseated_m = max(self.reseated_m, crept)
            self.world.set_pose(body, pose)

    def _refresh_placed(self) -> None:
        """Placed stones are dynamic and settle a little under new ones: keep their records current."""
        for b, p in list(self.placed.items()):
            self.placed[b] = self._placed_stone(b, p.course, p.role)


def plan_wall(
    stones: list[Stone],
    wall: Wall = Wall(),
    policy: Policy | None = None,
    config: PlannerConfig = PlannerConfig(),
    seed: int = 0,
    progress: Progress | None = None,
    pool: CandidatePool | None = None,
    checks: list[Check] | None = None,
) -> Plan:
    """Plan a wall (Algorithm 2); see :class:`WallPlanner`. A ``pool`` of workers evaluates
    each placement's candidates in parallel; the plan is the same, bit for bit. ``checks``:
    the commit's checks instead of those of ``config`` (:func:`~drystack.commit.wall_checks`)."""
    return WallPlanner(stones, wall, policy, config, seed, progress, pool, checks).plan()
