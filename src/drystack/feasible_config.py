"""Algorithm 1's settings (:class:`FeasibleConfig`), the engine-rate scaling every planner's
settings share (:func:`at_engine_rate`) and the region a placement's releases are spread over
(:class:`Region`); the test itself is :mod:`drystack.feasible`."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

import numpy as np

from drystack.orientations import SAMPLERS

DYNAMICS = ("full", "local", "frozen")
"""The placed stones simulated while a candidate settles (:class:`FeasibleConfig`)."""


@dataclass(frozen=True)
class FeasibleConfig:
    """Parameters of Algorithm 1, units in the names (step counts in engine steps, see
    :attr:`STEP_FIELDS`). ``hold_steps = 0``, ``max_structure_shift_m =
    max_structure_rotation_deg = inf`` and ``early_exit_factor = inf`` give the paper's test
    exactly.

    ``dynamics``: ``full`` simulates every placed stone while a candidate settles (the paper);
    ``local`` only those whose bounding box meets the stone's at release grown by
    ``local_reach_m`` sideways and downward (and, with ``local_supports``, the stones those
    touch); ``frozen`` (beyond the paper) none, leaving to the planner's commit checks whether
    the structure bears the stone. ``release_heights``: ``rays`` casts the engine's rays,
    ``hulls`` (beyond the paper) intersects vertical lines with the placed stones' convex parts
    grown by :data:`HULL_MARGIN_M`, about a tenth of the cost; how the two differ was measured
    in ``docs/speed.md``, "Settings and what they were measured to do (FeasibleConfig)".
    """

    grid_step_m: float = 0.01
    """Pitch of the grid of release positions over a placement's region, m."""
    orientations_per_position: int = 8
    """Orientations released at each grid position."""
    sampler: str = "uniform"
    """Orientation sampler: ``uniform`` on SO(3) (the paper) or ``flat`` (thinnest extent up)."""
    flat_tilt_deg: float = 10.0
    """Scale of the ``flat`` sampler's random tilt from lying flat, deg (half-normal)."""
    flat_yaw_deg: float = 0.0
    """Centre of the ``flat`` sampler's yaw, deg (0: longest extent along the wall)."""
    flat_yaw_spread_deg: float = 180.0
    """Half-width of the ``flat`` sampler's yaw range about ``flat_yaw_deg``, deg."""
    clearance_m: float = 0.003
    """Height above the structure under the stone at which it is released, m."""
    min_contacts: int = 3
    """Contact points at which a falling stone is stopped (Algorithm 1, lines 6-8)."""
    max_drop_steps: int = 240
    """Steps a released stone may fall before it has ``min_contacts``, else rejected."""
    settle_speed_m_s: float = 0.005
    """Linear speed below which a stone counts as at rest, m/s."""
    settle_angular_rad_s: float = 0.05
    """Angular speed below which a stone counts as at rest, rad/s."""
    settle_run_steps: int = 10
    """Consecutive steps at rest after which a stone has settled, steps."""
    max_settle_steps: int = 480
    """Engine steps a stone may take to settle before it is rejected, steps."""
    hold_steps: int = 120
    """Steps the settled stone is then held to check that it stays, steps (0: the paper)."""
    hold_drift_m: float = 0.002
    """Most the stone's CoM may move while held, m."""
    hold_rotation_deg: float = 2.0
    """Most the stone may turn while held, deg."""
    accept_distance_m: float = 0.03
    """Farthest the stone may come to rest from its release pose, m (line 15)."""
    accept_angle_deg: float = 45.0
    """Most the stone may turn from its release pose to its rest, deg (line 15)."""
    contact_steps: int = 10
    """Steps after the test over which contact points are pooled (Section 3.2.2)."""
    max_structure_shift_m: float = 0.005
    """Most any placed stone may move while a candidate settles, m (inf: the paper)."""
    max_structure_rotation_deg: float = 3.0
    """Most any placed stone may turn while a candidate settles, deg."""
    early_exit_factor: float = 2.0
    """Stop a candidate once it moved this times the accept distance or angle (inf: never)."""
    dynamics: str = "full"
    """Placed stones simulated while a candidate settles: ``full``, ``local`` or ``frozen``."""
    local_reach_m: float = 0.03
    """With ``local``: how far beyond the stone's box placed stones are simulated, m."""
    local_supports: bool = True
    """With ``local``: also simulate the stones that the simulated ones touch."""
    release_heights: str = "rays"
    """How the release height reads the structure: engine ``rays`` or numpy ``hulls``."""

    RETIRED = {"reseed": False, "screen_factor": 1, "screen_gap_m": 0.004, "screen_grid_m": 0.002}
    """The settings retired in issue 43 (a release once more where a candidate came to rest,
    and a screen of the orientations by the support they promise; git tag ``lab-2026-12``),
    each at the value that turned it off: the records written before (format 1) held them,
    and a settings file may hold them at these values (:func:`~drystack.records.from_json`)."""

    LIMITS = {
        "unbounded": ("max_structure_shift_m", "max_structure_rotation_deg", "early_exit_factor")
    }
    """Fields that may be infinite (recorded as ``"inf"``; :func:`~drystack.records.from_json`)."""

    STEP_FIELDS = (
        "max_drop_steps",
        "settle_run_steps",
        "max_settle_steps",
        "hold_steps",
        "contact_steps",
    )
    """The parameters counted in engine steps (of :attr:`PhysicsConfig.timestep_s
    <drystack.physics.PhysicsConfig.timestep_s>`, 1/240 s by default)."""

    def to_json(self) -> dict:
        return asdict(self)

    def at_rate(self, factor: float) -> FeasibleConfig:
        """These settings for an engine stepped ``factor`` times as often: every step count
        times ``factor`` (rounded; a count above 0 stays above 0), so that each lasts as long."""
        if factor <= 0:
            raise ValueError("the step rate factor must be positive")
        scaled = {}
        for name in self.STEP_FIELDS:
            n = getattr(self, name)
            scaled[name] = max(1, int(round(n * factor))) if n > 0 else 0
        return replace(self, **scaled)

    def __post_init__(self):
        if self.sampler not in SAMPLERS:
            raise ValueError(
                f"unknown orientation sampler '{self.sampler}' (choose from {', '.join(SAMPLERS)})"
            )
        if self.dynamics not in DYNAMICS:
            raise ValueError(
                f"unknown dynamics '{self.dynamics}' (choose from {', '.join(DYNAMICS)})"
            )
        if self.grid_step_m <= 0 or self.orientations_per_position < 1:
            raise ValueError(
                "grid_step_m must be positive and orientations_per_position at least 1"
            )
        if self.release_heights not in ("rays", "hulls"):
            raise ValueError(
                f"unknown release_heights '{self.release_heights}' (choose from rays, hulls)"
            )


def at_engine_rate(config, hz: float, field: str = "feasible"):
    """``config``, a planner's settings (a frozen dataclass with ``physics`` and a
    :class:`FeasibleConfig` named ``field``: a wall's or a tower's), with the engine stepped at
    ``hz`` a second (240 by default): the timestep 1/``hz``, and the feasible test's step counts
    scaled so that each lasts as long as before (the settings in seconds stay as they are)."""
    if not hz > 0:
        raise ValueError("the engine's rate must be positive")
    factor = hz * config.physics.timestep_s
    return replace(
        config,
        physics=replace(config.physics, timestep_s=1.0 / hz),
        **{field: getattr(config, field).at_rate(factor)},
    )


@dataclass(frozen=True)
class Region:
    """An axis-aligned rectangle of the xy plane, m, over which release positions are spread.

    A grid position is where the stone's CoM is released, or, with ``edge`` (``min`` or
    ``max``), where the stone's end toward -x (``min``) or +x (``max``) is: the stone, however
    it is turned, is then released that far from a neighbour (a joint of known width). ``x_step_m``
    overrides the grid's pitch along x.
    """

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    edge: str | None = None
    x_step_m: float | None = None

    def __post_init__(self):
        if self.edge not in (None, "min", "max"):
            raise ValueError(f"unknown region edge '{self.edge}' (choose from min, max)")

    def grid(self, step_m: float) -> np.ndarray:
        """(n, 2) positions on a grid of pitch ``step_m`` (along x, the region's own if it has
        one), centred in the region."""
        x_step = self.x_step_m if self.x_step_m is not None else step_m
        axes = []
        for lo, hi, pitch in ((self.x_min, self.x_max, x_step), (self.y_min, self.y_max, step_m)):
            n = int(np.floor((hi - lo) / pitch + 1e-9)) + 1
            span = (n - 1) * pitch
            axes.append(lo + 0.5 * ((hi - lo) - span) + pitch * np.arange(n))
        gx, gy = np.meshgrid(axes[0], axes[1], indexing="ij")
        return np.stack([gx.ravel(), gy.ravel()], axis=1)

    @property
    def centre(self) -> np.ndarray:
        return np.array([0.5 * (self.x_min + self.x_max), 0.5 * (self.y_min + self.y_max)])
