"""The commit module: its checks, the order they run in, each planner's list from its settings,
and checks a test gives a planner in place of its own."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np
import pytest
import trimesh

from drystack.commit import (
    ACROSS_FACES,
    CommitContext,
    Drift,
    FreshStand,
    Nearby,
    PlanVerifies,
    Shake,
    Stand,
    Tilt,
    first_failure,
    mason_checks,
    replan_checks,
    tower_checks,
    wall_checks,
)
from drystack.feasible import FeasibleConfig
from drystack.geometry import Pose
from drystack.motion import FOUR_WAYS
from drystack.physics import PhysicsConfig, World
from drystack.stones import stone_from_mesh


@dataclass(frozen=True)
class Spy:
    """A check that records what it saw and fails when told to."""

    name: str
    fails: bool = False
    seen: list = field(default_factory=list, compare=False, hash=False)

    def failure(self, context: CommitContext) -> str | None:
        self.seen.append((context.body, list(context.bodies)))
        return self.name if self.fails else None


@dataclass(frozen=True)
class Starting(Spy):
    """A :class:`Spy` that may start beside the checks before it."""

    started: list = field(default_factory=list, compare=False, hash=False)

    def start(self, context: CommitContext):
        self.started.append(len(self.started))
        return "job"


def box(name: str, size=(0.08, 0.06, 0.04)):
    return stone_from_mesh(trimesh.creation.box(size), name)


def test_the_checks_run_in_order_and_stop_at_the_first_that_fails():
    a, b, c = Spy("a"), Spy("b", fails=True), Spy("c")
    context = CommitContext(world=None, body=7, bodies=[3, 7], physics=PhysicsConfig())
    assert first_failure([a, b, c], context) == "b"
    assert a.seen == b.seen == [(7, [3, 7])] and not c.seen
    assert first_failure([], context) is None
    assert first_failure([a, c], context) is None and len(c.seen) == 1
    # a check that can start beside the others starts once, after the first check held
    late = Starting("late")
    context = CommitContext(world=None, body=7, bodies=[7], physics=PhysicsConfig())
    assert first_failure([Spy("first"), Spy("second"), late], context) is None
    assert late.started == [0] and context.jobs[id(late)] == "job"
    late = Starting("late")
    assert first_failure([Spy("first", fails=True), late], context) == "first"
    assert not late.started and not late.seen


def test_each_planner_builds_its_checks_from_its_settings():
    from drystack.execute.config import ReplanConfig
    from drystack.planner_config import PlannerConfig
    from drystack.towers import TowerConfig
    from drystack.walls.mason import MasonConfig

    greedy = PlannerConfig()
    assert wall_checks(greedy) == [
        Stand(2.0, 0.003),
        Tilt(3.0, 0.5, 0.003, FOUR_WAYS),
        FreshStand(2.0, 0.003),
        Drift(0.003),
    ]
    bare = replace(greedy, tilt_test_deg=0.0, fresh_stand_s=0.0, plan_drift_m=None)
    assert [c.name for c in wall_checks(bare)] == ["stand"]
    shaken = wall_checks(replace(greedy, shake_commit_m=0.002))
    assert shaken[-1] == Shake(0.002, 2.0, 5.0, 0.01)
    assert mason_checks(MasonConfig()) == [
        Nearby(0.15, (Stand(1.5, 0.003), Tilt(1.5, 0.5, 0.003, ACROSS_FACES))),
        Shake(0.002, 2.0, 5.0, 0.005),
    ]
    assert mason_checks(MasonConfig(tilt_deg=0.0))[0].checks == (Stand(1.5, 0.003),)
    assert tower_checks(TowerConfig()) == [Stand(2.0, 0.003, "unstable")]
    checked = tower_checks(TowerConfig(fresh_stand_s=1.5, verify_commit_s=5.0))
    assert checked[1:] == [
        FreshStand(1.5, 0.003, "unstable"),
        PlanVerifies(5.0, 0.01, "unverified"),
    ]
    assert replan_checks(ReplanConfig()) == [Stand(1.0, 0.003)]
    # the checks are built from the settings, not recorded: the settings' record is as it was
    assert "checks" not in greedy.to_json() and "checks" not in TowerConfig().to_json()


def test_a_resting_box_stands_and_holds_a_mild_tilt_not_a_steep_one():
    with World() as w:
        b = w.add_stone(box("box"), Pose((0, 0, 0.02)))
        w.step(240)
        context = CommitContext(w, b, [b], w.config)
        assert Stand(0.5, 0.001).failure(context) is None
        before = w.snapshot()
        assert Tilt(3.0, 0.5, 0.001).failure(context) is None
        assert Tilt(3.0, 0.5, 0.001, ACROSS_FACES).failure(context) is None
        assert Tilt(60.0, 0.5, 0.001).failure(context) == "tilt"  # it slides off
        assert w.snapshot() == before  # each tilt leaves the world as it was
        assert FreshStand(0.5, 0.001).failure(context) is None
        # on its planned pose; 1 cm along x it is not
        planned = {b: w.pose(b)}
        assert Drift(0.001).failure(replace(context, planned=lambda: planned)) is None
        off = {b: Pose.from_arrays(w.pose(b).p + [0.01, 0.0, 0.0], w.pose(b).quat_xyzw)}
        assert Drift(0.001).failure(replace(context, planned=lambda: off)) == "drift"
        # an allowance as large as the step lets it through
        allowed = replace(context, planned=lambda: off, allowance=lambda k: {b: 0.011})
        assert Drift(0.001).failure(allowed) is None
        # one in the air falls: the stand fails, under the name it was given
        high = w.add_stone(box("high"), Pose((0.3, 0, 0.2)))
        assert Stand(0.5, 0.001, "unstable").failure(CommitContext(w, high, [b, high], w.config))


def test_only_the_stones_near_the_new_one_move_in_the_nearby_checks():
    from drystack.targets import PlacedStone

    with World() as w:
        near = w.add_stone(box("near"), Pose((0.0, 0, 0.02)))
        far = w.add_stone(box("far"), Pose((0.5, 0, 0.2)))  # in the air: it would fall
        new = w.add_stone(box("new"), Pose((0.1, 0, 0.02)))
        placed = {b: PlacedStone.at(b, w.stone_of(b), w.pose(b), 0, "middle") for b in (near, far)}
        before = w.snapshot()
        context = CommitContext(w, new, [near, far, new], w.config, placed=placed)
        spy = Spy("spy")
        assert Nearby(0.15, (spy, Stand(0.5, 0.001))).failure(context) is None
        assert spy.seen == [(new, [near, new])]  # the far one is not judged, and stays put
        assert Nearby(1.0, (Stand(0.5, 0.001),)).failure(context) == "stand"
        assert w.snapshot() == before  # run in copies


def test_an_injected_check_that_refuses_keeps_every_stone_out_of_a_wall(shale_stones):
    from drystack.planner import PlannerConfig, plan_wall
    from drystack.targets import Wall

    config = PlannerConfig(
        feasible=FeasibleConfig(sampler="flat", orientations_per_position=3),
        max_trials=1,
        max_commits=2,
    )
    wall = Wall(length_m=0.2, thickness_m=0.07, courses=1)
    refuse = Spy("refused", fails=True)
    plan = plan_wall(shale_stones, wall, config=config, seed=4, checks=[refuse])
    trials = [t for r in plan.metrics["placements"] for t in r["trials"]]
    assert not plan.steps and refuse.seen
    assert sum(t["failed_checks"].get("refused", 0) for t in trials) == len(refuse.seen)
    # nothing was kept: each commit judged only the stone being placed
    assert all(bodies == [body] for body, bodies in refuse.seen)
    # a check that holds, after the planner's own, sees each kept stone with those before it
    spy = Spy("spy")
    kept = plan_wall(shale_stones, wall, config=config, seed=4, checks=[*wall_checks(config), spy])
    assert kept.steps and len(spy.seen) == len(kept.steps)
    assert [len(bodies) for _, bodies in spy.seen] == list(range(1, len(kept.steps) + 1))
    plain = plan_wall(shale_stones, wall, config=config, seed=4)
    assert [s.to_json() for s in kept.steps] == [s.to_json() for s in plain.steps]


def test_an_injected_check_that_refuses_stops_a_tower(shale_stones):
    from drystack.policies import tower_policy
    from drystack.targets import Tower
    from drystack.towers import TowerConfig, plan_tower

    config = TowerConfig(
        feasible=FeasibleConfig(sampler="flat", orientations_per_position=2), max_trials=2
    )
    refuse = Spy("unverified", fails=True)
    plan = plan_tower(
        shale_stones, Tower(max_stones=2), tower_policy("proposed"), config, 2, checks=[refuse]
    )
    assert not plan.steps and plan.metrics["stop_reason"] == "unverified"
    assert plan.metrics["unverified_commits"] == len(refuse.seen) > 0


def test_an_injected_check_that_refuses_keeps_every_stone_out_of_a_mason_wall():
    from drystack.targets import Wall
    from drystack.walls.mason import MasonConfig, plan_mason_wall

    stones = [box(f"b{i}", (0.06 + 0.004 * i, 0.05, 0.03)) for i in range(4)]
    refuse = Spy("refused", fails=True)
    config = MasonConfig(choices=2, course_retries=0)
    wall = Wall(length_m=0.2, courses=1)
    plan = plan_mason_wall(stones, wall, config, seed=1, checks=[refuse])
    assert not plan.steps and refuse.seen
    assert plan.metrics["failed_checks"] == {"refused": len(refuse.seen)}
    assert all(bodies == [body] for body, bodies in refuse.seen)


def test_an_injected_check_decides_a_re_planned_placement():
    from drystack.execute.config import ReplanConfig
    from drystack.execute.replan import _Replanner
    from drystack.plan import Plan, Step

    stones = {f"s{i}": box(f"s{i}", (0.1, 0.06, 0.02)) for i in range(2)}
    steps = [
        Step(f"s{i}", Pose((0.0, 0.0, 0.01 + 0.02 * i)), course=i, role="tower") for i in (0, 1)
    ]
    plan = Plan(target={"type": "tower"}, stones=stones, steps=steps, seed=0)
    config = ReplanConfig(keep_planned=False)
    observed = [(steps[0], steps[0].pose)]
    refuse = Spy("refused", fails=True)
    replanner = _Replanner(plan, config, PhysicsConfig(), checks=[refuse])
    pose, tried = replanner.replan(steps[1], observed, np.random.default_rng(0))
    # refused at every pose tried, over the search and its widening
    assert pose is None and tried > 0 and 0 < len(refuse.seen) <= 2 * config.max_commits
    assert all(len(bodies) == 2 and bodies[-1] == body for body, bodies in refuse.seen)
    holds = Spy("holds")
    pose, _ = _Replanner(plan, config, PhysicsConfig(), checks=[holds]).replan(
        steps[1], observed, np.random.default_rng(0)
    )
    assert pose is not None and len(holds.seen) == 1
    assert pose.position[2] == pytest.approx(0.03, abs=0.003)
