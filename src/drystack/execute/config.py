"""Execution's settings: how a placement is simulated and judged (:class:`ExecutionConfig`) and
how the closed loop re-plans (:class:`ReplanConfig`)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

from drystack.execute.error_models import (
    SHALE_DETECTION_ROTATION_SD_DEG,
    SHALE_DETECTION_TRANSLATION_SD_M,
)
from drystack.physics import PhysicsConfig

# ---------------------------------------------------------------------------------------------
# Settings


@dataclass(frozen=True)
class ExecutionConfig:
    """How a placement is simulated and judged. Units in the names.

    After release, the world is stepped at least ``settle_min_s`` and until every placed stone
    is slower than ``settle_speed_m_s`` / ``settle_angular_rad_s`` for ``settle_run_s`` (at most
    ``settle_max_s``). A stone penetrating the structure by more than ``penetration_m`` where it
    is released is raised in ``lift_step_m`` steps (at most ``max_lift_m``).
    """

    tolerance_m: float = 0.01
    tolerance_deg: float = 20.0
    collapse_min_moved: int = 2
    settle_min_s: float = 0.5
    settle_max_s: float = 3.0
    settle_run_s: float = 0.2
    settle_speed_m_s: float = 0.01
    settle_angular_rad_s: float = 0.1
    penetration_m: float = 0.001
    lift_step_m: float = 0.0005
    max_lift_m: float = 0.03
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)

    def to_json(self) -> dict:
        return asdict(self) | {"physics": self.physics.to_json()}


@dataclass(frozen=True)
class ReplanConfig:
    """Closed-loop re-planning. Release positions on a grid of pitch ``grid_step_m`` over a
    square of half side ``half_size_m`` around the planned position (shifted by the median
    horizontal displacement of the stones within ``support_radius_m`` below it), each with the
    planned orientation turned by each of ``yaw_offsets_deg`` about z. The observation error is
    Gaussian with per-axis s.d. ``observe_translation_sd_m`` / ``observe_rotation_sd_deg`` (the
    perception benchmark's). A chosen pose is committed when the structure then stands
    ``commit_s`` with no stone moving more than ``commit_tolerance_m``; else up to
    ``max_commits`` poses are tried. If none stands, the search is run once more over a square
    and yaw offsets ``widen_factor`` times larger (same number of candidates); if still none
    stands, the planned pose is executed (a ``fallback``).

    With ``keep_planned`` the planned pose is tried first: placed there on the observed
    structure as the execution would place it without error, if that placement is a success
    (:func:`classify`) it is executed as planned (``kept``) and nothing is re-planned.
    Re-planning every placement swaps the planner's poses, which passed its tilt and
    fresh-world checks, for poses that passed only the stand above.

    With ``set_aside``, a stone whose planned pose is no success on the observed structure and
    for which no re-planned pose stands there is set aside (not placed; outcome ``set_aside``)
    rather than placed as planned. Rates count a set-aside stone as one of the plan's stones, so
    open and closed loop share their denominators (per planned stone, not per stone placed). Measured on the six default walls (4 trials each), every collapse
    of the closed loop without it came at such a fallback.

    A wall's re-planned pose is chosen by the paper's hierarchical filter
    (:class:`~drystack.policies.WallFilter`); the relaxed filter, which did not pay here
    (``results/execution-relaxed.md``), was retired in issue 43 (git tag ``lab-2026-12``)."""

    half_size_m: float = 0.006
    grid_step_m: float = 0.006
    yaw_offsets_deg: tuple[float, ...] = (0.0, -10.0, 10.0)
    support_radius_m: float = 0.06
    observe_translation_sd_m: float = SHALE_DETECTION_TRANSLATION_SD_M
    observe_rotation_sd_deg: float = SHALE_DETECTION_ROTATION_SD_DEG
    belief_settle_s: float = 0.5
    commit_s: float = 1.0
    commit_tolerance_m: float = 0.003
    max_commits: int = 3
    widen_factor: float = 2.0
    keep_planned: bool = True
    set_aside: bool = True

    def to_json(self) -> dict:
        return asdict(self)
