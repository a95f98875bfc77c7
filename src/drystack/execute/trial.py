"""One trial of a plan (:func:`execute_trial`: every placement with its drawn errors, open or
closed loop) and many (:func:`execute`)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from drystack.errors import DrystackError
from drystack.execute.config import ExecutionConfig, ReplanConfig
from drystack.execute.error_models import (
    ErrorModel,
    _small_rotation,
    draw_step,
    executed_pose,
    real_stone,
)
from drystack.execute.replan import _Built, _Replanner
from drystack.execute.results import ExecutionReport, StepResult, TrialResult
from drystack.execute.simulate import judge, lift_clear, settle
from drystack.geometry import Pose, translation_distance
from drystack.physics import World
from drystack.plan import Plan

# ---------------------------------------------------------------------------------------------
# One trial


def trial_rngs(seed: int, trial: int) -> dict[str, np.random.Generator]:
    """Independent streams of one trial: ``stones`` (reality gap), ``steps`` (pose errors),
    ``observe`` and ``replan`` (closed loop only), so that open and closed loop meet the same
    errors."""
    children = np.random.SeedSequence([int(seed), int(trial)]).spawn(4)
    return {
        name: np.random.default_rng(c)
        for name, c in zip(("stones", "steps", "observe", "replan"), children)
    }


def execute_trial(
    plan: Plan,
    errors: ErrorModel,
    config: ExecutionConfig = ExecutionConfig(),
    seed: int = 0,
    trial: int = 0,
    closed_loop: bool = False,
    replan: ReplanConfig = ReplanConfig(),
    on_step: Callable[[int, int], None] | None = None,
    frames: list | None = None,
    arm=None,
    on_frame: Callable[[World], None] | None = None,
    programs: list | None = None,
) -> TrialResult:
    """Execute ``plan`` once in a fresh world (see the module's docstring).

    Args:
        on_step: called with (steps done, steps) after each placement.
        frames: if given, a list that receives, after each placement, the (stone, pose, course)
            of every stone in the world (for drawing the execution).
        arm: an :class:`~drystack.arm.ArmConfig`: a simulated Panda picks each stone from a
            pick-up area and places it (see :mod:`drystack.arm`); None: the stone is put at its
            release pose directly.
        on_frame: with ``arm``, called with the world every ``arm.frame_every_steps`` steps.
        programs: with ``arm``, one recorded :class:`~drystack.arm.PickAndPlace` per step (a
            sequence file's, :mod:`drystack.exports.sequence`) that the arm replays as it is.
    """
    t0 = time.perf_counter()
    rngs = trial_rngs(seed, trial)
    reals = {sid: real_stone(s, errors, rngs["stones"]) for sid, s in plan.stones.items()}
    draws = [draw_step(errors, rngs["steps"]) for _ in plan.steps]
    replanner = _Replanner(plan, replan, config.physics) if closed_loop else None
    results: list[StepResult] = []
    with World(config.physics) as world:
        for sid in plan.stones:
            world.body(reals[sid][0])
        built: list[_Built] = []
        robot = None
        if arm is not None:
            from drystack.arm import Arm

            centre = np.mean([s.pose.p[:2] for s in plan.steps], axis=0)
            robot = Arm(world, centre, arm, None if on_frame is None else lambda: on_frame(world))
        for k, step in enumerate(plan.steps):
            stone, offset = reals[step.stone]
            intended, how, tried = step.pose, "planned", 0
            if replanner is not None and built:
                observed = [
                    (
                        b.step,
                        _observe(
                            world.pose(b.body).multiply(b.offset.inverse()), replan, rngs["observe"]
                        ),
                    )
                    for b in built
                ]
                if replan.keep_planned and replanner.keeps(
                    step, observed, config, errors.release_height_m
                ):
                    how = "kept"
                else:
                    found, tried = replanner.replan(step, observed, rngs["replan"])
                    intended, how = (
                        (found, "replanned") if found is not None else (step.pose, "fallback")
                    )
                    if how == "fallback" and replan.set_aside:
                        results.append(
                            StepResult(
                                k,
                                step.stone,
                                step.course,
                                "set_aside",
                                displacement_m=0.0,
                                rotation_rad=0.0,
                                moved_others=0,
                                lift_m=0.0,
                                replan="set_aside",
                                replan_candidates=tried,
                            )
                        )
                        if on_step is not None:
                            on_step(k + 1, len(plan.steps))
                        continue
            others = [b.body for b in built]
            before = {b: world.pose(b) for b in others}
            aim = executed_pose(intended, draws[k])
            body = world.body(stone)
            release = aim.multiply(offset)
            touched, depth = 0, 0.0
            if robot is not None:
                program = None
                if programs is not None:  # the real stone waits where the program has its model
                    program = replace(programs[k], pick=programs[k].pick.multiply(offset))
                log = robot.place(
                    stone,
                    body,
                    release,
                    errors.release_height_m,
                    {b: s.step.stone for b, s in zip(others, built)},
                    program,
                )
                lift = 0.0
                touched, depth = len(log.touched), log.max_penetration_m
            else:
                release = Pose.from_arrays(
                    release.p + [0.0, 0.0, errors.release_height_m], release.quat_xyzw
                )
                world.add_stone(stone, release)
                lift = lift_clear(world, body, others, config)
            settle(world, [*others, body], config)
            outcome, d, a, moved = judge(world, body, intended, before, config, offset)
            results.append(
                StepResult(
                    k,
                    step.stone,
                    step.course,
                    outcome,
                    d,
                    a,
                    moved,
                    lift + errors.release_height_m,
                    how,
                    tried,
                    translation_distance(intended, step.pose),
                    touched,
                    depth,
                )
            )
            built.append(_Built(body, offset, step, intended))
            if frames is not None:
                frames.append(
                    [
                        (
                            plan.stones[b.step.stone],
                            world.pose(b.body).multiply(b.offset.inverse()),
                            b.step.course,
                        )
                        for b in built
                    ]
                )
            if on_step is not None:
                on_step(k + 1, len(plan.steps))
        in_place = sum(
            judge(world, b.body, b.intended, {}, config, b.offset)[0] == "success" for b in built
        )
    return TrialResult(trial, tuple(results), time.perf_counter() - t0, in_place)


def _observe(true_pose: Pose, config: ReplanConfig, rng: np.random.Generator) -> Pose:
    """The true pose seen through the observation error."""
    t = rng.normal(0.0, config.observe_translation_sd_m, 3)
    r = _small_rotation(rng, np.radians(config.observe_rotation_sd_deg))
    return Pose.from_rotation(true_pose.p + t, r * true_pose.rotation)


def execute(
    plan: Plan,
    errors: ErrorModel = ErrorModel(),
    config: ExecutionConfig = ExecutionConfig(),
    trials: int = 10,
    seed: int = 0,
    closed_loop: bool = False,
    replan: ReplanConfig = ReplanConfig(),
    plan_name: str = "plan",
    progress: Callable[[int, int], None] | None = None,
    arm=None,
    programs: list | None = None,
) -> ExecutionReport:
    """Execute ``plan`` ``trials`` times (trial k draws its errors from (seed, k)).

    Raises:
        DrystackError: the plan has no steps.
    """
    if not plan.steps:
        raise DrystackError(f"{plan_name}: the plan has no steps")
    total = trials * len(plan.steps)
    results = []
    for t in range(trials):
        done = t * len(plan.steps)
        results.append(
            execute_trial(
                plan,
                errors,
                config,
                seed,
                t,
                closed_loop,
                replan,
                on_step=None if progress is None else (lambda d, n, b=done: progress(b + d, total)),
                arm=arm,
                programs=programs,
            )
        )
    kind = str((plan.target or {}).get("type", "wall"))
    return ExecutionReport(
        plan_name,
        kind,
        "closed-loop" if closed_loop else "open-loop",
        seed,
        errors,
        config,
        replan if closed_loop else None,
        tuple(results),
        arm.to_json() if arm is not None else None,
    )
