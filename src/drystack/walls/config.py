"""The mason planner's settings (:class:`MasonConfig`) and Algorithm 1's test it releases
stones with (:data:`SETTLE`); the planner is :mod:`drystack.walls.mason`."""

from __future__ import annotations

from dataclasses import dataclass, field

from drystack.feasible import FeasibleConfig, at_engine_rate
from drystack.physics import PhysicsConfig
from drystack.records import SETTINGS_FORMAT, to_record
from drystack.walls.layout import LayoutConfig

SETTLE = FeasibleConfig(
    dynamics="local",
    clearance_m=0.002,
    accept_distance_m=0.04,
    accept_angle_deg=35.0,
    hold_steps=60,
    early_exit_factor=2.0,
)
"""Algorithm 1's test for a stone released just over its bed: it must come to rest within
40 mm and 35 deg of where it was released."""


@dataclass(frozen=True)
class MasonConfig:
    """The mason planner's settings (lengths in m, times in s, angles in deg)."""

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    """The engine's settings."""
    layout: LayoutConfig = field(default_factory=LayoutConfig)
    """Costs and limits of a course's layout."""
    settle: FeasibleConfig = SETTLE
    """Algorithm 1's test for a stone released just over its bed (:data:`SETTLE`)."""
    choices: int = 6
    """Layouts per placement whose first stone is released (each with other stones)."""
    max_course_stones: int = 5
    """Most stones a course is rationed (fewer when the pile runs short)."""
    shifts_m: tuple[float, ...] = (0.0, 0.004, 0.008)
    """Offsets along the wall of a middle stone's releases from its joint, m."""
    insets_m: tuple[float, ...] = (0.0, 0.005, 0.01)
    """Offsets inward of a corner stone's releases from the wall's end, m."""
    second_try_m: float = 0.015
    """How much farther in from the wall's end, or from its neighbour, a corner or middle stone
    is released on a second try where none stays and stands at the first, m (0: none)."""
    sways_m: tuple[float, ...] = (0.0, -0.004, 0.004)
    """Offsets across the wall of every release, m."""
    flat_weight_m: float = 0.05
    """A pose's score per radian its top tilts from level, m."""
    slope_weight_m: float = 0.02
    """A pose's score per unit of slope of the faces it bears on, m."""
    min_top_flat: float = 0.2
    """Share of flat top a stone needs below the top course (:attr:`Lay.top_flat`)."""
    bed_middle_max_m: float = 0.01
    """Farthest a stone is released off the wall's middle line to sit over the stones below, m."""
    stand_s: float = 1.5
    """How long the wall must stand (near stones dynamic) to commit a stone, s."""
    stand_tolerance_m: float = 0.003
    """Most a stone may move in that stand, m."""
    tilt_deg: float = 1.5
    """Tilt toward either face the wall must survive to commit, deg (0: off)."""
    tilt_s: float = 0.5
    """How long each tilt is held, s."""
    tilt_tolerance_m: float = 0.003
    """Most a stone may move under the tilt, m."""
    reach_m: float = 0.15
    """Stones within this of the new one along the wall are dynamic in stand and tilt, m."""
    shake_m: float = 0.002
    """Amplitude of the shake the plan so far, rebuilt, must survive to commit, m."""
    shake_hz: float = 2.0
    """Frequency of that shake, Hz."""
    shake_s: float = 5.0
    """Duration of that shake, s."""
    shake_tolerance_m: float = 0.005
    """Most a stone may move in that shake, m."""
    grade_cost_m: float = 0.006
    """Cost per course of laying a stone graded for a higher course (a third: lower), m."""
    course_retries: int = 2
    """Times a short course is laid again, with random costs."""
    relays: int = 2
    """Times the course below a course left short after its retries is laid again (with random
    costs), and then that course, while either is short."""
    retry_bias_m: float = 0.006
    """S.d. of a retry's random cost per stone, m."""
    max_opening_m: float = 0.03
    """Widest opening a complete course may leave, m."""
    verify_s: float = 5.0
    """How long the finished plan, rebuilt, must stand; it is trimmed until it does, s."""
    verify_tolerance_m: float = 0.01
    """Most a stone may move in that stand, m."""

    def to_json(self) -> dict:
        """The settings as a plan records them: ``planner``, ``format`` and the fields that
        differ from the defaults (:func:`~drystack.records.to_record`)."""
        return {"planner": "mason", "format": SETTINGS_FORMAT, **to_record(self)}

    def at_rate(self, hz: float) -> MasonConfig:
        """These settings with the engine stepped at ``hz`` a second, the settle test's step
        counts scaled so that each lasts as long (:func:`~drystack.feasible.at_engine_rate`)."""
        return at_engine_rate(self, hz, "settle")
