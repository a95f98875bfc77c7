"""Verification: rebuild a plan from its file alone in a fresh world and see whether it stands.

:func:`verify` places the stones in order at their planned poses (each dynamic, given a short
settle before the next), lets the structure stand, and reports every stone's displacement from
its planned pose. :func:`shake` then excites the base laterally, ``x(t) = A sin(2 pi f t)``: in
the base's frame that is an extra horizontal gravity ``-x''(t)``, which is how it is applied
(exactly equivalent for rigid bodies on a rigid base), and reports whether and when a stone
moved beyond the tolerance relative to the base.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from drystack.geometry import rotation_angle, translation_distance
from drystack.physics import PhysicsConfig, World
from drystack.plan import Plan
from drystack.records import from_json


@dataclass(frozen=True)
class StoneDisplacement:
    stone: str
    course: int
    displacement_m: float
    rotation_rad: float


@dataclass(frozen=True)
class VerifyReport:
    """Per-stone displacement after standing ``seconds``; ``passed`` when all are within
    ``tolerance_m``."""

    seconds: float
    tolerance_m: float
    stones: list[StoneDisplacement]

    @property
    def max_displacement_m(self) -> float:
        return max((s.displacement_m for s in self.stones), default=0.0)

    @property
    def passed(self) -> bool:
        return all(s.displacement_m <= self.tolerance_m for s in self.stones)

    def to_json(self) -> dict:
        return {
            "passed": self.passed,
            "seconds": self.seconds,
            "tolerance_m": self.tolerance_m,
            "max_displacement_m": self.max_displacement_m,
            "stones": [asdict(s) for s in self.stones],
        }


@dataclass(frozen=True)
class ShakeReport:
    """Outcome of a lateral base excitation: ``failed``, the time of failure (s) and the stone
    that first moved beyond the tolerance relative to the base."""

    amplitude_m: float
    frequency_hz: float
    direction: str
    seconds: float
    tolerance_m: float
    failed: bool
    failure_time_s: float | None
    first_stone: str | None
    max_displacement_m: float

    @property
    def peak_acceleration_m_s2(self) -> float:
        return self.amplitude_m * (2 * np.pi * self.frequency_hz) ** 2

    def to_json(self) -> dict:
        return asdict(self) | {"peak_acceleration_m_s2": self.peak_acceleration_m_s2}


def rebuild(world: World, plan: Plan, settle_s: float = 0.25) -> dict[str, int]:
    """Place the plan's stones in order at their poses, each settling ``settle_s`` before the
    next; returns {stone id: body}."""
    bodies = {}
    steps = int(round(settle_s / world.config.timestep_s))
    for step in plan.steps:
        stone = plan.stones[step.stone]
        bodies[step.stone] = world.add_stone(stone, step.pose)
        world.step(steps)
    return bodies


def _displacements(world: World, plan: Plan, bodies: dict[str, int]) -> list[StoneDisplacement]:
    out = []
    for step in plan.steps:
        now = world.pose(bodies[step.stone])
        out.append(
            StoneDisplacement(
                step.stone,
                step.course,
                translation_distance(step.pose, now),
                rotation_angle(step.pose, now),
            )
        )
    return out


PHYSICS_CHECKS = PhysicsConfig.LIMITS
"""The limits of recorded engine settings (:attr:`PhysicsConfig.LIMITS`)."""


def planned_physics(plan: Plan) -> PhysicsConfig:
    """The engine settings ``plan`` was planned with, as its parameters record them
    (``parameters.planner.physics``); the defaults where it records none.

    Raises:
        DrystackError: the recorded settings are not an object, name an unknown field, or hold
            a value not of its field's type (a timestep, iteration count or gravity that is not
            positive, a friction or restitution below 0), in one line that names the field.
    """
    parameters = plan.parameters if isinstance(plan.parameters, dict) else {}
    planner = parameters.get("planner")
    if not isinstance(planner, dict) or "physics" not in planner:
        return PhysicsConfig()
    return from_json(PhysicsConfig, planner["physics"], "parameters.planner.physics")


def verify(
    plan: Plan,
    seconds: float = 5.0,
    tolerance_m: float = 0.01,
    physics: PhysicsConfig = PhysicsConfig(),
) -> VerifyReport:
    """Rebuild ``plan`` in a fresh world, let it stand ``seconds``, report displacements."""
    with World(physics) as world:
        bodies = rebuild(world, plan)
        world.step(int(round(seconds / physics.timestep_s)))
        return VerifyReport(seconds, tolerance_m, _displacements(world, plan, bodies))


def shake(
    plan: Plan,
    amplitude_m: float = 0.002,
    frequency_hz: float = 2.0,
    seconds: float = 5.0,
    direction: str = "across",
    tolerance_m: float = 0.01,
    physics: PhysicsConfig = PhysicsConfig(),
) -> ShakeReport:
    """Rebuild ``plan``, then shake its base sideways: ``across`` the wall (y) or ``along`` it (x).

    The excitation ramps in over its first period so that it starts without a jolt. A plan
    that does not stand still before the shake (a stone already more than ``tolerance_m`` from
    its planned pose after the 0.5 s it is given to settle) fails at 0 s: a wall that fell
    does not survive a shake.
    """
    if direction not in ("across", "along"):
        raise ValueError("direction must be 'across' or 'along'")
    axis = np.array([0.0, 1.0, 0.0]) if direction == "across" else np.array([1.0, 0.0, 0.0])
    g = physics.gravity_m_s2
    with World(physics) as world:
        bodies = rebuild(world, plan)
        world.step(int(round(0.5 / physics.timestep_s)))
        ref = {sid: world.pose(b) for sid, b in bodies.items()}
        settled = {s.stone: translation_distance(s.pose, ref[s.stone]) for s in plan.steps}
        fallen = [sid for sid, d in settled.items() if d > tolerance_m]
        dt = physics.timestep_s
        omega = 2 * np.pi * frequency_hz
        n = 0 if fallen else int(round(seconds / dt))  # a fallen wall is not shaken
        worst, failed_at, first = 0.0, None, None
        if fallen:
            worst, failed_at, first = max(settled.values()), 0.0, fallen[0]
        for k in range(n):
            t = k * dt
            ramp = min(1.0, t * frequency_hz)
            base_acc = -amplitude_m * omega**2 * np.sin(omega * t) * ramp
            a = -base_acc * axis  # the inertial force in the base's frame
            world.pb.setGravity(a[0], a[1], -g, physicsClientId=world.client)
            world.step()
            if k % 8 == 0 or k == n - 1:
                for sid, b in bodies.items():
                    d = translation_distance(ref[sid], world.pose(b))
                    worst = max(worst, d)
                    if d > tolerance_m and failed_at is None:
                        failed_at, first = t, sid
                if failed_at is not None:
                    break
        return ShakeReport(
            amplitude_m,
            frequency_hz,
            direction,
            seconds,
            tolerance_m,
            failed_at is not None,
            failed_at,
            first,
            worst,
        )
