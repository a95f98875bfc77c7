"""Towers: the target's acceptance rule, the planner end to end on short towers, the local pose
search, and the experiment's files: towers.csv, resume after an interruption, the same rows from
one process or two, Table 1 and Fig. 5."""

import json
from dataclasses import asdict, replace

import numpy as np
import pytest
from PIL import Image

from drystack.bench.executor import Executor
from drystack.bench.towers import (
    CSV_FIELDS,
    Experiment,
    check_run_folder,
    fig5_png,
    read_rows,
    run_experiment,
    run_jobs,
    summarise,
    table1_markdown,
    tower_seed,
    write_rows,
)
from drystack.errors import DrystackError
from drystack.feasible import FeasibleConfig, FeasiblePose
from drystack.geometry import Pose
from drystack.policies import CostWeights, tower_policy
from drystack.targets import PlacedStone, Tower
from drystack.towers import TowerConfig, plan_tower, verified_height

TOWER = Tower(max_stones=2)
CONFIG = TowerConfig(
    feasible=FeasibleConfig(sampler="flat", orientations_per_position=2), max_trials=2
)


def fake_pose(z=0.05, touching=()):
    p = Pose.from_arrays([0, 0, z], [0, 0, 0, 1])
    return FeasiblePose("s", 0, p, p, (), frozenset(touching), 0, 0.0, 0.0)


def test_tower_admits_stones_on_the_top_stone_and_not_on_the_ground():
    ground, top_body = 0, 5
    top = PlacedStone(top_body, "a", 0, "tower", (0.0, 0.0, 0.02), (-0.04, 0.04))
    t = Tower()
    assert t.admits(fake_pose(0.02, {ground}), None, ground)  # the first stone: on the ground
    assert not t.admits(fake_pose(0.02, set()), None, ground)
    assert t.admits(fake_pose(0.05, {top_body}), top, ground)
    assert not t.admits(fake_pose(0.05, {top_body, ground}), top, ground)  # leans on the ground
    assert not t.admits(fake_pose(0.05, {7}), top, ground)  # on another stone
    assert not t.admits(fake_pose(0.01, {top_body}), top, ground)  # beside it, below its CoM
    r = t.region((0.01, -0.02))
    assert np.allclose(r.centre, [0.01, -0.02]) and r.x_max - r.x_min == pytest.approx(0.02)
    assert np.allclose(t.region().centre, [0, 0])
    with pytest.raises(ValueError):
        Tower(max_stones=0)


@pytest.fixture(scope="module")
def short_tower(shale_stones):
    return plan_tower(shale_stones, TOWER, tower_policy("proposed"), CONFIG, seed=2)


def test_each_stone_stands_on_the_previous_one(short_tower):
    plan = short_tower
    assert len(plan.steps) == 2 and plan.metrics["stop_reason"] == "max_stones"
    first, second = plan.steps
    assert first.features["touches_ground"] and not second.features["touches_ground"]
    assert second.pose.position[2] > first.pose.position[2]
    assert np.linalg.norm(np.subtract(second.pose.position, first.pose.position)[:2]) < 0.04
    assert [s.course for s in plan.steps] == [0, 1] and {s.role for s in plan.steps} == {"tower"}
    assert list(second.filter_sizes) == ["X_F", "X_F1", "X_F2", "X_F3"]
    assert verified_height(plan, seconds=2.0) == 2


def test_with_the_fresh_check_a_commit_needs_the_tower_to_stand_rebuilt(shale_stones, monkeypatch):
    from dataclasses import replace

    from drystack.physics import World

    calls = []

    def falls(self, bodies, seconds, tolerance_m, allowance=None):
        calls.append((len(bodies), seconds, allowance))
        return False

    monkeypatch.setattr(World, "stands_rebuilt", falls)
    plan_tower(shale_stones, TOWER, tower_policy("proposed"), CONFIG, seed=2)
    assert not calls  # off by default
    config = replace(CONFIG, fresh_stand_s=1.5)
    plan = plan_tower(shale_stones, TOWER, tower_policy("proposed"), config, seed=2)
    assert not plan.steps and calls and all(c == (1, 1.5, None) for c in calls)


def test_the_same_seed_gives_the_same_tower(short_tower, shale_stones):
    again = plan_tower(shale_stones, TOWER, tower_policy("proposed"), CONFIG, seed=2)
    assert [(s.stone, s.pose) for s in again.steps] == [
        (s.stone, s.pose) for s in short_tower.steps
    ]


def _cost_of(policy, step) -> float:
    """The policy's cost of a placed step, from the features its plan records."""
    from drystack.features import Features

    f = {k: tuple(v) if isinstance(v, list) else v for k, v in step.features.items()}
    return policy.cost(Features(**f))


def test_weighted_cost_runs_the_local_search_and_never_ends_worse(shale_stones):
    policy = tower_policy("weighted")
    plan = plan_tower(shale_stones, TOWER, policy, CONFIG, seed=5)
    placing = [  # the search of the trial that placed each stone
        next(t["local_search"] for t in r["trials"] if t["stone"] == r["placed"])
        for r in plan.metrics["placements"]
    ]
    searches = [  # every trial whose candidates gave the policy a choice
        t["local_search"]
        for r in plan.metrics["placements"]
        for t in r["trials"]
        if "local_search" in t
    ]
    assert len(plan.steps) == len(placing) == 2 and len(searches) >= 2
    assert plan.metrics["local_search_drops"] == sum(s["evaluations"] for s in searches) > 0
    # never worse than the candidate it started from, and better where it says so
    for s in searches:
        assert s["cost_after"] <= s["cost_before"]
        assert s["improved"] == (s["cost_after"] < s["cost_before"])
    assert plan.metrics["local_search_improved"] == sum(s["improved"] for s in searches) >= 1
    # what was placed is what the search found: its cost is the recorded one
    for step, s in zip(plan.steps, placing):
        assert _cost_of(policy, step) == pytest.approx(s["cost_after"], rel=1e-12)
    # the search starts from the policy's own choice: without it, the first stone is placed
    # at the cost the search started from, and with it at a lower one (the same draws up to
    # then: the search uses no random numbers)
    bare = plan_tower(
        shale_stones, TOWER, tower_policy("weighted", local_search=False), CONFIG, seed=5
    )
    assert bare.metrics["local_search_drops"] == 0 and bare.steps[0].stone == plan.steps[0].stone
    assert _cost_of(policy, bare.steps[0]) == pytest.approx(placing[0]["cost_before"], rel=1e-12)
    assert placing[0]["improved"] and _cost_of(policy, plan.steps[0]) < _cost_of(
        policy, bare.steps[0]
    )


# -- the experiment -------------------------------------------------------------------------------


def tiny(stones, **kw):
    return Experiment(tuple(stones[:5]), seed=3, tower=TOWER, config=CONFIG, **kw)


def test_tower_seeds_depend_on_seed_method_and_index_only():
    a = tower_seed(1, "area", 4)
    assert a == tower_seed(1, "area", 4)
    assert (
        len({a, tower_seed(2, "area", 4), tower_seed(1, "random", 4), tower_seed(1, "area", 5)})
        == 4
    )
    assert tower_seed(1, "weighted", 0, "tuning") != tower_seed(1, "weighted", 0)


def test_an_interrupted_run_resumes_without_losing_or_repeating_towers(shale_stones, tmp_path):
    exp = tiny(shale_stones)
    methods = ["random", "distance"]
    seen = []

    def stop_after_two(done, total, row):
        if row is not None:
            seen.append((row["method"], row["tower"]))
            if len(seen) == 2:
                raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_experiment(exp, methods, 2, tmp_path, progress=stop_after_two)
    kept = read_rows(tmp_path / "towers.csv")
    assert [(r["method"], r["tower"]) for r in kept] == [("random", 0), ("distance", 0)]

    resumed = []
    rows = run_experiment(
        exp, methods, 2, tmp_path, progress=lambda d, t, r: r and resumed.append(r["tower"])
    )
    assert resumed == [1, 1]  # only the missing towers ran
    assert sorted((r["method"], r["tower"]) for r in rows) == [
        ("distance", 0),
        ("distance", 1),
        ("random", 0),
        ("random", 1),
    ]
    # a finished tower is the same whether it ran before or after the interruption
    fresh = run_jobs([exp.job("random", 0), exp.job("distance", 1)])
    by = {(r["method"], r["tower"]): r for r in rows}
    for r in fresh:
        assert {k: v for k, v in r.items() if k != "seconds"} == {
            k: v for k, v in by[(r["method"], r["tower"])].items() if k != "seconds"
        }
    # the folder belongs to one experiment
    with pytest.raises(DrystackError, match="other settings"):
        check_run_folder(tmp_path, replace(exp, seed=4))
    # a record of every field (before format 2), made before a setting was added, ran with its
    # default: the same settings
    run = tmp_path / "run.json"
    recorded = json.loads(run.read_text())
    recorded["planner"] = json.loads(json.dumps(asdict(exp.config)))
    del recorded["planner"]["feasible"]["release_heights"]
    run.write_text(json.dumps(recorded))
    check_run_folder(tmp_path, exp)
    hulls = replace(exp.config.feasible, release_heights="hulls")
    with pytest.raises(DrystackError, match="planner differ"):
        check_run_folder(tmp_path, replace(exp, config=replace(exp.config, feasible=hulls)))


@pytest.mark.slow
def test_two_workers_give_the_rows_of_one(shale_stones):
    exp = tiny(shale_stones)
    jobs = [exp.job(m, i) for m in ("random", "proposed") for i in range(2)]
    strip = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]  # noqa: E731
    assert strip(run_jobs(jobs, 2)) == strip(run_jobs(jobs, 1))


def test_ray_gives_the_rows_of_local(shale_stones):
    pytest.importorskip("ray")
    exp = tiny(shale_stones)
    jobs = [exp.job(m, 0) for m in ("random", "proposed")]
    strip = lambda rows: [{k: v for k, v in r.items() if k != "seconds"} for r in rows]  # noqa: E731
    seen = []
    on_ray = run_jobs(jobs, Executor("ray", workers=2), seen.append)
    assert len(seen) == 2
    assert strip(on_ray) == strip(run_jobs(jobs, 1))


def test_an_unknown_executor_or_a_stray_address_is_refused():
    with pytest.raises(DrystackError, match="unknown executor"):
        Executor("dask")
    with pytest.raises(DrystackError, match="needs --executor ray"):
        Executor("local", address="10.0.0.1:6379")


def rows_for(heights: dict[str, list[int]]) -> list[dict]:
    return [
        {
            "method": m,
            "tower": i,
            "seed": 1,
            "stones": h,
            "planned": h,
            "stop_reason": "no_feasible_pose",
            "trials": 3,
            "candidates": 30,
            "feasible": 9,
            "unstable_commits": 0,
            "local_search_drops": 0,
            "seconds": 1.5,
        }
        for m, hs in heights.items()
        for i, h in enumerate(hs)
    ]


def test_csv_round_trip_and_malformed_files(tmp_path):
    rows = rows_for({"proposed": [3, 5], "random": [2, 4, 3]})
    path = write_rows(tmp_path / "towers.csv", rows)
    back = read_rows(path)
    assert [r["method"] for r in back] == ["random"] * 3 + ["proposed"] * 2  # the paper's order
    assert sorted(back, key=lambda r: (r["method"], r["tower"])) == sorted(
        rows, key=lambda r: (r["method"], r["tower"])
    )
    assert path.read_text().splitlines()[0] == ",".join(CSV_FIELDS)
    (tmp_path / "bad.csv").write_text("a,b\n1,2\n")
    with pytest.raises(DrystackError, match="not a towers.csv"):
        read_rows(tmp_path / "bad.csv")


def test_table1_has_means_confidence_intervals_and_the_paper(tmp_path):
    rows = rows_for({"random": [2, 3, 4, 3], "weighted": [4, 5, 4, 5], "proposed": [5, 6, 5, 6]})
    s = {x.method: x for x in summarise(rows)}
    assert s["random"].mean == pytest.approx(3.0)
    # t(0.975, 3) = 3.182; s.d. of 2, 3, 4, 3 is 0.8165
    assert s["random"].ci95 == pytest.approx(3.182446 * 0.816497 / 2, rel=1e-4)
    md = table1_markdown(rows, note="a note")
    assert "| random | 4 | 3.00 | 1.70 - 4.30 |" in md
    assert "3.46" in md and "5.41" in md and "4.75" in md  # the paper's column
    assert "proposed (filter) - weighted cost | +1.00" in md
    assert md.rstrip().endswith("a note")


def test_fig5_is_a_png(tmp_path):
    rows = rows_for({"random": [2, 3, 4, 3], "proposed": [5, 6, 5, 1]})
    path = fig5_png(rows, tmp_path / "fig5.png")
    with Image.open(path) as im:
        assert im.format == "PNG" and im.size[0] > 800 and im.size[1] > 300


def test_the_engine_rate_scales_the_step_counts_so_that_durations_stay():
    base = TowerConfig()
    fast = base.at_rate(480.0)
    assert fast.physics.timestep_s == pytest.approx(1 / 480)
    for name in FeasibleConfig.STEP_FIELDS:
        before = getattr(base.feasible, name) * base.physics.timestep_s
        assert getattr(fast.feasible, name) * fast.physics.timestep_s == pytest.approx(before)
    assert base.at_rate(240.0) == base
    assert FeasibleConfig(hold_steps=0).at_rate(2.0).hold_steps == 0  # off stays off
    assert FeasibleConfig(settle_run_steps=1).at_rate(0.25).settle_run_steps == 1
    with pytest.raises(ValueError):
        base.at_rate(0.0)


def test_a_tower_is_planned_and_its_height_measured_at_the_engine_rate_asked(
    shale_stones, monkeypatch
):
    import drystack.verify as verify_module
    from drystack.bench.towers import run_tower
    from drystack.physics import PhysicsConfig, World

    rates, real_verify = [], verify_module.verify

    def spy(plan, seconds=5.0, tolerance_m=0.01, physics=PhysicsConfig()):
        rates.append(physics.timestep_s)
        return real_verify(plan, seconds, tolerance_m, physics)

    worlds, real_init = [], World.__init__

    def spy_world(self, config=PhysicsConfig(), ground=True):
        worlds.append(config.timestep_s)  # the planner's worlds, and verify's
        real_init(self, config, ground)

    monkeypatch.setattr(verify_module, "verify", spy)
    monkeypatch.setattr(World, "__init__", spy_world)
    exp = Experiment(tuple(shale_stones[:5]), seed=3, tower=TOWER, config=CONFIG.at_rate(480.0))
    row = run_tower(exp.job("random", 0))
    assert row["stones"] >= 1
    assert rates and all(t == pytest.approx(1 / 480) for t in rates)
    assert worlds and all(t == pytest.approx(1 / 480) for t in worlds)


def test_verify_rebuilds_a_plan_at_the_engine_rate_it_was_planned_at(short_tower):
    from drystack.physics import PhysicsConfig
    from drystack.planner import PlannerConfig
    from drystack.verify import planned_physics

    def recorded(**physics):
        return replace(short_tower, parameters={"planner": {"physics": physics}})

    fast = replace(short_tower, parameters={"planner": CONFIG.at_rate(480.0).to_json()})
    assert planned_physics(fast).timestep_s == pytest.approx(1 / 480)
    assert planned_physics(fast).solver_iterations == PhysicsConfig().solver_iterations
    assert planned_physics(recorded(solver_iterations=120.0)).solver_iterations == 120
    anchored = CONFIG.to_json() | {"physics": PhysicsConfig(friction_anchor=True).to_json()}
    assert planned_physics(replace(short_tower, parameters={"planner": anchored})).friction_anchor
    for off in (CONFIG, PlannerConfig()):  # the defaults: no physics recorded
        assert "physics" not in off.to_json()
    odd = (
        {"timestep_s": "fast"},
        {"timestep_s": 0},
        {"timestep_s": -0.01},
        {"timestep_s": float("nan")},
        {"solver_iterations": float("inf")},
        {"solver_iterations": 0},
        {"timestep_s": 10**400},
        {"timestep_s": True},
        {"friction_anchor": 1},
        {"friction_anchor": "yes"},
    )
    for physics in odd + ({"time_step": 0.004},):  # an odd value is an error naming its field
        field = next(iter(physics))
        with pytest.raises(DrystackError, match=rf"parameters\.planner\.physics.*{field}"):
            planned_physics(recorded(**physics))
    with pytest.raises(DrystackError, match="is not an object"):
        planned_physics(replace(short_tower, parameters={"planner": {"physics": [1]}}))
    for foreign in ({}, {"planner": "x"}, {"planner": {}}):  # records no physics: the defaults
        assert planned_physics(replace(short_tower, parameters=foreign)) == PhysicsConfig()


def test_drystack_verify_rebuilds_and_shakes_at_the_recorded_rate(
    short_tower, tmp_path, monkeypatch, capsys
):
    import drystack.verify as verify_module
    from drystack.cli import main
    from drystack.plan import save_plan

    fast = replace(short_tower, parameters={"planner": CONFIG.at_rate(480.0).to_json()})
    path = save_plan(fast, tmp_path / "plan.json")
    rates = []
    for name in ("verify", "shake"):
        real = getattr(verify_module, name)

        def spy(*args, _real=real, **kwargs):
            rates.append(kwargs["physics"].timestep_s)
            return _real(*args, **kwargs)

        monkeypatch.setattr(verify_module, name, spy)

    def verify(*shake: str) -> tuple[int, dict]:
        code = main(
            ["verify", str(path), "--seconds", "1", "--shake-seconds", "1", "--json", *shake]
        )
        return code, json.loads(capsys.readouterr().out)

    # the two-stone tower stands (it moves well under a tenth of a millimetre) and a 1 mm
    # shake at 2 Hz (0.16 m/s^2) leaves it as it stands: exit 0
    code, out = verify("--shake-mm", "1")
    assert code == 0 and rates == [pytest.approx(1 / 480)] * 2
    assert out["verify"]["passed"] and out["verify"]["max_displacement_m"] < 1e-4
    assert not out["shake"]["failed"] and out["shake"]["max_displacement_m"] < 1e-3
    # a 40 mm shake at 4 Hz (25 m/s^2, far beyond what friction holds) throws a stone off
    # within the second, though the tower still stands: exit 1, for the shake
    rates.clear()
    code, out = verify("--shake-mm", "40", "--shake-hz", "4")
    assert code == 1 and rates == [pytest.approx(1 / 480)] * 2
    assert out["verify"]["passed"]
    assert out["shake"]["failed"] and out["shake"]["first_stone"] in {s.stone for s in fast.steps}
    assert out["shake"]["failure_time_s"] < 1.0


def test_a_run_without_weights_takes_them_until_a_weighted_tower_ran(tmp_path, shale_stones):
    exp = tiny(shale_stones)
    weighted = replace(exp, weights=CostWeights(1.0, 1.0, 1.0, 1.0))
    row = {k: 0 for k in CSV_FIELDS} | {"method": "random", "stop_reason": "max_stones"}
    check_run_folder(tmp_path, exp)
    write_rows(tmp_path / "towers.csv", [row])
    check_run_folder(tmp_path, weighted)  # weighted added later: the weights recorded
    recorded = json.loads((tmp_path / "run.json").read_text())
    assert recorded["weighted_cost_weights"] == weighted.weights.to_json()
    check_run_folder(tmp_path, weighted)
    # other weights, once recorded, are refused; so are weights for a run that has weighted rows
    with pytest.raises(DrystackError, match="weighted_cost_weights differ"):
        check_run_folder(tmp_path, replace(exp, weights=CostWeights(2.0, 1.0, 1.0, 1.0)))
    other = tmp_path / "other"
    other.mkdir()
    check_run_folder(other, exp)
    write_rows(other / "towers.csv", [row | {"method": "weighted"}])
    with pytest.raises(DrystackError, match="weighted_cost_weights differ"):
        check_run_folder(other, weighted)
    # nor does another change ride along with the weights
    fresh = tmp_path / "fresh"
    fresh.mkdir()
    check_run_folder(fresh, exp)
    with pytest.raises(DrystackError, match="seed, weighted_cost_weights differ"):
        check_run_folder(fresh, replace(weighted, seed=4))
