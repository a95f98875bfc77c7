"""A plan's steps in build order, each with its stone: what every export format writes from
(kept apart from :mod:`drystack.exports` so that the format modules need not import the
package that dispatches to them)."""

from __future__ import annotations

from dataclasses import dataclass

from drystack.geometry import Pose
from drystack.plan import Plan
from drystack.stones import Stone


@dataclass(frozen=True)
class Placement:
    """Step ``order`` (0 the first) of a plan: ``stone`` at ``pose`` (its CoM frame in the
    world), in ``course`` with ``role``."""

    order: int
    stone: Stone
    pose: Pose
    course: int
    role: str


def placements(plan: Plan) -> list[Placement]:
    """The plan's steps in build order, each with its stone."""
    return [
        Placement(k, plan.stones[s.stone], s.pose, s.course, s.role)
        for k, s in enumerate(plan.steps)
    ]
