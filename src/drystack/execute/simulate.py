"""Small functions on a :class:`~drystack.physics.World` that execution needs (kept here so
physics.py stays as it is): judge a placement, measure and clear a penetration, settle."""

from __future__ import annotations

import numpy as np

from drystack.execute.config import ExecutionConfig
from drystack.execute.results import classify
from drystack.geometry import Pose, rotation_angle, translation_distance
from drystack.physics import World

# ---------------------------------------------------------------------------------------------
# Simulation helpers (small functions on a World, kept here so physics.py stays as it is)


def judge(
    world: World,
    body: int,
    intended: Pose,
    before: dict[int, Pose],
    config: ExecutionConfig,
    offset: Pose | None = None,
) -> tuple[str, float, float, int]:
    """How a placement of ``body`` meant for ``intended`` went, once settled: its class
    (:func:`classify`), how far (m) and how much (rad) the stone lies from ``intended``, and how
    many of the stones in ``before`` (their poses before it) moved beyond the tolerance.
    ``offset``: the executed stone's frame in the model's (see :func:`real_stone`)."""
    now = world.pose(body)
    if offset is not None:
        now = now.multiply(offset.inverse())
    moved = sum(
        translation_distance(p, world.pose(b)) > config.tolerance_m for b, p in before.items()
    )
    d, a = translation_distance(intended, now), rotation_angle(intended, now)
    return classify(d, a, moved, config), d, a, int(moved)


def penetration_m(world: World, body: int, others: list[int]) -> float:
    """How deep ``body`` penetrates any of ``others`` (and the ground), m; 0 when it does not."""
    pb = world.pb
    deepest = 0.0
    for other in [*others, *([world.ground] if world.ground is not None else [])]:
        for cp in pb.getClosestPoints(
            bodyA=body, bodyB=other, distance=0.0, physicsClientId=world.client
        ):
            deepest = max(deepest, -float(cp[8]))
    return deepest


def lift_clear(world: World, body: int, others: list[int], config: ExecutionConfig) -> float:
    """Raise ``body`` until it penetrates nothing by more than ``config.penetration_m``; the
    lift, m."""
    start = world.pose(body)
    lift = 0.0
    while penetration_m(world, body, others) > config.penetration_m and lift < config.max_lift_m:
        lift += config.lift_step_m
        world.set_pose(body, Pose.from_arrays(start.p + [0.0, 0.0, lift], start.quat_xyzw))
    return lift


def settle(world: World, bodies: list[int], config: ExecutionConfig) -> int:
    """Step until the ``bodies`` are at rest (see :class:`ExecutionConfig`); the steps taken."""
    dt = config.physics.timestep_s
    chunk = 6
    need = max(1, int(round(config.settle_run_s / dt / chunk)))
    min_steps = int(round(config.settle_min_s / dt))
    max_steps = int(round(config.settle_max_s / dt))
    steps, still = 0, 0
    while steps < max_steps:
        world.step(chunk)
        steps += chunk
        slow = True
        for b in bodies:
            v, w = world.velocity(b)
            if (
                np.linalg.norm(v) > config.settle_speed_m_s
                or np.linalg.norm(w) > config.settle_angular_rad_s
            ):
                slow = False
                break
        still = still + 1 if slow else 0
        if steps >= min_steps and still >= need:
            break
    return steps
