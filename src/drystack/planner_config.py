"""The greedy wall planner's settings (:class:`PlannerConfig`; :mod:`drystack.planner` plans with
them, :mod:`drystack.variants` names the sets that are used)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

from drystack.feasible_config import FeasibleConfig, at_engine_rate
from drystack.physics import PhysicsConfig
from drystack.stones import check_stone_order
from drystack.support import SupportConfig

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
    docs/speed.md, "The 1 m, 6-course wall"). With a pool of workers the structure's motion is measured by a worker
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
