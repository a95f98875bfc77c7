"""Execution in simulation: build a plan in a fresh world with the errors a robot makes.

Section 4.2 of the paper executes its plans open-loop with a UR5, a two-finger gripper and a
wrist RGB-D camera, and names the failures' causes: pose detection error, pick-up error, the
opening gripper moving placed stones, mesh vs real stone differences, contact modelling error.
Here each is an error model with a physical unit (:class:`ErrorModel`), and each placement is
classified as the paper's Table 3 does (:func:`classify`):

- *success*: the stone ends within ``tolerance_m`` / ``tolerance_deg`` of the pose it was meant
  to take, and no other stone moved more than ``tolerance_m``;
- *poor placement*: the stone ends farther than that from its pose (it fell, slid or tipped), or
  it moved exactly one other stone beyond the tolerance;
- *structure collapse*: at least ``collapse_min_moved`` of the stones already placed (the
  brief: "more than one other stone") moved beyond the tolerance during this placement.

How a pose error reaches the stone. The robot grasps the stone where it *believes* it is (the
detected pose ``D = T E``, with ``T`` the true pose and ``E`` the detection error in the stone's
frame) and moves the gripper so that the believed stone lands on the planned pose ``P``; the
true stone then lands on ``P E^-1``. The grasp/placement error (the arm's and the grasp's slip)
is then a world-frame translation and a rotation about the stone's centre of mass. The stone is
released ``release_height_m`` above that pose, and raised further until it does not penetrate
the structure (a robot that stops its descent on contact). The reality gap: the executed stone is
a copy of the planned one with its friction and mass scaled by ``1 + sd N(0, 1)`` and its
surface displaced along the normals by a smooth random field of r.m.s. ``mesh_noise_m``; its
centre of mass and principal axes move with it, so it sits in the gripper off the model's frame.

Closed loop (beyond the paper, its future work): before each placement the structure is observed
(true poses plus a Gaussian observation error, the perception benchmark's by default) and rebuilt
in a *belief* world from the planner's stone models. The next stone is first placed there at its
planned pose, as the execution would place it without error; if that is a success, the planned
pose is kept. Otherwise its placement is re-planned there: the feasible-pose search (Algorithm
1's drop test) over a small region around its planned position, shifted by how far the stones
under it moved, with orientations near the planned one, the plan's own policy (the wall's
hierarchical filter or the tower filter), and a stand check. Where no pose stands, the stone is
set aside (not placed). The executed pose is disturbed by the same error draws as open loop's:
every random draw of a trial comes from streams seeded by (seed, trial), so open and closed loop
meet the same detection, placement and reality-gap errors.

In parts: the error models (:mod:`~drystack.execute.error_models`), the settings
(:mod:`~drystack.execute.config`), the records and rates (:mod:`~drystack.execute.results`),
the world helpers (:mod:`~drystack.execute.simulate`), the closed loop
(:mod:`~drystack.execute.replan`), the trials (:mod:`~drystack.execute.trial`) and the tables
(:mod:`~drystack.execute.tables`); every name is importable from ``drystack.execute``.
"""

from __future__ import annotations

from drystack.execute.config import ExecutionConfig, ReplanConfig
from drystack.execute.error_models import (
    PERCEPTION_RESULTS,
    SHALE_DETECTION_ROTATION_SD_DEG,
    SHALE_DETECTION_TRANSLATION_SD_M,
    ErrorModel,
    StepDraws,
    draw_step,
    executed_pose,
    perception_errors,
    real_stone,
)
from drystack.execute.replan import _feasible_config, _support_config, target_of
from drystack.execute.results import (
    EXECUTION_FORMAT,
    OUTCOMES,
    ExecutionReport,
    StepResult,
    TrialResult,
    classify,
    group_rates,
    summary,
    wilson,
)
from drystack.execute.simulate import judge, lift_clear, penetration_m, settle
from drystack.execute.tables import (
    LABELS,
    PAPER_TABLE3,
    course_table,
    describe_errors,
    markdown,
    paired_difference,
    paired_mean_difference,
    stone_table,
    trial_grid,
)
from drystack.execute.trial import execute, execute_trial, trial_rngs

__all__ = [
    "EXECUTION_FORMAT",
    "LABELS",
    "OUTCOMES",
    "PAPER_TABLE3",
    "PERCEPTION_RESULTS",
    "SHALE_DETECTION_ROTATION_SD_DEG",
    "SHALE_DETECTION_TRANSLATION_SD_M",
    "ErrorModel",
    "ExecutionConfig",
    "ExecutionReport",
    "ReplanConfig",
    "StepDraws",
    "StepResult",
    "TrialResult",
    "_feasible_config",
    "_support_config",
    "classify",
    "course_table",
    "describe_errors",
    "draw_step",
    "execute",
    "execute_trial",
    "executed_pose",
    "group_rates",
    "judge",
    "lift_clear",
    "markdown",
    "paired_difference",
    "paired_mean_difference",
    "penetration_m",
    "perception_errors",
    "real_stone",
    "settle",
    "stone_table",
    "summary",
    "target_of",
    "trial_grid",
    "trial_rngs",
    "wilson",
]
