"""The named wall variants: each a name, one line, and the planner settings it stands for.

``drystack wall --variant NAME`` plans with one, ``drystack wall --list-variants`` lists them,
and the wall benchmark names its rows by them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

from drystack.errors import DrystackError


@dataclass(frozen=True)
class WallVariant:
    """A named way of planning a wall: ``planner`` is ``mason``
    (:class:`~drystack.walls.mason.MasonConfig`) or ``greedy``
    (:class:`~drystack.planner.PlannerConfig`, the paper's Algorithm 3), ``settings()`` its
    settings."""

    name: str
    line: str
    planner: str
    settings: Callable[[], object]


def _mason():
    from drystack.walls.mason import MasonConfig

    return MasonConfig()


def _greedy():
    from drystack.planner import PlannerConfig

    return PlannerConfig()


def _paper():
    from drystack.planner import PlannerConfig
    from drystack.support import SupportConfig

    base = PlannerConfig()
    return replace(
        base,
        feasible=replace(base.feasible, sampler="uniform", dynamics="full"),
        support=SupportConfig(method="contacts"),
    )


WALL_VARIANTS: dict[str, WallVariant] = {
    v.name: v
    for v in (
        WallVariant(
            "mason",
            "courses laid out before they are built, stones chosen among several (the default)",
            "mason",
            _mason,
        ),
        WallVariant(
            "greedy",
            "the first random stone whose filtered pose stands, courses levelled (until 2026-12-24)",
            "greedy",
            _greedy,
        ),
        WallVariant(
            "paper",
            "the paper's Algorithms 1-3: uniform orientations, every stone simulated, contact supports",
            "greedy",
            _paper,
        ),
    )
}

DEFAULT_WALL_VARIANT = "mason"


def wall_variant(name: str) -> WallVariant:
    """The variant called ``name``; a one-line error naming the choices otherwise."""
    try:
        return WALL_VARIANTS[name]
    except KeyError:
        raise DrystackError(
            f"unknown wall variant '{name}' (choose from {', '.join(WALL_VARIANTS)})"
        ) from None
