"""Execution in simulation (issue 6): error models, open and closed loop, the commands."""

import json

import numpy as np
import pytest
import trimesh

from drystack.cli import main
from drystack.errors import DrystackError
from drystack.execute import (
    SHALE_DETECTION_TRANSLATION_SD_M,
    ErrorModel,
    ExecutionConfig,
    ReplanConfig,
    classify,
    draw_step,
    execute,
    executed_pose,
    paired_difference,
    perception_errors,
    real_stone,
)
from drystack.geometry import Pose, rotation_angle, translation_distance
from drystack.plan import Plan, Step, load_plan, save_plan
from drystack.stones import stone_from_mesh
from drystack.verify import verify


def slab(i: int):
    return stone_from_mesh(trimesh.creation.box([0.1, 0.06, 0.02]), f"s{i}")


def stack(offsets_m, kind="tower") -> Plan:
    """Slabs 2 cm thick stacked on the ground, slab k shifted ``offsets_m[k]`` along x."""
    stones = {f"s{i}": slab(i) for i in range(len(offsets_m))}
    steps = [
        Step(
            f"s{i}",
            Pose((x, 0.0, 0.01 + 0.02 * i)),
            course=i,
            role=kind if kind == "tower" else "middle",
        )
        for i, x in enumerate(offsets_m)
    ]
    return Plan(target={"type": kind}, stones=stones, steps=steps, seed=0)


@pytest.fixture(scope="module")
def tower_plan(tmp_path_factory):
    """A 3-slab tower saved and reloaded: what `drystack execute` reads."""
    path = tmp_path_factory.mktemp("tower") / "plan.json"
    return path, load_plan(save_plan(stack([0.0, 0.005, -0.005]), path))


def test_zero_error_execution_of_a_verified_plan_succeeds_in_every_trial(tower_plan):
    _, plan = tower_plan
    assert verify(plan, seconds=2.0).passed
    report = execute(plan, ErrorModel.zero(), trials=3, seed=5)
    steps = [s for t in report.trials for s in t.steps]
    assert len(steps) == 9 and all(s.outcome == "success" for s in steps)
    assert max(s.displacement_m for s in steps) < 0.002 and all(s.moved_others == 0 for s in steps)


def test_errors_on_give_classified_failures():
    # A staircase whose fourth slab takes the combined CoM of the upper three past the edge of
    # the first: the three fall together (two placed stones moved: a structure collapse).
    steps = execute(stack([0.0, 0.03, 0.06, 0.09]), ErrorModel.zero(), trials=1).trials[0].steps
    assert [s.outcome for s in steps] == ["success", "success", "success", "collapse"]
    assert steps[3].moved_others == 2
    # A large placement error puts the top slab off its pose: poor placement, counted per stone.
    errors = ErrorModel(detection="none", placement_translation_sd_m=0.03, release_height_m=0.0)
    report = execute(stack([0.0, 0.0]), errors, trials=6, seed=1)
    top = [t.steps[1] for t in report.trials]
    assert {s.outcome for s in top} <= {"success", "poor_placement"}
    assert any(s.outcome == "poor_placement" and s.displacement_m > 0.01 for s in top)
    rows = report.groups()
    assert [r["stone"] for r in rows] == [1, 2] and rows[1]["placements"] == 6
    assert rows[1]["poor_placement"] == sum(s.outcome == "poor_placement" for s in top) / 6


def test_classify_follows_the_papers_classes():
    c = ExecutionConfig(tolerance_m=0.01, tolerance_deg=20.0)
    assert classify(0.004, 0.1, 0, c) == "success"
    assert classify(0.02, 0.1, 0, c) == "poor_placement"
    assert classify(0.004, np.radians(30), 0, c) == "poor_placement"
    assert classify(0.004, 0.1, 1, c) == "poor_placement"
    assert classify(0.004, 0.1, 2, c) == "collapse"


def test_same_seed_same_result_and_shared_draws_between_modes():
    plan = stack([0.0, 0.004, 0.0])
    a = execute(plan, ErrorModel(), trials=2, seed=7).to_json()
    b = execute(plan, ErrorModel(), trials=2, seed=7).to_json()
    for r in (a, b):
        for t in r["trial_results"]:
            t.pop("seconds")
        r["summary"].pop("seconds")
    assert a == b
    closed = execute(
        plan,
        ErrorModel(),
        trials=2,
        seed=7,
        closed_loop=True,
        replan=ReplanConfig(keep_planned=False),
    )
    for t_open, t_closed in zip(a["trial_results"], closed.trials):
        # the first stone is not re-planned: the same errors give the same placement
        assert t_open["steps"][0]["displacement_m"] == t_closed.steps[0].displacement_m
        assert [s.replan for s in t_closed.steps[1:]] == ["replanned", "replanned"]
        assert all(s.replan_candidates > 0 for s in t_closed.steps[1:])
    # by default a planned pose that stands on the observed structure is kept: the slabs are
    # then placed exactly as open loop places them
    kept = execute(plan, ErrorModel(), trials=2, seed=7, closed_loop=True)
    for t_open, t_kept in zip(a["trial_results"], kept.trials):
        assert [s.replan for s in t_kept.steps[1:]] == ["kept", "kept"]
        assert [s["displacement_m"] for s in t_open["steps"]] == [
            s.displacement_m for s in t_kept.steps
        ]


def test_closed_loop_does_not_keep_a_planned_pose_that_falls():
    # The staircase's fourth slab collapses the tower when placed as planned (see above); on
    # the observed structure the closed loop sees that and places it elsewhere (over a search
    # square wide enough to reach poses 4 cm back, where the three upper slabs balance).
    plan = stack([0.0, 0.03, 0.06, 0.09])
    wide = ReplanConfig(half_size_m=0.02, grid_step_m=0.01)
    steps = (
        execute(plan, ErrorModel.zero(), trials=1, closed_loop=True, replan=wide).trials[0].steps
    )
    assert [s.replan for s in steps] == ["planned", "kept", "kept", "replanned"]
    assert steps[3].outcome != "collapse" and steps[3].moved_others == 0
    # Over the default square (6 mm) no pose stands: the stone is set aside, not placed, and
    # the three below stay where they were meant to be; placed as planned, they collapse.
    narrow = execute(plan, ErrorModel.zero(), trials=1, closed_loop=True).trials[0]
    assert [s.outcome for s in narrow.steps] == ["success"] * 3 + ["set_aside"]
    assert narrow.in_place == 3 and not narrow.collapsed
    anyway = ReplanConfig(set_aside=False)
    placed = execute(plan, ErrorModel.zero(), trials=1, closed_loop=True, replan=anyway).trials[0]
    assert placed.steps[3].replan == "fallback" and placed.collapsed and placed.in_place <= 1


def test_pose_error_composition():
    rng = np.random.default_rng(0)
    errors = ErrorModel(placement_translation_sd_m=0.0, placement_rotation_sd_deg=0.0)
    d = draw_step(errors, rng)
    planned = Pose.from_arrays([0.1, 0.0, 0.05], [0, 0, 0.38268343, 0.92387953])
    aim = executed_pose(planned, d)
    # the true stone lands at P E^-1: detecting it at D = T E and aiming D at P
    assert translation_distance(aim.multiply(d.detection), planned) < 1e-12
    assert rotation_angle(aim.multiply(d.detection), planned) < 1e-9
    assert executed_pose(planned, draw_step(ErrorModel.zero(), rng)) == planned


def test_reality_gap_copy_keeps_its_frame_and_mass():
    stone = slab(0)
    same, offset = real_stone(stone, ErrorModel.zero(), np.random.default_rng(0))
    assert same is stone and offset == Pose()
    copy, offset = real_stone(
        stone,
        ErrorModel(mesh_noise_m=0.0005, mass_sd=0.0, friction_sd=0.2),
        np.random.default_rng(1),
    )
    assert copy.id == stone.id and copy.friction != stone.friction
    assert copy.mass_kg == pytest.approx(stone.mass_kg, rel=0.05)
    mesh = trimesh.Trimesh(copy.vertices, copy.faces, process=False)
    assert np.linalg.norm(mesh.center_mass) < 1e-6  # the copy is in its own CoM frame
    assert 0 < np.linalg.norm(offset.p) < 0.002 and offset.rotation.magnitude() < np.radians(3)


def test_paired_difference_of_identical_modes_is_zero():
    plan = stack([0.0, 0.0])
    r = execute(plan, ErrorModel(), trials=3, seed=2)
    d = paired_difference(list(r.trials), list(r.trials), "poor_placement")
    assert d["difference"] == 0.0 and d["ci95"] == [0.0, 0.0]


def test_perception_errors_from_benchmark_results(tmp_path):
    truth = Pose.from_arrays([0.01, 0.0, 0.02], [0, 0, 0, 1])
    found = Pose.from_arrays([0.011, 0.0, 0.02], [0, 0, 0, 1])
    path = tmp_path / "perception.json"
    trial = {"kind": "shale", "truth": truth.to_json(), "found": found.to_json()}
    path.write_text(json.dumps({"trials": [trial, dict(trial, found=None)]}))
    (sample,) = perception_errors(path)
    assert np.allclose(sample[0], [0.001, 0, 0]) and np.allclose(sample[1], 0)
    model = ErrorModel(detection="empirical", detection_samples=(sample,))
    assert np.allclose(draw_step(model, np.random.default_rng(0)).detection.p, [0.001, 0, 0])
    path.write_text("{")
    with pytest.raises(DrystackError, match="not a perception results file"):
        perception_errors(path)
    with pytest.raises(DrystackError, match="no such file"):
        perception_errors(tmp_path / "none.json")


def test_the_shipped_detection_errors_are_read_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no results/ here
    samples = perception_errors()
    assert len(samples) >= 30  # the benchmark's 40 shale trials, less any it did not find
    translation = np.array([t for t, _ in samples])
    # the fitted s.d. of the committed constants (0.80 mm per axis) is these samples' own
    assert np.sqrt(np.mean(translation**2)) == pytest.approx(
        SHALE_DETECTION_TRANSLATION_SD_M, rel=0.1
    )


def test_execute_command_writes_json_and_markdown(tower_plan, tmp_path, capsys):
    path, _ = tower_plan
    out = tmp_path / "ex"
    assert main(["execute", str(path), "--trials", "2", "--zero-error", "--out", str(out)]) == 0
    data = json.loads((out / "execution.json").read_text())
    assert data["format"] == "drystack.execution/1" and data["by"] == "stone"
    assert data["summary"]["success_rate"] == 1.0 and len(data["trial_results"]) == 2
    md = (out / "execution.md").read_text()
    assert "| 3rd | 2 |" in md and "drystack execute" in md and "✓" in md
    capsys.readouterr()
    assert main(["execute", str(path), "--trials", "1", "--json", "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["mode"] == "open-loop" and printed["errors"]["detection"] == "gaussian"
    args = ["--trials", "1", "--json", "--closed-loop", "--replan-always", "--place-anyway"]
    assert main(["execute", str(path), *args, "--out", str(out)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["replan"]["keep_planned"] is False and printed["replan"]["set_aside"] is False
    assert [s["replan"] for s in printed["trial_results"][0]["steps"][1:]] == ["replanned"] * 2


def test_execute_refuses_bad_plan_files_in_one_line(tmp_path, capsys):
    bad = tmp_path / "plan.json"
    bad.write_text('{"format": "drystack.plan/1", "steps": [')
    for path in (bad, tmp_path / "missing.json"):
        assert main(["execute", str(path), "--trials", "1"]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error:") and str(path) in err and "Traceback" not in err
        assert len(err.strip().splitlines()) == 1
    empty = save_plan(
        Plan(target={"type": "wall"}, stones={}, steps=[], seed=0), tmp_path / "e" / "plan.json"
    )
    assert main(["execute", str(empty)]) == 2
    assert "no steps" in capsys.readouterr().err
    assert (
        main(["execute", str(empty), "--detection", "empirical", "--perception-results", str(bad)])
        == 2
    )
    assert "not a perception results file" in capsys.readouterr().err


def test_bench_execution_compares_open_and_closed_loop(tower_plan, tmp_path, capsys):
    path, _ = tower_plan
    out = tmp_path / "bench"
    assert main(["bench", "execution", str(path), "--trials", "2", "--out", str(out)]) == 0
    data = json.loads((out / "execution.json").read_text())
    tower = data["targets"]["tower"]
    closed = tower["closed-loop"]
    assert tower["open-loop"]["trials"] == 2 and closed["replanned"] + closed["kept"] == 4
    assert set(tower["open_minus_closed"]) == {"collapse", "poor_placement"}
    assert tower["collapsed_executions_open_minus_closed"]["trials"] == 2
    md = (out / "execution.md").read_text()
    assert "open loop minus closed loop" in md and "Table 2 layout" in md


def test_arm_places_a_tower_without_passing_through_stones(tower_plan, tmp_path):
    from drystack.arm import ArmConfig
    from drystack.execute import execute_trial

    _, plan = tower_plan
    result = execute_trial(plan, ErrorModel.zero(), arm=ArmConfig())
    assert [s.outcome for s in result.steps] == ["success"] * 3
    assert all(s.displacement_m < 0.003 and s.arm_penetration_m < 0.002 for s in result.steps)


def test_replanning_measures_support_as_the_plan_was_planned():
    from dataclasses import replace

    from drystack.execute import _support_config
    from drystack.planner import PlannerConfig
    from drystack.support import SupportConfig

    config = replace(PlannerConfig(), support=SupportConfig(method="geometric", gap_m=0.002))
    planned = Plan({}, {}, [], 0, parameters={"planner": config.to_json()})
    assert _support_config(planned) == config.support
    assert _support_config(Plan({}, {}, [], 0)).method == "contacts"  # a plan that says nothing
    foreign = Plan({}, {}, [], 0, parameters={"planner": {"support": {"method": "telepathy"}}})
    with pytest.raises(DrystackError, match=r"support\.method: 'telepathy' is not one of"):
        _support_config(foreign)
    unknown = Plan({}, {}, [], 0, parameters={"planner": {"support": {"gap": 0.001}}})
    with pytest.raises(DrystackError, match="unknown field 'gap'"):
        _support_config(unknown)


def test_replanning_lays_stones_as_the_plan_was_planned():
    from drystack.execute import target_of
    from drystack.targets import Wall

    tight = Plan(Wall(joint_m=0.003).to_json() | {"type": "wall"}, {}, [], 0)
    assert target_of(tight).joint_m == 0.003
    loose = Plan(Wall(joint_m=None).to_json() | {"type": "wall"}, {}, [], 0)
    assert target_of(loose).joint_m is None
    # written before tight joints existed: its stones were released by their CoM
    old = {k: v for k, v in Wall().to_json().items() if k != "joint_m"} | {"type": "wall"}
    assert target_of(Plan(old, {}, [], 0)).joint_m is None
