"""The commit: the checks a placed stone must pass before the planner keeps it.

A check is a small frozen object with a ``name`` and :meth:`~Check.failure`, which runs it on a
:class:`CommitContext` (the world with the new stone in it, the stones it judges, the plan so
far) and says what failed, or None. :func:`first_failure` runs a list of them in order and
stops at the first that fails. Each planner builds its list from its settings
(:func:`wall_checks` for the greedy wall planner, :func:`mason_checks`, :func:`tower_checks`,
:func:`replan_checks` for the closed loop's re-planned placements), and takes another list in
its place where a caller (a test) gives one.

In-world checks act on ``context.world`` as it is, one after another: :class:`Stand`,
:class:`Tilt`, :class:`FreshStand`, :class:`Drift`; :class:`Nearby` runs its own checks in a
copy of the world where only the stones near the new one move. Rebuilt checks judge the plan
so far in a world of its own, from its poses alone: :class:`Shake`, :class:`PlanVerifies`.
How the stone is put in and taken out again is the planner's (:func:`commit_drop` for a
replayed drop).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Protocol

from drystack.feasible import FeasibleConfig, FeasiblePose, place
from drystack.geometry import Pose
from drystack.motion import FOUR_WAYS, tilted
from drystack.physics import PhysicsConfig, World, within
from drystack.plan import Plan
from drystack.stones import Stone

if TYPE_CHECKING:
    from drystack.execute.config import ReplanConfig
    from drystack.parallel import CandidatePool
    from drystack.planner_config import PlannerConfig
    from drystack.targets import PlacedStone
    from drystack.towers import TowerConfig
    from drystack.walls.mason import MasonConfig

__all__ = [
    "ACROSS_FACES",
    "Check",
    "CommitContext",
    "Drift",
    "FreshStand",
    "Nearby",
    "PlanVerifies",
    "Shake",
    "Stand",
    "Tilt",
    "commit_drop",
    "first_failure",
    "mason_checks",
    "replan_checks",
    "tower_checks",
    "wall_checks",
]

ACROSS_FACES = ((0, 1), (0, -1))
"""The tilts toward either face of a wall (along y), as the mason planner tilts."""


@dataclass
class CommitContext:
    """What a commit's checks look at.

    ``world`` holds the new stone ``body`` where it was put; ``bodies`` are the stones the
    checks judge (the placed ones and the new one); ``physics`` the engine settings of the
    worlds the checks build. The rest is there for the checks that need it: ``plan()`` the plan
    so far with the new stone (:class:`Shake`, :class:`PlanVerifies`), ``planned()`` every
    judged body's pose in the plan (:class:`Drift`), ``allowance(k)`` how far each stone may
    move beyond a tolerance in test k (0 the stand, 1-4 the tilts; None: no allowance),
    ``placed`` the planner's records of the placed stones (:class:`Nearby`), ``pool`` workers
    that may run a check beside the others (:class:`FreshStand`)."""

    world: World
    body: int
    bodies: list[int]
    physics: PhysicsConfig
    plan: Callable[[], Plan] | None = None
    planned: Callable[[], dict[int, Pose]] | None = None
    allowance: Callable[[int], dict[int, float]] | None = None
    placed: Mapping[int, PlacedStone] | None = None
    pool: CandidatePool | None = None
    jobs: dict[int, object] = field(default_factory=dict)

    def allowed(self, k: int) -> dict[int, float] | None:
        """The allowance of test ``k`` (None without one)."""
        return None if self.allowance is None else self.allowance(k)


class Check(Protocol):
    """One check of a commit: ``failure(context)`` runs it and returns the name of what failed
    (its own ``name``, or for :class:`Nearby` that of its check that failed), None if it held.
    A check may also have ``start(context)``, which :func:`first_failure` calls once the checks
    before it have begun to pass, so that it can start work beside them (a pool's worker)."""

    name: str

    def failure(self, context: CommitContext) -> str | None: ...


def first_failure(checks: Sequence[Check], context: CommitContext) -> str | None:
    """Run ``checks`` in order on ``context``; the name of the first that fails, None if all
    hold. After each check that holds, the later checks with a ``start`` that have not started
    are started (on the world as that check leaves it)."""
    for i, check in enumerate(checks):
        failed = check.failure(context)
        if failed is not None:
            return failed
        for later in checks[i + 1 :]:
            start = getattr(later, "start", None)
            if start is not None and id(later) not in context.jobs:
                context.jobs[id(later)] = start(context)
    return None


def commit_drop(
    world: World,
    stone: Stone,
    chosen: FeasiblePose,
    feasible: FeasibleConfig,
    placed: list[int],
    checks: Sequence[Check],
    **context,
) -> str | None:
    """Replay ``stone``'s drop to ``chosen`` in ``world`` (exactly; else the engine changed
    under us, a RuntimeError) and run ``checks`` on it with ``placed`` and the stone judged
    (``context``: the rest of the :class:`CommitContext`); None if the stone is kept there,
    else the check that failed, the world restored as it was and the stone static again."""
    before = world.save_state()
    try:
        out = place(world, stone, chosen, feasible)
        if out.pose != chosen.pose:  # the replay is exact; if not, the engine changed under us
            raise RuntimeError("replaying a feasible pose did not reproduce it")
        body = world.body(stone)
        failure = first_failure(checks, CommitContext(world, body, [*placed, body], **context))
        if failure is not None:
            world.restore_state(before)
            world.set_static(body, True)
        return failure
    finally:
        world.remove_state(before)


# -- in-world checks -------------------------------------------------------------------------


@dataclass(frozen=True)
class Stand:
    """The structure stands ``seconds`` as it is: no judged stone moves more than
    ``tolerance_m`` (plus the stand's allowance)."""

    seconds: float
    tolerance_m: float
    name: str = "stand"

    def failure(self, context: CommitContext) -> str | None:
        world = context.world
        poses = {b: world.pose(b) for b in context.bodies}
        world.step(int(round(self.seconds / context.physics.timestep_s)))
        return None if world.held_still(poses, self.tolerance_m, context.allowed(0)) else self.name


@dataclass(frozen=True)
class Tilt:
    """The structure holds with its base tilted ``deg`` toward each of ``directions`` in turn
    (a lateral pull of g sin(tilt), ``seconds`` each, from the state before each): no judged
    stone moves more than ``tolerance_m`` (plus that tilt's allowance). The world is left in
    its state before (:func:`~drystack.motion.tilted`)."""

    deg: float
    seconds: float
    tolerance_m: float
    directions: tuple[tuple[int, int], ...] = FOUR_WAYS
    name: str = "tilt"

    def failure(self, context: CommitContext) -> str | None:
        world = context.world

        def held(k: int, start: dict) -> bool:
            return world.held_still(start, self.tolerance_m, context.allowed(1 + k))

        ok = tilted(
            world, context.bodies, held, self.deg, self.seconds, context.physics, self.directions
        )
        return None if ok else self.name


@dataclass(frozen=True)
class FreshStand:
    """The structure stands ``seconds`` in a fresh copy of the world built from its stones'
    state (:meth:`~drystack.physics.World.stands_rebuilt`), within ``tolerance_m`` (plus the
    stand's allowance). With a pool it is started on a worker as soon as the checks before it
    begin to pass, and its answer used where the world is still in the state it was started
    from."""

    seconds: float
    tolerance_m: float
    name: str = "fresh"

    def start(self, context: CommitContext):
        if context.pool is None:
            return None
        return context.pool.start_stand(context.world, context.bodies, self.seconds)

    def failure(self, context: CommitContext) -> str | None:
        world = context.world
        allowed = context.allowed(0)
        job = context.jobs.get(id(self))
        if job is not None and job.snapshot == world.snapshot():
            fresh = within(job.moves(), self.tolerance_m, allowed)
        else:
            fresh = world.stands_rebuilt(context.bodies, self.seconds, self.tolerance_m, allowed)
        return None if fresh else self.name


@dataclass(frozen=True)
class Drift:
    """No judged stone lies more than ``tolerance_m`` (plus the stand's allowance) from its
    pose in the plan (``context.planned()``)."""

    tolerance_m: float
    name: str = "drift"

    def failure(self, context: CommitContext) -> str | None:
        on_plan = context.world.held_still(context.planned(), self.tolerance_m, context.allowed(0))
        return None if on_plan else self.name


@dataclass(frozen=True)
class Nearby:
    """``checks`` run in a copy of the world built from its stones' state, in which only the
    new stone and the placed stones whose CoM lies within ``reach_m`` of it along the wall
    (x) move, and judge those; the copy is closed after them. The name of the one that
    failed."""

    reach_m: float
    checks: tuple[Check, ...]
    name: str = "nearby"

    def failure(self, context: CommitContext) -> str | None:
        world, body = context.world, context.body
        x = world.pose(body).p[0]
        near = [b for b, p in context.placed.items() if abs(p.com[0] - x) <= self.reach_m]
        near.append(body)
        stones = {s.id: s for s in world.stone_bodies.values()}
        with World.from_snapshot(world.snapshot(), stones, context.physics) as copy:
            copy.set_dynamic_only(frozenset(near))
            return first_failure(self.checks, replace(context, world=copy, bodies=near, jobs={}))


# -- rebuilt checks --------------------------------------------------------------------------


@dataclass(frozen=True)
class Shake:
    """The plan so far, rebuilt in a fresh world from its poses, survives
    :func:`~drystack.verify.shake` across the wall (``amplitude_m`` at ``hz`` for
    ``seconds``, no stone more than ``tolerance_m`` off): the shake test of a finished wall,
    on the wall so far."""

    amplitude_m: float
    hz: float
    seconds: float
    tolerance_m: float
    name: str = "shake"

    def holds(self, plan: Plan, physics: PhysicsConfig) -> bool:
        from drystack import verify

        report = verify.shake(
            plan,
            amplitude_m=self.amplitude_m,
            frequency_hz=self.hz,
            seconds=self.seconds,
            tolerance_m=self.tolerance_m,
            physics=physics,
        )
        return not report.failed

    def failure(self, context: CommitContext) -> str | None:
        return None if self.holds(context.plan(), context.physics) else self.name


@dataclass(frozen=True)
class PlanVerifies:
    """The plan so far stands ``seconds``, within ``tolerance_m``, rebuilt from its poses
    alone (:func:`~drystack.verify.verify`, as ``drystack verify`` rebuilds it)."""

    seconds: float
    tolerance_m: float
    name: str = "verify"

    def holds(self, plan: Plan, physics: PhysicsConfig) -> bool:
        from drystack import verify

        return verify.verify(plan, self.seconds, self.tolerance_m, physics).passed

    def failure(self, context: CommitContext) -> str | None:
        return None if self.holds(context.plan(), context.physics) else self.name


# -- each planner's checks, from its settings --------------------------------------------------


def wall_checks(config: PlannerConfig) -> list[Check]:
    """The greedy wall planner's (:class:`~drystack.planner.WallPlanner`): stand
    ``commit_seconds``; tilted ``tilt_test_deg`` toward the four horizontal directions; stand
    ``fresh_stand_s`` rebuilt; lie within ``plan_drift_m`` of the plan; survive a
    ``shake_commit_m`` shake of the plan so far (each where on; every tolerance
    ``commit_tolerance_m`` but the drift's and the shake's)."""
    tol = config.commit_tolerance_m
    checks: list[Check] = [Stand(config.commit_seconds, tol)]
    if config.tilt_test_deg > 0:
        checks.append(Tilt(config.tilt_test_deg, config.tilt_test_s, tol))
    if config.fresh_stand_s > 0:
        checks.append(FreshStand(config.fresh_stand_s, tol))
    if config.plan_drift_m is not None:
        checks.append(Drift(config.plan_drift_m))
    if config.shake_commit_m > 0:
        checks.append(
            Shake(
                config.shake_commit_m,
                config.shake_commit_hz,
                config.shake_commit_s,
                config.shake_commit_tolerance_m,
            )
        )
    return checks


def mason_checks(config: MasonConfig) -> list[Check]:
    """The mason planner's (:class:`~drystack.walls.mason.MasonPlanner`): with the stones
    within ``reach_m`` dynamic, stand ``stand_s`` and hold tilted ``tilt_deg`` toward either
    face (where on); then the plan so far survives its shake (``shake_m``)."""
    near: list[Check] = [Stand(config.stand_s, config.stand_tolerance_m)]
    if config.tilt_deg > 0:
        near.append(Tilt(config.tilt_deg, config.tilt_s, config.tilt_tolerance_m, ACROSS_FACES))
    return [
        Nearby(config.reach_m, tuple(near)),
        Shake(config.shake_m, config.shake_hz, config.shake_s, config.shake_tolerance_m),
    ]


def tower_checks(config: TowerConfig) -> list[Check]:
    """The tower planner's (:class:`~drystack.towers.TowerPlanner`): stand ``commit_seconds``
    and, where on, ``fresh_stand_s`` rebuilt (both ``unstable`` when they fail); the plan so
    far verifies for ``verify_commit_s`` (``unverified``)."""
    tol = config.commit_tolerance_m
    checks: list[Check] = [Stand(config.commit_seconds, tol, "unstable")]
    if config.fresh_stand_s > 0:
        checks.append(FreshStand(config.fresh_stand_s, tol, "unstable"))
    if config.verify_commit_s > 0:
        checks.append(PlanVerifies(config.verify_commit_s, config.verify_tolerance_m, "unverified"))
    return checks


def replan_checks(config: ReplanConfig) -> list[Check]:
    """The closed loop's re-planned placement (:mod:`drystack.execute.replan`): the observed
    structure stands ``commit_s`` with it, within ``commit_tolerance_m``."""
    return [Stand(config.commit_s, config.commit_tolerance_m)]
