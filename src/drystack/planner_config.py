"""The greedy wall planner's settings (:class:`PlannerConfig`; :mod:`drystack.planner` plans with
them, :mod:`drystack.variants` names the sets that are used)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from drystack.feasible_config import FeasibleConfig, at_engine_rate
from drystack.physics import PhysicsConfig
from drystack.records import SETTINGS_FORMAT, to_record
from drystack.stones import check_stone_order
from drystack.support import SupportConfig

HEADER_YAW_SPREAD_DEG = 15.0
"""How far a header's longest extent may turn from across the wall (``header_courses``)."""


@dataclass(frozen=True)
class PlannerConfig:
    """The greedy wall planner's settings (Algorithms 1-3 and the commit checks beyond the
    paper), units in the names. A chosen pose is committed only if the structure then passes
    the commit checks (:func:`~drystack.commit.wall_checks`: stand, tilt, fresh, drift, shake;
    a failed one is recorded per trial under ``failed_checks``); else up to ``max_commits``
    poses of the filtered set are tried. The options that did not pay were retired in issue
    43 (git tag ``lab-2026-12``). What each setting was measured to do, seed by seed:
    ``docs/walls-greedy.md``, "Settings and what they were measured to do
    (PlannerConfig)"."""

    feasible: FeasibleConfig = field(
        default_factory=lambda: FeasibleConfig(sampler="flat", flat_yaw_spread_deg=180.0)
    )
    """Algorithm 1's settings (a header course's turned across: :meth:`feasible_for`)."""

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    """The engine's settings."""
    support: SupportConfig = field(default_factory=lambda: SupportConfig(method="geometric"))
    """How Filters 2-3 measure the support polygon (``geometric``; ``contacts``: the paper)."""
    max_trials: int = 8
    """Stones tried per placement (Algorithm 3)."""
    flat_tolerance_deg: float = 5.0
    """Top slope below which a top counts as flat, deg (Filter 1)."""
    max_top_slope_deg: float = 15.0
    """Steepest top that still counts as sloping inward, deg (Filter 1)."""
    commit_seconds: float = 2.0
    """How long the structure must stand after a placement to commit it, s (``stand``)."""
    tilt_test_deg: float = 3.0
    """Base tilt the structure must survive to commit a placement, deg (``tilt``; 0: off)."""
    tilt_test_s: float = 0.5
    """How long each tilt of the tilt check is held, s."""
    commit_tolerance_m: float = 0.003
    """Most any stone may move in the stand, tilt and fresh checks, m."""
    fresh_stand_s: float = 2.0
    """Stand in a world rebuilt from the stones' state to commit, s (``fresh``; 0: off)."""
    plan_drift_m: float | None = 0.003
    """Farthest a placed CoM may lie from its planned pose at commit, m (``drift``; None: off)."""
    max_commits: int = 3
    """Poses of a placement's filtered set tried against the commit checks."""
    max_candidates_per_placement: int | None = None
    """Candidates a placement releases before it stops trying stones (None: no budget)."""
    max_seconds_per_placement: float | None = None
    """Time a placement may spend trying stones, s (None: no budget; machine-dependent)."""
    max_empty_trials: int | None = None
    """Stones in a row with no feasible pose before a placement gives up (None: off)."""
    level_courses: bool = True
    """Lay each course to a line: stones tried by how nearly they fill the bed up to it."""
    fit_bin_m: float = 0.002
    """Bin width of the fit order, and how far below the line a middle stone aims, m."""
    bed_margin_m: float = 0.02
    """How far along the wall the bed under a placement's region is read, m."""
    shake_commit_m: float = 0.0
    """Shake amplitude the plan so far, rebuilt, must survive to commit, m (0: off)."""
    shake_commit_hz: float = 2.0
    """Frequency of that shake, Hz."""
    shake_commit_s: float = 5.0
    """Duration of that shake, s."""
    shake_commit_tolerance_m: float = 0.01
    """Most a stone may move in that shake, m."""
    stone_order: str = "random"
    """Stones a placement tries: ``random`` (Algorithm 3) or ``broad-first`` (broadest)."""
    reseat: bool = False
    """After each commit, put every placed stone back at its planned pose, at rest."""
    header_courses: tuple[int, ...] = ()
    """Courses (0: the first) laid as headers, longest extent across the wall."""
    commit_baseline: bool = False
    """Commit checks allow each stone the motion it shows without the new stone."""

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
        """The settings as a plan records them: ``planner``, ``format`` and the fields that
        differ from the defaults (:func:`~drystack.records.to_record`)."""
        return {"planner": "greedy", "format": SETTINGS_FORMAT, **to_record(self)}
