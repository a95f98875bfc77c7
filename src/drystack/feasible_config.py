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
    """Parameters of Algorithm 1, units in the names.

    ``sampler`` chooses the orientations: ``uniform`` on SO(3) (the paper) or ``flat`` (the
    stone's thinnest extent vertical, a random yaw and a tilt of ``flat_tilt_deg`` s.d.).
    ``hold_steps = 0``, ``max_structure_shift_m = max_structure_rotation_deg = inf`` and
    ``early_exit_factor = inf`` give the paper's test exactly.

    ``dynamics = "local"`` simulates, while a candidate settles, only the placed stones it can
    affect: those whose bounding box meets the stone's bounding box at release grown by
    ``local_reach_m`` sideways and downward (as far as an accepted stone can travel) and, with
    ``local_supports``, the stones those touch. The rest of the structure is static, so the cost
    of a candidate depends on its neighbourhood, not on the size of the structure. ``full``
    simulates every placed stone (the paper). ``frozen`` (beyond the paper) simulates none: the
    candidate settles on a static structure, and whether the structure then bears it is left
    to the planner's commit checks, which stand the whole structure dynamic (nothing placed
    moves, so ``max_structure_shift_m`` and ``max_structure_rotation_deg`` reject nothing).

    ``release_heights``: how the release height reads the structure under the stone. ``rays``
    casts the engine's rays (about 200 a candidate, some 50-110 us each on the generated
    stones' hulls); ``hulls`` (beyond the paper) intersects vertical lines with the placed
    stones' convex parts in numpy, once per run, each part grown by the engine's collision
    margin (:data:`HULL_MARGIN_M`) as the rays see it over a level face: about a tenth of the
    cost. The two differ at a stone's edges. The rays (the engine casts them as a sub-simplex
    convex cast) meet a stone up to ~1.7 mm outside its grown hull beside steep faces, so a
    line there can read a stone lower by its whole height; and faces grown flat meet above the
    engine's rounded margin at sharp edges and points, so there the hulls read higher (0.35 mm
    in a scene of shale stones, 6 mm over the point of a steep pyramid). A release height is
    the highest of some 200 lines under the stone: over a planned wall (150 random releases of
    three stones) they were 0.06 mm lower than the rays' at the median, 1.5 mm lower at worst
    and at most 0.05 mm higher. Only Algorithm 1's release heights read it; the tower planner's
    local search and execution's corrected releases read the rays.
    """

    grid_step_m: float = 0.01
    orientations_per_position: int = 8
    sampler: str = "uniform"
    flat_tilt_deg: float = 10.0
    flat_yaw_deg: float = 0.0
    flat_yaw_spread_deg: float = 180.0
    clearance_m: float = 0.003
    min_contacts: int = 3
    max_drop_steps: int = 240
    settle_speed_m_s: float = 0.005
    settle_angular_rad_s: float = 0.05
    settle_run_steps: int = 10
    max_settle_steps: int = 480
    hold_steps: int = 120
    hold_drift_m: float = 0.002
    hold_rotation_deg: float = 2.0
    accept_distance_m: float = 0.03
    accept_angle_deg: float = 45.0
    contact_steps: int = 10
    max_structure_shift_m: float = 0.005
    max_structure_rotation_deg: float = 3.0
    early_exit_factor: float = 2.0
    dynamics: str = "full"
    local_reach_m: float = 0.03
    local_supports: bool = True
    release_heights: str = "rays"

    RETIRED = {"reseed": False, "screen_factor": 1, "screen_gap_m": 0.004, "screen_grid_m": 0.002}
    """The settings retired in issue 43 (a release once more where a candidate came to rest,
    and a screen of the orientations by the support they promise; git tag ``lab-2026-12``),
    each at the value that turned it off. The records of these settings held them (the wall
    planner's ``reseed`` alone): :meth:`to_json` still writes them so that the records (a tower
    run's ``run.json``, the benchmarks' cache names hashed from them) stay what they were, and a
    settings file may hold them at these values (:func:`~drystack.records.settings_from_json`)."""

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
        return {**asdict(self), **self.RETIRED}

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
