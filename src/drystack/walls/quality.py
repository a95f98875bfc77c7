"""Wall-quality figures of a planned wall, as a mason (and a masonry lab) would judge it.

Every figure is read off the plan alone (the stones at their planned poses), but the tilt
margin, which rebuilds the plan in a fresh world and tilts its base.
"""

from __future__ import annotations

import numpy as np

from drystack.errors import DrystackError
from drystack.physics import PhysicsConfig, World
from drystack.plan import Plan
from drystack.targets import PlacedStone, Wall
from drystack.verify import rebuild

BROKEN_M = 0.02
"""A joint counts as broken when it lies at least this far along the wall (m) from every joint
of the course below (a quarter of a mean shale stone's length)."""

COMPLETE_STONES = 3
"""A course of at least this many stones counts towards a complete wall."""


def wall_of(plan: Plan) -> Wall:
    """The :class:`~drystack.targets.Wall` a plan's target records (a one-line error for one
    that is no wall)."""
    fields = set(Wall.__dataclass_fields__)
    try:
        return Wall(**{k: v for k, v in plan.target.items() if k in fields})
    except (TypeError, ValueError) as e:
        raise DrystackError(f"the plan's target is not a wall: {e}") from None


def placed_stones(plan: Plan) -> list[PlacedStone]:
    """Each step's stone at its planned pose (its extent along the wall from its hulls)."""
    return [
        PlacedStone.at(i, plan.stones[st.stone], st.pose, st.course, st.role)
        for i, st in enumerate(plan.steps)
    ]


def openings(wall: Wall, course: list[PlacedStone]) -> list[float]:
    """The openings (m) along a course: between each stone's extent and the next one's, and
    between the wall's ends and the stones nearest them (the whole length for an empty
    course)."""
    spans = sorted(p.x_range for p in course)
    if not spans:
        return [wall.length_m]
    out, reach = [max(0.0, spans[0][0] - wall.x0_m)], spans[0][1]
    for lo, hi in spans[1:]:
        out.append(max(0.0, lo - reach))
        reach = max(reach, hi)
    out.append(max(0.0, wall.x1_m - reach))
    return out


def quality(plan: Plan, wall: Wall | None = None) -> dict:
    """The wall-quality figures of ``plan`` (lengths in m):

    - ``stones_per_course`` and ``complete`` (every course has :data:`COMPLETE_STONES` or more);
    - ``joints_broken`` / ``joints``: joints of the courses above the first that lie at least
      :data:`BROKEN_M` from every joint of the course below;
    - ``filling_ratio``: the stones' volume over the wall's envelope (length x thickness x the
      height of its highest stone);
    - ``levelness_m``: the largest spread (highest less lowest top) of a course's stones;
    - ``widest_opening_m``: the widest opening along any course (:func:`openings`).
    """
    wall = wall or wall_of(plan)
    stones = placed_stones(plan)
    per_course = [sum(p.course == c for p in stones) for c in range(wall.courses)]
    offsets = wall.joint_offsets(stones)
    tops: dict[int, list[float]] = {}
    height = 0.0
    volume = 0.0
    for st in plan.steps:
        stone = plan.stones[st.stone]
        top = float(st.pose.apply(stone.vertices)[:, 2].max())
        tops.setdefault(st.course, []).append(top)
        height = max(height, top)
        volume += stone.volume_m3
    envelope = wall.length_m * wall.thickness_m * height
    widest = max(
        (max(openings(wall, [p for p in stones if p.course == c])) for c in range(wall.courses)),
        default=wall.length_m,
    )
    return {
        "stones_per_course": per_course,
        "complete": all(n >= COMPLETE_STONES for n in per_course),
        "joints": len(offsets),
        "joints_broken": sum(d >= BROKEN_M for d in offsets),
        "joint_offsets_m": [float(d) for d in offsets],
        "filling_ratio": volume / envelope if envelope > 0 else 0.0,
        "height_m": height,
        "levelness_m": max((max(t) - min(t) for t in tops.values()), default=0.0),
        "widest_opening_m": float(widest),
    }


def tilt_margin_deg(
    plan: Plan,
    physics: PhysicsConfig = PhysicsConfig(),
    seconds: float = 2.0,
    tolerance_m: float = 0.01,
    max_deg: float = 30.0,
    resolution_deg: float = 0.25,
) -> float:
    """The tilting-table test: the largest base tilt (deg) toward either face of the wall
    (+y, -y) and either end (+x, -x) at which the rebuilt plan stands ``seconds`` with no stone
    moving more than ``tolerance_m``; the least over the four directions, found by bisection to
    ``resolution_deg``. 0 for a plan that does not stand untilted, or has no stone."""
    if not plan.steps:
        return 0.0
    with World(physics) as world:
        bodies = rebuild(world, plan)
        world.step(int(round(0.5 / physics.timestep_s)))
        standing = world.save_state()
        steps = int(round(seconds / physics.timestep_s))
        g = physics.gravity_m_s2

        def holds(deg: float, direction: tuple[float, float]) -> bool:
            world.restore_state(standing)
            start = {b: world.pose(b) for b in bodies.values()}
            a = np.radians(deg)
            world.pb.setGravity(
                g * np.sin(a) * direction[0],
                g * np.sin(a) * direction[1],
                -g * np.cos(a),
                physicsClientId=world.client,
            )
            world.step(steps)
            world.pb.setGravity(0, 0, -g, physicsClientId=world.client)
            return world.held_still(start, tolerance_m)

        margin = max_deg
        for direction in ((0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0)):
            if not holds(0.0, direction):
                return 0.0
            lo, hi = 0.0, margin
            if holds(hi, direction):
                continue
            while hi - lo > resolution_deg:
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if holds(mid, direction) else (lo, mid)
            margin = lo
        world.remove_state(standing)
        return float(margin)
