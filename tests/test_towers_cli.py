"""``drystack tower`` and ``drystack bench towers`` end to end, at the smallest size."""

import json
from pathlib import Path

import pytest

import drystack
from drystack.cli import main

SMALL = ["--generate", "shale:4", "--max-stones", "2", "--orientations", "2", "--max-trials", "2"]


def test_tower_command_plans_draws_and_verifies(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # no results/ here: the weights are the package's own
    out = tmp_path / "t"
    assert main(["tower", "--method", "weighted", *SMALL, "--seed", "1", "--out", str(out)]) == 0
    for name in ("plan.json", "tower.png", "tower.glb"):
        assert (out / name).exists()
    plan = json.loads((out / "plan.json").read_text())
    assert plan["target"]["type"] == "tower" and plan["parameters"]["policy"] == "weighted"
    assert 1 <= len(plan["steps"]) <= 2
    captured = capsys.readouterr()
    assert "rebuilt from plan.json it" in captured.out and "unit weights" not in captured.err
    shipped = json.loads(
        (Path(drystack.__file__).parent / "data/weighted_weights.json").read_text()
    )
    recorded = sorted(plan["parameters"]["cost_weights"].values())
    assert recorded == pytest.approx(sorted(shipped["weights"].values()))


def test_bench_towers_writes_csv_table_and_figure_and_resumes(tmp_path, capsys):
    out = tmp_path / "bench"
    args = ["bench", "towers", "--methods", "random,proposed", "--towers", "1", *SMALL]
    assert main([*args, "--out", str(out)]) == 0
    for name in ("towers.csv", "table1.md", "fig5.png", "run.json"):
        assert (out / name).exists()
    lines = (out / "towers.csv").read_text().splitlines()
    assert (
        len(lines) == 3 and lines[1].startswith("random,0,") and lines[2].startswith("proposed,0,")
    )
    table = (out / "table1.md").read_text()
    assert "| random | 1 |" in table and "drystack bench towers --methods random,proposed" in table
    capsys.readouterr()
    # run again: nothing left to do, the same rows
    assert main([*args, "--out", str(out)]) == 0
    assert (out / "towers.csv").read_text().splitlines() == lines
    # other settings into the same folder: a one-line error
    assert main([*args, "--seed", "9", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error:") and "other settings" in err and "Traceback" not in err


def test_bench_towers_rejects_an_unknown_method(tmp_path, capsys):
    assert main(["bench", "towers", "--methods", "random,best", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "unknown method 'best'" in err and "proposed" in err


def test_the_release_clearance_reaches_the_planner_and_the_recorded_command():
    from drystack.bench.commands import _command, tower_setup
    from drystack.cli import build_parser
    from drystack.feasible import FeasibleConfig

    parse = build_parser().parse_args
    default = parse(["bench", "towers", "--out", "x"])
    assert tower_setup(default)[1].feasible.clearance_m == FeasibleConfig().clearance_m
    low = parse(["bench", "towers", "--clearance-mm", "0.5", "--out", "x"])
    assert tower_setup(low)[1].feasible.clearance_m == 0.0005
    assert "--clearance-mm 0.5 " in _command(low) and "--clearance-mm 3 " in _command(default)
    assert parse(["tower", "--clearance-mm", "2", "--out", "x"]).clearance_mm == 2.0


def test_the_engine_rate_reaches_the_planner_and_the_recorded_command():
    from drystack.bench.commands import _command, tower_setup
    from drystack.cli import build_parser
    from drystack.towers import TowerConfig

    parse = build_parser().parse_args
    default = parse(["bench", "towers", "--out", "x"])
    assert tower_setup(default)[1].physics == TowerConfig().physics
    fast = parse(["bench", "towers", "--physics-hz", "480", "--out", "x"])
    config = tower_setup(fast)[1]
    assert config.physics.timestep_s == 1 / 480
    assert config.feasible.max_settle_steps == 2 * TowerConfig().feasible.max_settle_steps
    assert "--physics-hz 480 " in _command(fast) and "--physics-hz 240 " in _command(default)


def test_friction_anchors_reach_the_tower_planner_and_the_recorded_command():
    from drystack.bench.commands import _command, tower_setup
    from drystack.cli import build_parser

    parse = build_parser().parse_args
    default = parse(["bench", "towers", "--out", "x"])
    anchored = parse(["bench", "towers", "--friction-anchor", "--out", "x"])
    assert not tower_setup(default)[1].physics.friction_anchor
    assert tower_setup(anchored)[1].physics.friction_anchor
    assert "--friction-anchor " in _command(anchored)
    assert "--friction-anchor" not in _command(default)
