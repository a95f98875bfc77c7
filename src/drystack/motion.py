"""How far a structure's stones move on their own in the commit's tests: the stand, and a base
tilted toward each of the four horizontal directions (:func:`tilt_test`, :func:`bare_motion`),
as the commit's checks (:mod:`drystack.commit`) and the workers that measure the greedy wall
planner's baseline (:mod:`drystack.parallel`) run them."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

import numpy as np

from drystack.physics import PhysicsConfig, World

if TYPE_CHECKING:
    from drystack.planner_config import PlannerConfig


FOUR_WAYS = ((1, 0), (0, 1), (-1, 0), (0, -1))
"""The tilts of the greedy wall planner's commit: toward +x, +y, -x, -y, in that order."""


def tilted(
    world: World,
    bodies: list[int],
    held,
    deg: float,
    seconds: float,
    physics: PhysicsConfig,
    directions: tuple[tuple[int, int], ...] = FOUR_WAYS,
) -> bool:
    """A tilt test in ``world``: from its state now, the base tilted ``deg`` toward each of
    ``directions`` ((dx, dy) unit steps) in turn (a lateral pull of g sin(tilt), ``seconds``
    each, the state restored between), ``held(k, start)`` ({body: pose at the start of the
    k-th}) saying whether ``bodies`` held; whether all did, stopping at the first that did not.
    ``world`` is left in its state before, under gravity again."""
    standing = world.save_state()
    g = physics.gravity_m_s2
    a = np.radians(deg)
    try:
        for k, (dx, dy) in enumerate(directions):
            world.restore_state(standing)
            start = {b: world.pose(b) for b in bodies}
            world.pb.setGravity(
                g * np.sin(a) * dx,
                g * np.sin(a) * dy,
                -g * np.cos(a),
                physicsClientId=world.client,
            )
            world.step(int(round(seconds / physics.timestep_s)))
            world.pb.setGravity(0, 0, -g, physicsClientId=world.client)
            if not held(k, start):
                return False
        return True
    except BaseException:
        world.pb.setGravity(0, 0, -g, physicsClientId=world.client)
        raise
    finally:
        world.restore_state(standing)
        world.remove_state(standing)


def tilt_test(world: World, bodies: list[int], held, config: PlannerConfig) -> bool:
    """The greedy wall planner's tilt test in ``world`` (:func:`tilted`): ``config.tilt_test_deg``
    toward each of the four horizontal directions (:data:`FOUR_WAYS`), ``tilt_test_s``
    each."""
    return tilted(world, bodies, held, config.tilt_test_deg, config.tilt_test_s, config.physics)


def bare_motion(
    world: World,
    bodies: list[int],
    config: PlannerConfig,
    on_stand: Callable[[dict[int, float]], None] | None = None,
) -> list[dict[int, float]]:
    """How far (m) each of ``bodies`` moves when ``world`` (a copy, used up), all its stones
    made dynamic, stands ``config.commit_seconds`` and then is put through each tilt of
    :func:`tilt_test`: [stand, tilt +x, +y, -x, -y] (only the stand without a tilt test),
    the stand's passed to ``on_stand`` as soon as it is known."""
    world.set_dynamic_only(None)
    start = {b: world.pose(b) for b in bodies}
    world.step(int(round(config.commit_seconds / config.physics.timestep_s)))
    out = [world.moves(start)]
    if on_stand is not None:
        on_stand(out[0])
    if config.tilt_test_deg > 0:
        tilt_test(world, bodies, lambda k, start: out.append(world.moves(start)) or True, config)
    return out


class BareMotion(Protocol):
    """The structure's own motion (:func:`bare_motion`) as a commit reads it: :meth:`stand`
    (the stand test's, {body: m}) and :meth:`all` (the stand's, then each tilt's)."""

    def stand(self) -> dict[int, float]: ...

    def all(self) -> list[dict[int, float]]: ...


class MeasuredMotion:
    """A :class:`BareMotion` measured in this process."""

    def __init__(self, measures: list[dict[int, float]]):
        self._measures = measures

    def stand(self) -> dict[int, float]:
        return self._measures[0]

    def all(self) -> list[dict[int, float]]:
        return self._measures
