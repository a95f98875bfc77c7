"""Planning (Algorithms 2 and 3 of the paper): walls course by course, corners first.

Algorithm 2: for each course, place the two corner stones at the course's extrema, then fill the
middle of the course until no gap worth filling is left. Algorithm 3, for each placement: draw a
random remaining stone, generate its feasible poses (Algorithm 1) over the placement's region,
keep those in the target, filter them (the policy), place one of the survivors; else try another
stone, up to a maximum number of trials. Placed stones stay dynamic in the structure.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING, Protocol

import numpy as np

from drystack import __version__
from drystack.errors import DrystackError
from drystack.feasible import (
    FeasibleConfig,
    FeasiblePose,
    Region,
    at_engine_rate,
    feasible_poses,
    place,
)
from drystack.features import pose_features
from drystack.geometry import Pose, rotation_angle, translation_distance
from drystack.physics import PhysicsConfig, World, within
from drystack.plan import Plan, Step
from drystack.policies import WALL_FILTERS, Candidate, PlacementContext, Policy, WallFilter
from drystack.stones import Stone, check_stone_order
from drystack.support import SupportConfig
from drystack.targets import PlacedStone, Wall
from drystack.verify import shake

if TYPE_CHECKING:
    from drystack.parallel import CandidatePool

Progress = Callable[[int, int, str], None]

HEADER_YAW_SPREAD_DEG = 15.0
"""How far a header's longest extent may turn from across the wall (``header_courses``)."""


@dataclass(frozen=True)
class PlannerConfig:
    """Planner settings. ``max_trials`` is Algorithm 3's maximum number of stones tried per
    placement; ``flat_tolerance_deg`` the top slope below which a top counts as flat (inward),
    ``max_top_slope_deg`` the steepest top that still counts as inward sloping (Filter 1).

    Beyond the paper, a chosen pose is committed only if the whole structure then stands for
    ``commit_seconds`` with no stone moving more than ``commit_tolerance_m`` (stones that pass
    the feasible test can still creep off over seconds) and survives a base tilt of
    ``tilt_test_deg``; else up to ``max_commits`` poses of the filtered set are tried.

    The options that did not pay (a load test, bed probes, beds and bed tilts asked of upper
    courses, releases centred on the bed below, stones kept for the top course, a limit on how
    far a middle's top dips, quoins, a rebuilt-plan stand check, going back a course) were
    retired in issue 43; they, and their measurements, are in git tag ``lab-2026-12``
    (``docs/walls-greedy.md``).

    The structure must also stand ``fresh_stand_s`` in a fresh copy of the world
    (``fresh``; 0: no such check): each placement's candidates run in a world rebuilt from the
    stones' state (:meth:`~drystack.physics.World.refresh`), which drops the engine's contact
    warm start, and a stone balanced only with it topples there in every candidate of the next
    placement (seed 3 of the default wall: a second-course corner that stood 4 s in the
    planning world fell 10 cm within 2 s once rebuilt, and every candidate of the next
    placement was rejected as disturbing it).

    A commit also fails (``drift``) if any placed stone's CoM then lies more than
    ``plan_drift_m`` from where the plan puts it (None: no such check): placed stones stay
    dynamic and creep under the stones put on them, and a structure planned on crept stones
    does not stand when rebuilt from the plan's poses (without the check, the two geometric
    walls of seeds 1-4 that failed verify had crept 4.1 and 8.6 mm while planned, those that
    passed at most 1.8 mm; with it all four verify).

    Failed commit checks are recorded per trial under ``failed_checks`` (``stand``, ``tilt``,
    ``fresh``, ``drift``, ``shake``).

    With ``shake_commit_m`` > 0 (beyond the paper; the wall's counterpart of the tower method's
    verified placements), the plan so far, rebuilt from its poses, must also survive the shake
    test a finished wall is judged by (:func:`~drystack.verify.shake` across the wall,
    ``shake_commit_m`` at ``shake_commit_hz`` for ``shake_commit_s``).

    ``support`` measures the support polygon of Filters 2-3: geometrically by default
    (``SupportConfig(method="geometric")``, the stone's surface within 1 mm of the structure),
    or from the engine's contact points (``method="contacts"``, the paper). Over seeds 1-4 of
    the default wall, with the drift check and unlevelled courses, the geometric patch built
    4.5 / 3.2 / 3.0 / 0.5 stones per course and all 4 walls verify
    (``results/wall-unlevelled.md``); contact points built 3.5 / 2.8 / 3.0 / 0.2, also all
    verifying (``results/wall-contacts.md``). Without the drift check 2 of the 4 geometric
    walls failed verify.

    With ``level_courses`` (beyond the paper; a mason lays a course to a line), each course has
    a line: the mean top of its corner stones placed so far (for its first corner, the bed under
    it plus the median thickness of the remaining stones). A placement still draws its
    ``max_trials`` stones at random (line 3 of Algorithm 3; unless ``stone_order`` is
    ``broad-first``) but tries them in order of how
    nearly their thickness (smallest extent) fills the bed under the placement's region (the
    highest point of the courses below within ``bed_margin_m`` of it along the wall) up to that
    line, a middle stone aiming ``fit_bin_m`` below it (Filter 4 wants middles lower than the
    corners), in bins of ``fit_bin_m`` (random order within a bin); and the policy is told the
    line (:attr:`~drystack.policies.PlacementContext.course_line_m`), so that the wall filter
    takes the pose of X_F5 whose top is nearest it rather than one at random. Over seeds 1-5 of
    the default wall with loose joints (``results/wall-loose.md``) levelled courses built 4.2 /
    3.6 / 2.6 / 1.2 stones per course, 3 of 5 walls verifying, against 4.4 / 2.8 / 2.4 / 0.4 and
    5 of 5 with random stones and poses (``level_courses=False``,
    ``results/wall-unlevelled.md``), whose walls are columns of stones more than courses.
    Ordering all the remaining stones by fit instead of the drawn ones (seeds 1 and 3, without
    the fresh check) tried the same few stones first in every placement, stones that failed
    Filters 3-4 every time, and built 4 / 2 / 1 / 0 and 2 / 3 / 3 / 1 stones per course.

    With ``stone_order`` ``broad-first`` (beyond the paper; ``random``: Algorithm 3), the
    ``max_trials`` stones a placement tries are the broadest remaining ones
    (:attr:`~drystack.stones.Stone.footprint_m2`), still sorted by their fit to the course line
    (broadest first among equal fits): the order of the tower method ``broad-filter``, whose
    towers lost 0.67 stones on average with the stones in random order instead (the tower
    ablation, ``results/ablation``); walls try it in the wall ablation's ``broad-first``
    variant.

    With ``reseat`` (beyond the paper; off by default), once a placement is committed every
    placed stone is put back at its pose in the plan, at rest: the next placement's candidates
    then run on the structure the plan describes (the one ``drystack verify`` rebuilds), and
    the engine's creep (placed stones slide a little in every simulated second of the commit
    checks) does not add up over the placements until the drift check refuses every commit. On
    a 1 m, 6-course wall (seed 1, 80 stones, local dynamics, 480 candidates a placement) that
    took it from 12 / 12 / 0 / 0 / 0 / 0 stones per course (17 of the 18 commits tried in the
    third course failing the drift check) to 14 / 14 / 8 / 1 / 0 / 0, verify passing both.
    On the default wall (seeds 1-6) every reseated wall verified and survived the shake, 4.5 /
    4.0 / 2.7 / 0.8 stones per course, none complete, against 4.5 / 4.3 / 3.2 / 1.3 and 2 of 6
    complete without (``results/wall-reseat.md``). The stones are put back without being
    simulated there (a neighbour that crept under a stone may leave it a little off its bed):
    the next candidates' disturbance check measures against that structure. The metrics record
    the farthest a stone was put back (``max_reseated_m``).

    ``tilt_test_deg`` at 1.5 instead of 3 did not feed the top course either, though at 3 deg the tilt
    test rejects most of the poses chosen for it (seed 1: all 23): seeds 1, 4 and 5 built 5 / 3 / 1 /
    0, 5 / 4 / 1 / 0 and 4 / 5 / 3 / 0 (``results/wall-tilttest1.5.md``), the failures of the top
    course then tilt failures at 1.5 deg too (seed 4: 21) or no feasible pose at all.

    A placement stops trying further stones once it has released ``max_candidates_per_placement``
    candidates or spent ``max_seconds_per_placement`` (None: no budget). The candidate budget
    keeps plans repeatable; a budget in seconds makes a plan depend on the machine's speed.
    With ``max_empty_trials`` k (beyond the paper; None: off) it also stops once k stones in a
    row found no feasible pose in the target at all (the placement's record says ``gave_up``):
    in the fastest settings of ``benchmarks/speed.py`` 330 of the 472 trials of failed
    placements over 10 default walls found none, and of the placements that succeeded 6 of 119
    did so after three such trials in a row. With 3 those settings planned the 10 walls 1.3x
    faster (46 s a wall against 62), with 10.8 stones a wall against 11.9 and 9 of 10 verifying
    against 10: a corner given up leaves its course short; with 5, 1.2x faster (53 s), with 11.3
    stones and all 10 verifying, 5.5x faster than the paper's settings (10.7 stones, 9 of 10;
    ``results/speed-walls.md``). Off by default.

    With ``header_courses`` (beyond the paper; empty: off) the courses named (0 the first) are
    laid as headers: their stones are released with the longest extent within
    :data:`HEADER_YAW_SPREAD_DEG` of across the wall (:meth:`feasible_for`; narrower if the
    sampler's own spread is), the other courses as the sampler has them: a mason's footing of
    stones laid into the wall. Measured with the fastest verifying settings of
    ``benchmarks/speed.py`` (give up after 5 empty), the first course as headers: 4.8 / 4.2 /
    2.6 / 1.3 stones per course over the ten default walls, 9 of 10 verifying, in 78 s a wall,
    against 4.1 / 4.0 / 2.3 / 0.9, 10 of 10 and 53 s with any yaw (setting ``first course
    headers``, ``results/speed-walls.md``). Laying every course as headers instead
    (``drystack wall --yaw 90 --yaw-spread 15``) built 4.8 / 4.8 / 3.2 / 0.5 with 7 of 10
    verifying, and the first and third courses 4.8 / 4.2 / 2.5 / 0.4 with 9 of 10 (a one-off run
    of the same settings). Off by default: the demo wall (seed 3, the default settings) built
    5 / 4 / 4 / 1 with it against 5 / 4 / 4 / 3 without.

    With ``commit_baseline`` (beyond the paper; off by default) the commit's stand, tilt, fresh
    and drift checks judge what the new stone changes: each placed stone may move as much more
    than their limits as it moves when the structure without the new stone is put through the
    stand and tilt tests (:meth:`WallPlanner._bare_motion`), the new stone as much as the most
    of the stones it touches. A tall wall creeps by itself: on the 1 m, 6-course wall of blocks
    (``benchmarks/speed.py --long-wall-kind block``) the sixth course's commits failed the 3 mm
    limit, and five courses of such a wall (a probe at 250 solver iterations), rebuilt, moved
    2.4 mm standing 2 s and 3.3 mm under the 3 deg tilt with no stone added; with it that wall got 10 / 11 / 10 / 11 / 11 / 2 stones per course against
    10 / 11 / 10 / 11 / 7 / 1, and failed verify (13.7 mm): allowed, the creep added up. With
    friction anchors as well (:attr:`~drystack.physics.PhysicsConfig.friction_anchor`), which
    stop the creep, that wall got six full courses, 11 / 10 / 11 / 10 / 11 / 11, and verifies
    with anchors (not at the default engine: a fifth-course block moves more than 10 mm;
    README, "Speed"). With a pool of workers the structure's motion is measured by a worker
    while this process runs the commit's stand test, and (baseline or not) the fresh stand by
    another while it runs the tilts."""

    feasible: FeasibleConfig = field(
        default_factory=lambda: FeasibleConfig(sampler="flat", flat_yaw_spread_deg=180.0)
    )

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    support: SupportConfig = field(default_factory=lambda: SupportConfig(method="geometric"))
    max_trials: int = 8
    flat_tolerance_deg: float = 5.0
    max_top_slope_deg: float = 15.0
    commit_seconds: float = 2.0
    tilt_test_deg: float = 3.0
    tilt_test_s: float = 0.5
    commit_tolerance_m: float = 0.003
    fresh_stand_s: float = 2.0
    plan_drift_m: float | None = 0.003
    max_commits: int = 3
    max_candidates_per_placement: int | None = None
    max_seconds_per_placement: float | None = None
    max_empty_trials: int | None = None
    level_courses: bool = True
    fit_bin_m: float = 0.002
    bed_margin_m: float = 0.02
    shake_commit_m: float = 0.0
    shake_commit_hz: float = 2.0
    shake_commit_s: float = 5.0
    shake_commit_tolerance_m: float = 0.01
    stone_order: str = "random"
    reseat: bool = False
    header_courses: tuple[int, ...] = ()
    commit_baseline: bool = False

    RETIRED = {
        "bed_probes": 0,
        "bed_probe_reach_m": 0.015,
        "load_test_weights": 0.0,
        "load_test_s": 0.25,
        "load_test_offset": 0.35,
        "centre_on_bed": False,
        "min_bed_m2": None,
        "rebuilt_stand_s": 0.0,
        "rebuilt_tolerance_m": 0.005,
        "course_retries": 0,
        "min_course_stones": 3,
        "max_bed_tilt_deg": None,
        "reserve_top_stones": 0,
        "max_dip_m": None,
        "quoins": False,
    }
    """The settings retired in issue 43 (git tag ``lab-2026-12``), each at the value that
    turned it off: a settings file may hold any of them at that value
    (:func:`~drystack.records.settings_from_json`)."""
    RETIRED_RECORDED = (
        "bed_probes",
        "bed_probe_reach_m",
        "load_test_weights",
        "load_test_s",
        "load_test_offset",
        "centre_on_bed",
    )
    """The retired settings every plan recorded: :meth:`to_json` still writes them, at their
    values off, so that the record of the settings that remain (and the benchmarks' cache names
    hashed from it) stays what it was."""

    def __post_init__(self):
        check_stone_order(self.stone_order)
        if any(not isinstance(c, int) or c < 0 for c in self.header_courses):
            raise ValueError("header_courses: course indices, 0 for the first")

    def feasible_for(self, course: int) -> FeasibleConfig:
        """Algorithm 1's settings for a placement in ``course`` (0: the first): those of
        :attr:`feasible`, with a header course's stones turned across the wall."""
        if course not in self.header_courses:
            return self.feasible
        return replace(
            self.feasible,
            flat_yaw_deg=90.0,
            flat_yaw_spread_deg=min(self.feasible.flat_yaw_spread_deg, HEADER_YAW_SPREAD_DEG),
        )

    def at_rate(self, hz: float) -> PlannerConfig:
        """These settings with the engine stepped at ``hz`` a second
        (:func:`~drystack.feasible.at_engine_rate`)."""
        return at_engine_rate(self, hz)

    def to_json(self) -> dict:
        d = asdict(self)
        # options added later and left off are not recorded, as before they existed, and the
        # retired ones that every plan recorded are, at their values off: the settings' record
        # (and the benchmarks' cache names hashed from it) stay those of plans made before
        d |= {k: self.RETIRED[k] for k in self.RETIRED_RECORDED}
        if d["shake_commit_m"] == 0:
            for k in ("m", "hz", "s", "tolerance_m"):
                del d[f"shake_commit_{k}"]
        if d["stone_order"] == "random":
            del d["stone_order"]
        if not d["reseat"]:
            del d["reseat"]
        if d["max_empty_trials"] is None:
            del d["max_empty_trials"]
        if not d["header_courses"]:
            del d["header_courses"]
        if not d["commit_baseline"]:
            del d["commit_baseline"]
        d["physics"] = self.physics.to_json()
        d["feasible"] = self.feasible.to_json()
        if d["feasible"]["release_heights"] == "rays":
            del d["feasible"]["release_heights"]
        for k in ("screen_factor", "screen_gap_m", "screen_grid_m"):  # recorded only when on
            del d["feasible"][k]
        return d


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


class WallPlanner:
    """Plans a :class:`~drystack.targets.Wall` from a stone set (Algorithm 2)."""

    def __init__(
        self,
        stones: list[Stone],
        wall: Wall,
        policy: Policy | None = None,
        config: PlannerConfig = PlannerConfig(),
        seed: int = 0,
        progress: Progress | None = None,
        pool: CandidatePool | None = None,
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

    def _report(self, total: int, what: str) -> None:
        if self.progress is not None:
            self.progress(len(self.steps), max(total, len(self.steps)), what)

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
        """Place ``stone`` at the chosen pose and keep it there only if the structure is sound;
        returns None if kept, else the check it failed (``stand``, ``tilt``, ``fresh``,
        ``drift`` or ``shake``).

        Sound: after standing ``commit_seconds``, no placed stone has moved more than
        ``commit_tolerance_m``; and under a base tilt of ``tilt_test_deg`` toward each of the
        four horizontal directions in turn (a lateral pull of g sin(tilt), ``tilt_test_s``
        each), none moves more than that either. The tilt test probes how marginal a balance is
        (a pose that stands only exactly as simulated falls when rebuilt a millimetre off); the
        structure is restored to its state before the test, so the test leaves no trace in the
        plan. It must also stand ``fresh_stand_s`` in a fresh copy of the world
        (:meth:`~drystack.physics.World.stands_rebuilt`). No
        placed stone's CoM (the new one's included) may then lie more than
        ``plan_drift_m`` from its pose in the plan; and with ``shake_commit_m`` the plan so
        far, rebuilt from its poses, must survive a shake (:meth:`_survives_shake`). If
        unsound, the structure is restored as it was before the placement.
        """
        world = self.world
        cfg = self.config
        dt = cfg.physics.timestep_s
        bare = self._bare_motion() if cfg.commit_baseline else None  # before the stone is in
        before = world.save_state()

        def allowance(k: int) -> dict[int, float]:
            """The structure's own motion in the k-th test (0 the stand, 1-4 the tilts), and
            for the new stone as much as the most of the stones it rests on."""
            d = bare.stand() if k == 0 else bare.all()[k]
            return d | {body: max((d.get(t, 0.0) for t in chosen.pose.touching), default=0.0)}

        try:
            out = place(world, stone, chosen.pose, cfg.feasible_for(course))
            if (
                out.pose != chosen.pose.pose
            ):  # the replay is exact; if not, the engine changed under us
                raise RuntimeError("replaying a feasible pose did not reproduce it")
            body = world.body(stone)
            bodies = [*self.placed, body]
            poses = {b: world.pose(b) for b in bodies}
            world.step(int(round(cfg.commit_seconds / dt)))
            failure = None if self._still(poses, bare and allowance(0)) else "stand"
            fresh_job = None
            if failure is None and cfg.fresh_stand_s > 0 and self.pool is not None:
                # the fresh check stands the world as it is now (the tilt and load tests leave
                # it so): a worker runs it while this process runs the tilts
                fresh_job = self.pool.start_stand(world, bodies, cfg.fresh_stand_s)
            if failure is None and cfg.tilt_test_deg > 0:
                held = tilt_test(
                    world,
                    bodies,
                    lambda k, start: self._still(start, bare and allowance(1 + k)),
                    cfg,
                )
                failure = None if held else "tilt"
            if failure is None and cfg.fresh_stand_s > 0:
                # as the next placement's candidates will see it (World.refresh)
                allowed = bare and allowance(0)
                if fresh_job is not None and fresh_job.snapshot == world.snapshot():
                    fresh = within(fresh_job.moves(), cfg.commit_tolerance_m, allowed)
                else:
                    fresh = world.stands_rebuilt(
                        bodies, cfg.fresh_stand_s, cfg.commit_tolerance_m, allowed
                    )
                failure = None if fresh else "fresh"
            if failure is None and cfg.plan_drift_m is not None:
                planned = {world.body_of(st.stone): st.pose for st in self.steps}
                planned[body] = chosen.pose.pose
                on_plan = world.held_still(planned, cfg.plan_drift_m, bare and allowance(0))
                failure = None if on_plan else "drift"
            if failure is None and cfg.shake_commit_m > 0:
                kept = self._survives_shake(stone, chosen.pose.pose, course)
                failure = None if kept else "shake"
            if failure is None:
                return None
            world.restore_state(before)
            world.set_static(body, True)
            return failure
        finally:
            world.pb.setGravity(0, 0, -cfg.physics.gravity_m_s2, physicsClientId=world.client)
            world.remove_state(before)

    def _plan_so_far(self, stone: Stone, pose: Pose, course: int) -> Plan:
        """The plan of the steps so far and ``stone`` at ``pose``, to rebuild."""
        steps = [*self.steps, Step(stone=stone.id, pose=pose, course=course)]
        return Plan(target={}, stones={s.id: s for s in self.stones}, steps=steps, seed=self.seed)

    def _survives_shake(self, stone: Stone, pose: Pose, course: int) -> bool:
        """Whether the plan so far, with ``stone`` at ``pose``, rebuilt in a fresh world
        from its poses, survives :func:`~drystack.verify.shake` across the wall
        (``shake_commit_m`` at ``shake_commit_hz`` for ``shake_commit_s``, no stone more than
        ``shake_commit_tolerance_m`` off): the shake test of a finished wall, on the wall so far."""
        cfg = self.config
        report = shake(
            self._plan_so_far(stone, pose, course),
            amplitude_m=cfg.shake_commit_m,
            frequency_hz=cfg.shake_commit_hz,
            seconds=cfg.shake_commit_s,
            tolerance_m=cfg.shake_commit_tolerance_m,
            physics=cfg.physics,
        )
        return not report.failed

    def _world_copy(self) -> World:
        """A copy of the planning world built from its stones' state
        (:meth:`~drystack.physics.World.from_snapshot`), for tests that must leave it as it is."""
        stones = {s.id: s for s in self.stones}
        return World.from_snapshot(self.world.snapshot(), stones, self.config.physics)

    def _still(self, poses: dict, allowance: dict[int, float] | None = None) -> bool:
        return self.world.held_still(poses, self.config.commit_tolerance_m, allowance)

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


def tilt_test(world: World, bodies: list[int], held, config: PlannerConfig) -> bool:
    """The commit's tilt test in ``world``: from its state now, the base tilted
    ``config.tilt_test_deg`` toward each of the four horizontal directions in turn (a lateral
    pull of g sin(tilt), ``tilt_test_s`` each, the state restored between), ``held(k, start)``
    ({body: pose at the start of the k-th}) saying whether ``bodies`` held; whether all did,
    stopping at the first that did not. ``world`` is left in its state before."""
    standing = world.save_state()
    g = config.physics.gravity_m_s2
    a = np.radians(config.tilt_test_deg)
    try:
        for k, (dx, dy) in enumerate(((1, 0), (0, 1), (-1, 0), (0, -1))):
            world.restore_state(standing)
            start = {b: world.pose(b) for b in bodies}
            world.pb.setGravity(
                g * np.sin(a) * dx,
                g * np.sin(a) * dy,
                -g * np.cos(a),
                physicsClientId=world.client,
            )
            world.step(int(round(config.tilt_test_s / config.physics.timestep_s)))
            world.pb.setGravity(0, 0, -g, physicsClientId=world.client)
            if not held(k, start):
                return False
        return True
    finally:
        world.restore_state(standing)
        world.remove_state(standing)


def bare_motion(
    world: World,
    bodies: list[int],
    config: PlannerConfig,
    on_stand: Callable[[dict[int, float]], None] | None = None,
) -> list[dict[int, float]]:
    """How far (m) each of ``bodies`` moves when ``world`` (a copy, used up), all its stones
    made dynamic, stands ``config.commit_seconds`` and then is put through each tilt of
    :func:`tilt_test`: [stand, tilt +x, +y, -x, -y] (only the stand without a tilt test),
    the stand's passed to ``on_stand`` as soon as it is known."""
    world.set_dynamic_only(None)
    start = {b: world.pose(b) for b in bodies}
    world.step(int(round(config.commit_seconds / config.physics.timestep_s)))
    out = [world.moves(start)]
    if on_stand is not None:
        on_stand(out[0])
    if config.tilt_test_deg > 0:
        tilt_test(world, bodies, lambda k, start: out.append(world.moves(start)) or True, config)
    return out


class BareMotion(Protocol):
    """The structure's own motion (:func:`bare_motion`) as a commit reads it: :meth:`stand`
    (the stand test's, {body: m}) and :meth:`all` (the stand's, then each tilt's)."""

    def stand(self) -> dict[int, float]: ...

    def all(self) -> list[dict[int, float]]: ...


class MeasuredMotion:
    """A :class:`BareMotion` measured in this process."""

    def __init__(self, measures: list[dict[int, float]]):
        self._measures = measures

    def stand(self) -> dict[int, float]:
        return self._measures[0]

    def all(self) -> list[dict[int, float]]:
        return self._measures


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


def plan_wall(
    stones: list[Stone],
    wall: Wall = Wall(),
    policy: Policy | None = None,
    config: PlannerConfig = PlannerConfig(),
    seed: int = 0,
    progress: Progress | None = None,
    pool: CandidatePool | None = None,
) -> Plan:
    """Plan a wall (Algorithm 2); see :class:`WallPlanner`. A ``pool`` of workers evaluates
    each placement's candidates in parallel; the plan is the same, bit for bit."""
    return WallPlanner(stones, wall, policy, config, seed, progress, pool).plan()
