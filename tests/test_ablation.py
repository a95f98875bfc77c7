"""Issue 8: the tower filter's variants, the ablation experiment and the look-ahead policy."""

from contextlib import contextmanager
from dataclasses import replace

import numpy as np
import pytest
import trimesh
from test_policies import cand

from drystack.bench.ablation import (
    AblationExperiment,
    ablation_markdown,
    paired_difference,
    variants,
)
from drystack.cli import main
from drystack.feasible import FeasibleConfig, feasible_poses
from drystack.geometry import Pose
from drystack.physics import World
from drystack.policies import LookaheadPolicy, PlacementContext, TowerFilter, tower_policy
from drystack.stones import stone_from_mesh
from drystack.targets import Tower
from drystack.towers import LookaheadConfig, TowerConfig, TowerPlanner, plan_tower

RNG = np.random.default_rng(0)
TOWER = PlacementContext("tower")


def tcand(area=0.001, dist=0.01, slope=0.0, future=None):
    c = cand(area=area)
    features = replace(c.features, distance_to_previous_m=dist, top_slope_rad=slope)
    return replace(c, features=features, future=future)


def test_the_tower_filter_applies_its_filters_in_the_order_given():
    # area mean 0.002: keeps 0, 1; their distance mean 0.02: keeps 0; slope: 0 stays
    cs = [tcand(0.003, 0.01, 0.3), tcand(0.003, 0.03, 0.0), tcand(0.0, 0.0, 0.0)]
    d = TowerFilter().choose(cs, TOWER, RNG)
    assert d.sizes == {"X_F": 3, "X_F1": 2, "X_F2": 1, "X_F3": 1} and d.index == 0
    # reversed: slope mean 0.1 keeps 1, 2; distance mean 0.015 keeps 2; area keeps 2
    d = TowerFilter(("slope", "distance", "area")).choose(cs, TOWER, RNG)
    assert d.sizes == {"X_F": 3, "X_F1": 2, "X_F2": 1, "X_F3": 1} and d.index == 2
    d = TowerFilter(("distance",)).choose(cs, TOWER, RNG)
    assert d.sizes == {"X_F": 3, "X_F1": 2}
    assert TowerFilter(()).choose(cs, TOWER, RNG).sizes == {"X_F": 3}
    with pytest.raises(ValueError):
        TowerFilter(("height",))


def test_the_lookahead_policy_takes_the_candidate_with_the_most_future_poses():
    cs = [tcand(future=3), tcand(future=None), tcand(future=7), tcand(future=-1)]
    d = LookaheadPolicy().choose(cs, TOWER, RNG)
    assert d.index == 2 and d.sizes == {"X_F": 4, "looked_ahead": 3, "stood": 2}
    # a candidate not looked at, or one the tower fell with, is never taken
    d = LookaheadPolicy().choose([tcand(future=None), tcand(future=-1)], TOWER, RNG)
    assert d.index is None
    ties = {
        LookaheadPolicy().choose([tcand(future=2)] * 3, TOWER, np.random.default_rng(s)).index
        for s in range(20)
    }
    assert ties == {0, 1, 2}
    assert isinstance(tower_policy("lookahead"), LookaheadPolicy)


def test_the_lookahead_filter_takes_the_survivor_with_the_most_future_poses():
    from drystack.policies import LookaheadTowerFilter

    # area mean 0.002: keeps 0, 1, 2 (not 3, the most future but filtered out); of those the
    # most future poses: 1 (2 was not looked at, 0 fell)
    cs = [
        tcand(0.003, future=-1),
        tcand(0.003, future=4),
        tcand(0.003, future=None),
        tcand(0.0, future=9),
    ]
    d = LookaheadTowerFilter().choose(cs, TOWER, RNG)
    assert d.index == 1
    assert d.sizes == {"X_F": 4, "X_F1": 3, "X_F2": 3, "X_F3": 3, "looked_ahead": 2, "stood": 1}
    assert LookaheadTowerFilter().choose(cs[:1] + cs[2:3], TOWER, RNG).index is None
    assert isinstance(tower_policy("broad-lookahead"), LookaheadTowerFilter)


def test_the_lookahead_filter_looks_ahead_at_the_filters_survivors_only():
    from drystack.policies import LookaheadTowerFilter

    stones = [box("a"), box("b")]
    config = replace(CONFIG, lookahead=replace(CONFIG.lookahead, candidates=50))
    policy = LookaheadTowerFilter()
    with first_stone_candidates(stones, policy, config) as (planner, _, cands):
        kept = set(policy.survivors(cands)[0].tolist())
        assert 0 < len(kept) < len(cands)
        scored = planner._look_ahead(stones[0], cands, 0)
    assert {i for i, c in enumerate(scored) if c.future is not None} == kept


def test_the_verified_lookahead_falls_back_on_the_survivors_looked_at():
    from drystack.policies import LookaheadTowerFilter, VerifiedLookaheadTowerFilter

    # the poses left after a failed commit: filtered again, the distance filter (mean 0.02)
    # keeps only 1, which was never looked at; 0 was (a survivor of the first filtering)
    cs = [tcand(0.003, 0.03, future=3), tcand(0.003, 0.01, future=None)]
    assert LookaheadTowerFilter().choose(cs, TOWER, RNG).index is None
    d = VerifiedLookaheadTowerFilter().choose(cs, TOWER, RNG)
    assert d.index == 0 and d.sizes["looked_ahead"] == 1
    assert VerifiedLookaheadTowerFilter().choose(cs[1:], TOWER, RNG).index is None
    assert isinstance(tower_policy("broad-lookahead-verified"), VerifiedLookaheadTowerFilter)


def test_the_verified_lookahead_never_scores_a_pose_that_does_not_verify():
    from drystack.policies import LookaheadTowerFilter, VerifiedLookaheadTowerFilter

    stones = [box("a"), box("b")]
    config = replace(CONFIG, verify_commit_s=1.0)
    with first_stone_candidates(stones, VerifiedLookaheadTowerFilter(), config) as (
        planner,
        world,
        cands,
    ):
        # the same pose 5 cm up falls when rebuilt from the plan
        pose = cands[0].pose.pose
        up = Pose((*pose.position[:2], pose.position[2] + 0.05), pose.quat_xyzw)
        floating = replace(cands[0], pose=replace(cands[0].pose, pose=up))
        assert planner._verifies(stones[0], cands[0], 0)
        assert not planner._verifies(stones[0], floating, 0)

        def future(verifies):
            planner._verifies = lambda *_: verifies
            by_id = {s.id: s for s in stones}
            with World.from_snapshot(world.snapshot(), by_id, config.physics) as copy:
                return planner._future(copy, stones[0], cands[0], [], config.feasible, 0, 0)

        # a pose that stands in the copy but would not verify scores -1; no probes: 0 poses
        assert (future(False), future(True)) == (-1, 0)
        del planner._verifies
        planner.rng = np.random.default_rng(7)
        verified = planner._look_ahead(stones[0], cands, 0)
        planner.policy, planner.rng = LookaheadTowerFilter(), np.random.default_rng(7)
        plain = planner._look_ahead(stones[0], cands, 0)
    # on bare ground every survivor verifies: the same scores as without the check
    futures = [c.future for c in verified]
    assert any(f is not None and f >= 0 for f in futures)
    assert futures == [c.future for c in plain]


@contextmanager
def first_stone_candidates(stones, policy, config):
    """(planner, world, candidates): a tower planner on bare ground in an open world, and the
    candidates of its first stone's feasible poses."""
    planner = TowerPlanner(stones, Tower(footprint_m=0.0), policy, config, seed=1)
    with World(config.physics) as world:
        planner.world, planner.placed, planner.remaining = world, [], list(stones)
        for s in stones:
            world.body(s)
        region = planner.tower.region(None)
        run = feasible_poses(world, stones[0], region, config.feasible, np.random.default_rng(0))
        yield (
            planner,
            world,
            [c for c in (planner._candidate(stones[0], fp, None) for fp in run.poses) if c],
        )


def box(sid, size=(0.08, 0.06, 0.02)):
    return stone_from_mesh(trimesh.creation.box(size), sid)


def pyramid(sid):
    # a square pyramid 8 cm wide, 3 cm high: thinnest upright, it lies on its base, apex up
    mesh = trimesh.creation.cone(radius=0.05, height=0.03, sections=4)
    return stone_from_mesh(mesh, sid)


CONFIG = TowerConfig(
    feasible=FeasibleConfig(sampler="flat", orientations_per_position=2, flat_tilt_deg=0.0),
    lookahead=LookaheadConfig(candidates=2, probe_stones=1, orientations_per_position=2),
)


@pytest.mark.parametrize("base, expect_future", [(box, True), (pyramid, False)])
def test_a_box_offers_the_next_stone_poses_and_a_pyramid_none(base, expect_future):
    stones = [base("a"), box("b")]
    with first_stone_candidates(stones, LookaheadPolicy(), CONFIG) as (planner, world, cands):
        assert cands
        before = world.snapshot()
        scored = planner._look_ahead(stones[0], cands, 0)
        assert world.snapshot() == before  # looked ahead in copies: the world is untouched
    futures = [c.future for c in scored if c.future is not None]
    assert futures and len(futures) <= 2
    assert (min(futures) > 0) if expect_future else (max(futures) == 0)


def test_a_lookahead_tower_is_the_same_for_the_same_seed():
    stones = [box(f"b{i}") for i in range(3)]
    kw = dict(tower=Tower(footprint_m=0.0, max_stones=2), policy=LookaheadPolicy(), config=CONFIG)
    a, b = (plan_tower(stones, seed=4, **kw) for _ in range(2))
    assert len(a.steps) == 2
    assert [(s.stone, s.pose) for s in a.steps] == [(s.stone, s.pose) for s in b.steps]
    assert all("looked_ahead" in s.filter_sizes for s in a.steps)


# -- the ablation ---------------------------------------------------------------------------


def test_every_variant_plans_the_same_towers_and_changes_only_its_part():
    stones = (box("a"), box("b"))
    exp = AblationExperiment(stones, seed=2, config=TowerConfig())
    table = variants(TowerConfig())
    assert list(table)[0] == "paper" and "support-geometric" in table and "no-filter" in table
    assert "random-order" not in table and "no-verify-commit" not in table
    jobs = {v: exp.job(v, 3) for v in table}
    assert len({j.seed for j in jobs.values()}) == 1  # tower 3 of every variant: one seed
    assert exp.job("paper", 4).seed != jobs["paper"].seed
    assert jobs["no-area"].filters == ("distance", "slope")
    assert jobs["reversed"].filters == ("slope", "distance", "area")
    assert jobs["support-geometric"].config.support.method == "geometric"
    assert jobs["paper"].config.support.method == "contacts"
    assert exp.settings()["ablation"] is True
    with pytest.raises(ValueError):
        exp.job("no-height", 0)


def rows(method, heights):
    return [
        {"method": method, "tower": i, "stones": h, "stop_reason": "x"}
        for i, h in enumerate(heights)
    ]


def test_the_paired_difference_is_taken_tower_by_tower():
    r = rows("paper", [3, 4, 5, 6]) + rows("no-area", [2, 3, 5, 5])
    n, d, h = paired_difference(r, "no-area", "paper")
    assert n == 4 and d == pytest.approx(-0.75)
    # differences -1, -1, 0, -1: s.d. 0.5, t(0.975, 3) = 3.182
    assert h == pytest.approx(3.182446 * 0.5 / 2, rel=1e-5)
    md = ablation_markdown(r, variants(TowerConfig()))
    assert "| paper | area, distance, slope | contacts | as the experiment | 4 | 4.50 |" in md
    assert "| no-area | distance, slope | contacts | as the experiment | 4 | 3.75 |" in md
    assert "-0.75" in md


def test_with_the_broad_filter_planner_the_ablation_also_drops_its_planner_parts():
    from drystack.towers import method_config

    config = method_config("broad-filter", TowerConfig())
    exp = AblationExperiment((box("a"),), seed=2, config=config)
    table = variants(config)
    assert "random-order" in table and "no-verify-commit" in table
    assert exp.job("random-order", 0).config == replace(config, stone_order="random")
    assert exp.job("no-verify-commit", 0).config == replace(config, verify_commit_s=0.0)
    assert exp.job("paper", 0).config == config


def test_the_ablation_command_writes_its_table_and_refuses_unknown_variants(
    tmp_path, capsys, monkeypatch
):
    import drystack.bench.ablation as ablation_module

    written = []
    write = ablation_module.write_ablation_reports

    def recording(rows, *a, **k):
        written.append(sorted(r["method"] for r in rows))
        return write(rows, *a, **k)

    monkeypatch.setattr(ablation_module, "write_ablation_reports", recording)
    out = tmp_path / "ab"
    args = [
        "bench",
        "ablation",
        "--generate",
        "shale:4",
        "--towers",
        "1",
        "--max-stones",
        "1",
        "--orientations",
        "2",
        "--max-trials",
        "1",
        "--variants",
        "paper,no-slope",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    # the reports are rewritten after each tower (a killed run leaves them current), then at the end
    assert written[0] in (["paper"], ["no-slope"]) and written[1:] == [["no-slope", "paper"]] * 2
    md = (out / "ablation.md").read_text()
    assert "| paper |" in md and "| no-slope |" in md and (out / "ablation.png").stat().st_size
    assert main([*args[:-4], "--variants", "no-height", "--out", str(out)]) == 2
    assert "unknown variant 'no-height'" in capsys.readouterr().err


class Refuse(TowerFilter):
    def choose(self, candidates, context, rng):
        d = super().choose(candidates, context, rng)
        return replace(d, index=None)


def test_broad_first_tries_the_stones_of_the_largest_footprint_first():
    sizes = [(0.05, 0.04, 0.02), (0.09, 0.07, 0.02), (0.06, 0.05, 0.02), (0.08, 0.06, 0.02)]
    stones = [box(f"b{i}", s) for i, s in enumerate(sizes)]
    config = replace(CONFIG, max_trials=3, stone_order="broad-first")
    plan = plan_tower(stones, Tower(footprint_m=0.0), Refuse(), config, seed=0)
    trials = plan.metrics["placements"][0]["trials"]
    assert [t["stone"] for t in trials] == ["b1", "b3", "b2"]
    assert plan.metrics["stop_reason"] == "no_feasible_pose"
    random_order = plan_tower(
        stones, Tower(footprint_m=0.0), Refuse(), replace(config, stone_order="random"), seed=0
    )
    drawn = [stones[i].id for i in np.random.default_rng(0).permutation(4)][:3]
    assert [t["stone"] for t in random_order.metrics["placements"][0]["trials"]] == drawn
    assert (
        config.to_json()["stone_order"] == "broad-first" and "stone_order" not in CONFIG.to_json()
    )


def test_with_the_verify_commit_a_stone_stays_only_if_the_plan_so_far_verifies(monkeypatch):
    import drystack.verify as verify_module

    stones = [box(f"b{i}") for i in range(3)]
    tower = Tower(footprint_m=0.0, max_stones=2)
    base = replace(CONFIG, max_trials=2)
    plain = plan_tower(stones, tower, TowerFilter(), base, seed=1)
    checked = plan_tower(stones, tower, TowerFilter(), replace(base, verify_commit_s=1.0), seed=1)
    assert len(plain.steps) == 2
    # boxes on boxes verify: the check keeps the same stones at the same poses
    assert [(s.stone, s.pose) for s in checked.steps] == [(s.stone, s.pose) for s in plain.steps]
    seen = []
    real = verify_module.verify

    def fails(plan, seconds, tolerance_m, physics):
        seen.append((len(plan.steps), seconds))
        report = real(plan, seconds, tolerance_m, physics)
        return replace(report, tolerance_m=-1.0)  # nothing is within a negative tolerance

    monkeypatch.setattr(verify_module, "verify", fails)
    refused = plan_tower(stones, tower, TowerFilter(), replace(base, verify_commit_s=1.0), seed=1)
    assert not refused.steps and refused.metrics["stop_reason"] == "unverified"
    assert (
        refused.metrics["unverified_commits"] == len(seen)
        and not refused.metrics["unstable_commits"]
    )
    assert seen and all(n == 1 and s == 1.0 for n, s in seen)


def test_the_broad_filter_method_is_the_paper_filter_with_its_planner_settings():
    from drystack.bench.towers import Experiment
    from drystack.towers import method_config

    policy = tower_policy("broad-filter")
    assert isinstance(policy, TowerFilter) and policy.name == "broad-filter"
    assert policy.filters == ("area", "distance", "slope")
    config = method_config("broad-filter", TowerConfig())
    assert config.stone_order == "broad-first" and config.verify_commit_s == 5.0
    assert method_config("random", TowerConfig()) == TowerConfig()
    exp = Experiment((box("a"),), seed=1)
    assert exp.job("broad-filter", 0).config == config
    assert exp.job("proposed", 0).config == TowerConfig()
    with pytest.raises(ValueError):
        TowerConfig(stone_order="tallest-first")


def test_a_stone_that_leaves_the_next_ones_nothing_is_tried_after_the_others(monkeypatch):
    # the first stone tried offers the probes nothing, the second something: the second is
    # placed; where no other stone has a pose, the first is placed after all
    stones = [box(f"b{i}") for i in range(3)]
    tower = Tower(footprint_m=0.0, max_stones=1)
    config = replace(CONFIG, max_trials=2)
    first = [stones[i].id for i in np.random.default_rng(5).permutation(3)][0]
    real = TowerPlanner._future

    def future(self, copy, stone, *args):
        return 0 if stone.id == first else real(self, copy, stone, *args)

    monkeypatch.setattr(TowerPlanner, "_future", future)
    plan = plan_tower(stones, tower, LookaheadPolicy(), config, seed=5)
    trials = plan.metrics["placements"][0]["trials"]
    assert [t["stone"] for t in trials][0] == first and trials[0].get("deferred")
    assert plan.steps[0].stone != first and plan.steps[0].trial == 2
    # the tower falls with every pose of the second stone (-1): the first is placed after all
    monkeypatch.setattr(
        TowerPlanner, "_future", lambda self, copy, stone, *a: 0 if stone.id == first else -1
    )
    plan = plan_tower(stones, tower, LookaheadPolicy(), config, seed=5)
    assert plan.steps[0].stone == first and plan.steps[0].trial == 1


def test_the_lean_of_a_tower_is_how_far_the_stones_above_a_bed_sit_off_its_centre():
    from drystack.towers import tower_lean

    # a centred stack does not lean
    assert tower_lean([[0, 0, 0.01], [0, 0, 0.03]], [1, 1], [[0, 0, 0], [0, 0, 0.02]]) == 0.0
    # equal stones, the top one 1 cm off in x on a bed centred 5 mm off: the pair's CoM is
    # 5 mm from the base's bed centre, the top stone 5 mm from its own
    lean = tower_lean([[0, 0, 0.01], [0.01, 0, 0.03]], [1, 1], [[0, 0, 0], [0.005, 0, 0.02]])
    assert lean == pytest.approx(0.005)
    # a heavy top stone pulls the pair's CoM over: 3 kg at 1 cm, 1 kg at 0 -> 7.5 mm
    lean = tower_lean([[0, 0, 0.01], [0.01, 0, 0.03]], [1, 3], [[0, 0, 0], [0.01, 0, 0.02]])
    assert lean == pytest.approx(0.0075)


def test_broad_lean_ranks_on_the_towers_lean_in_place_of_the_distance(monkeypatch):
    import drystack.towers as towers_module
    from drystack.policies import LEAN_FILTERS

    policy = tower_policy("broad-lean")
    assert policy.filters == LEAN_FILTERS and policy.name == "broad-lean"
    # equal areas and slopes: the lean filter keeps those at or below the mean lean
    cs = [replace(tcand(), lean_m=v) for v in (0.001, 0.02, 0.002, 0.03)]
    d = policy.choose(cs, TOWER, RNG)
    assert d.sizes["X_F2"] == 2 and d.index in (0, 2)
    # the planner measures the lean of every candidate for it, and for no other method
    calls = []
    real = towers_module.tower_lean
    monkeypatch.setattr(towers_module, "tower_lean", lambda *a: calls.append(a) or real(*a))
    stones = [box(f"b{i}") for i in range(3)]
    tower = Tower(footprint_m=0.0, max_stones=2)
    plan = plan_tower(stones, tower, policy, CONFIG, seed=1)
    assert len(plan.steps) == 2  # boxes stack with it
    in_target = sum(t["in_target"] for p in plan.metrics["placements"] for t in p["trials"])
    assert len(calls) == in_target > 0 and len(calls[-1][0]) == 2  # the second stone: 2 in all
    calls.clear()
    plan_tower(stones, tower, tower_policy("broad-filter"), CONFIG, seed=1)
    assert not calls


def test_broad_robust_takes_the_filtered_pose_whose_tower_moves_least_in_a_shake(monkeypatch):
    from drystack.policies import RobustTowerFilter

    policy = tower_policy("broad-robust")
    assert isinstance(policy, RobustTowerFilter) and policy.filters == ("area", "distance", "slope")
    cs = [replace(tcand(), shake_m=v) for v in (0.004, None, 0.001, 0.003)]
    d = policy.choose(cs, TOWER, RNG)
    assert d.index == 2 and d.sizes["shaken"] == 3
    # none measured: drawn at random from the filtered set
    assert policy.choose([tcand(), tcand()], TOWER, RNG).index in (0, 1)
    # in the planner: the survivors (at most policy.candidates) are shaken, the least moved wins
    import drystack.verify as verify_module

    real = verify_module.shake
    seen = []

    def shake(plan, *a):
        report = real(plan, *a)
        x = plan.steps[-1].pose.position[0]
        seen.append(x)
        return replace(report, max_displacement_m=abs(x - 0.004))  # the least: nearest x = 4 mm

    monkeypatch.setattr(verify_module, "shake", shake)
    stones = [box(f"b{i}") for i in range(3)]
    tower = Tower(footprint_m=0.02, max_stones=2)
    plan = plan_tower(stones, tower, policy, replace(CONFIG, max_trials=1), seed=3)
    first = plan.metrics["placements"][0]["trials"][0]["sizes"]
    assert 1 <= first["shaken"] <= min(policy.candidates, first["X_F3"])
    shaken = seen[: 2 * first["shaken"]]  # along and across each
    x = plan.steps[0].pose.position[0]
    assert len(set(np.round(shaken, 4))) > 1  # a real choice
    assert x in shaken and abs(x - 0.004) == min(abs(v - 0.004) for v in shaken)


def test_broad_area_takes_the_filtered_pose_on_the_broadest_support():
    from drystack.policies import AreaTowerFilter
    from drystack.towers import METHOD_PLANNER

    policy = tower_policy("broad-area")
    assert isinstance(policy, AreaTowerFilter) and policy.filters == ("area", "distance", "slope")
    assert METHOD_PLANNER["broad-area"] == METHOD_PLANNER["broad-filter"]
    # the area filter (mean 0.002875) keeps 1, 2, 3; the distance filter (mean 0.02) keeps 1, 3;
    # of those the broadest support is 3's, though 2's area is the largest of all
    cs = [tcand(0.001, 0.01), tcand(0.003, 0.01), tcand(0.004, 0.04), tcand(0.0035, 0.01)]
    for seed in range(5):
        d = policy.choose(cs, TOWER, np.random.default_rng(seed))
        assert d.index == 3 and d.sizes == {"X_F": 4, "X_F1": 3, "X_F2": 2, "X_F3": 2}
    # ties are broken at random among the broadest
    tied = [tcand(0.003), tcand(0.001), tcand(0.003)]
    picks = {policy.choose(tied, TOWER, np.random.default_rng(s)).index for s in range(20)}
    assert picks == {0, 2}
    assert policy.choose([], TOWER, RNG).index is None
