"""Issue 8: the wall filter's variants and the wall ablation experiment."""

from dataclasses import replace

import numpy as np
import pytest
from test_policies import cand
from test_wall import CONFIG, WALL

from drystack.bench.wall_ablation import (
    WallAblation,
    paired_wall_difference,
    read_wall_rows,
    run_wall_ablation,
    wall_ablation_markdown,
    wall_variants,
    write_wall_rows,
)
from drystack.cli import main
from drystack.errors import DrystackError
from drystack.planner import PlannerConfig
from drystack.policies import WALL_FILTERS, PlacementContext, WallFilter

RNG = np.random.default_rng(0)
MIDDLE = PlacementContext("middle")


def test_the_wall_filter_applies_its_filters_in_the_order_given():
    # thrust keeps 0 and 2 (mean 0.73), then interlock over those keeps 0; interlock first keeps
    # only 1 (mean 1.33), which every later filter keeps
    cs = [cand(align=0.9, inter=1), cand(align=0.5, inter=3), cand(align=0.8, inter=0)]
    paper = WallFilter().choose(cs, MIDDLE, RNG)
    assert paper.index == 0 and paper.sizes == {
        "X_F": 3,
        "X_F1": 3,
        "X_F2": 2,
        "X_F3": 2,
        "X_F4": 2,
        "X_F5": 1,
    }
    assert WallFilter(filters=WALL_FILTERS[::-1]).choose(cs, MIDDLE, RNG).index == 1
    no_thrust = tuple(f for f in WALL_FILTERS if f != "thrust")
    d = WallFilter(filters=no_thrust).choose(cs, MIDDLE, RNG)
    assert d.index == 1 and set(d.sizes) == {"X_F", "X_F1", "X_F2", "X_F3", "X_F4"}
    no_interlock = WALL_FILTERS[:-1]
    assert {
        WallFilter(filters=no_interlock).choose(cs, MIDDLE, rng).index
        for rng in map(np.random.default_rng, range(20))
    } == {0, 2}
    assert WallFilter(filters=()).choose(cs, MIDDLE, RNG).sizes == {"X_F": 3}
    # without Filter 1 an outward top may be chosen; with it, never
    out = [cand(inward=False, inter=5), cand(inter=0)]
    assert WallFilter().choose(out, MIDDLE, RNG).index == 1
    assert WallFilter(filters=("interlock",)).choose(out, MIDDLE, RNG).index == 0
    with pytest.raises(ValueError, match="unknown wall filters: slope"):
        WallFilter(filters=("slope",))
    for bad in ("area", ("area", "area")):
        with pytest.raises(ValueError, match="distinct filter names"):
            WallFilter(filters=bad)


def test_every_wall_variant_plans_the_same_walls_and_changes_only_its_part(shale_stones):
    table = wall_variants(PlannerConfig())
    assert list(table) == [
        "paper",
        *(f"no-{f}" for f in WALL_FILTERS),
        "reversed",
        "no-filter",
        "support-contacts",
        "broad-first",
        "shake-commit",
    ]
    assert table["no-area"].filters == ("inward", "thrust", "height", "interlock")
    assert (
        list(
            wall_variants(
                replace(
                    PlannerConfig(), support=replace(PlannerConfig().support, method="contacts")
                )
            )
        ).count("support-geometric")
        == 1
    )
    broad = wall_variants(replace(PlannerConfig(), stone_order="broad-first"))
    assert "broad-first" not in broad and broad["random-order"].planner == (
        ("stone_order", "random"),
    )
    assert wall_variants(PlannerConfig(), 0.005, 3.0, 4.0, 0.02)["shake-commit"].planner == (
        ("shake_commit_m", 0.005),
        ("shake_commit_hz", 3.0),
        ("shake_commit_s", 4.0),
        ("shake_commit_tolerance_m", 0.02),
    )
    assert "shake-commit" not in wall_variants(PlannerConfig(shake_commit_m=0.002))
    exp = WallAblation(tuple(shale_stones), seed=5, wall=WALL, config=CONFIG)
    jobs = {n: [exp.job(n, i) for i in range(2)] for n in table}
    assert len({js[0].seed for js in jobs.values()}) == 1  # wall 0: one seed for every variant
    assert jobs["paper"][0].seed != jobs["paper"][1].seed
    for name, js in jobs.items():
        assert js[0].filters == table[name].filters
        expect = "contacts" if name == "support-contacts" else CONFIG.support.method
        order = "broad-first" if name == "broad-first" else "random"
        shaken = 0.002 if name == "shake-commit" else 0.0  # the experiment's shake
        assert js[0].config == replace(
            CONFIG,
            support=replace(CONFIG.support, method=expect),
            stone_order=order,
            shake_commit_m=shaken,
        )
    with pytest.raises(DrystackError, match="unknown variant 'no-slope'"):
        exp.job("no-slope", 0)


def _row(variant, wall, stones, survived=1):
    return {
        "variant": variant,
        "wall": wall,
        "seed": 7,
        "stones": stones,
        "planned": stones + 1,
        "per_course": f"{stones + 1}",
        "complete": int(stones >= 3),
        "verified": 1,
        "max_displacement_mm": 1.5,
        "shake_survived": survived,
        "shake_failure_s": "" if survived else 2.25,
        "candidates": 100,
        "seconds": 12.5,
    }


def test_walls_csv_round_trip_and_the_paired_difference(tmp_path):
    rows = [
        _row("paper", 0, 4),
        _row("paper", 1, 3),
        _row("no-area", 0, 2, 0),
        _row("no-area", 1, 2),
    ]
    path = write_wall_rows(tmp_path / "walls.csv", rows, ["paper", "no-area"])
    assert read_wall_rows(path) == rows
    n, d, h = paired_wall_difference(rows, "no-area", "paper")
    # differences -2 and -1: mean -1.5, s.d. 0.707, t(0.975, 1) = 12.71
    assert (
        n == 2
        and d == pytest.approx(-1.5)
        and h == pytest.approx(12.706 * 0.7071 / 2**0.5, rel=1e-3)
    )
    md = wall_ablation_markdown(rows, wall_variants(PlannerConfig()))
    paper = "| paper | inward, thrust, area, height, interlock | geometric | as the experiment |"
    assert paper + " 2 | 3.50 |" in md
    header, rule = md.splitlines()[2:4]
    assert header.count("|") == rule.count("|") == 14  # 13 columns
    broad = wall_ablation_markdown(
        [{**r, "variant": "broad-first"} for r in rows[:2]], wall_variants(PlannerConfig())
    )
    assert "| broad-first | inward, thrust, area, height, interlock | geometric | " in broad
    assert "| stone_order broad-first | 2 |" in broad
    assert "| -1.50 |" in md and "| 0/2 | 2/2 | 1/2 |" in md
    (tmp_path / "bad.csv").write_text("variant,wall\npaper,0\n")
    with pytest.raises(DrystackError, match="not a walls.csv"):
        read_wall_rows(tmp_path / "bad.csv")
    text = path.read_text()
    shake = "shake_failure_s must be set exactly when shake_survived is 0"
    for broken, why in (
        (text.replace("paper,1,", "paper,x,"), "invalid literal"),
        (text.replace(",2.25,", ",,"), shake),  # a shake failed, no time
        (text.replace(",1,,100,", ",1,3.5,100,", 1), shake),  # a shake survived, a time
    ):
        (tmp_path / "bad.csv").write_text(broken)
        with pytest.raises(DrystackError, match=f"a row of walls.csv is malformed.*{why}"):
            read_wall_rows(tmp_path / "bad.csv")


def test_the_wall_ablation_plans_verifies_shakes_and_resumes(shale_stones, tmp_path):
    exp = WallAblation(tuple(shale_stones), seed=5, wall=WALL, config=CONFIG)
    rows = run_wall_ablation(exp, ["paper"], 1, tmp_path)
    (row,) = rows
    assert row["variant"] == "paper" and row["planned"] == int(row["per_course"]) >= 1
    # one course on the ground stands when rebuilt (as in test_wall)
    assert row["verified"] == 1 and row["max_displacement_mm"] <= 10
    assert row["stones"] == row["planned"] and row["candidates"] > 0
    assert (row["shake_failure_s"] == "") == bool(row["shake_survived"])
    assert read_wall_rows(tmp_path / "walls.csv") == rows
    seen = []
    again = run_wall_ablation(exp, ["paper"], 1, tmp_path, progress=lambda *a: seen.append(a))
    assert again == rows and seen == [(1, 1, None)]  # nothing planned again
    with pytest.raises(DrystackError, match="other settings.*delete walls.csv and run.json"):
        run_wall_ablation(replace(exp, seed=6), ["paper"], 1, tmp_path)


def test_the_wall_ablation_command_refuses_unknown_variants(tmp_path, capsys):
    args = ["bench", "wall-ablation", "--generate", "shale:4", "--variants", "paper,no-slope"]
    assert main([*args, "--out", str(tmp_path / "wa")]) == 2
    err = capsys.readouterr().err
    assert "unknown variant 'no-slope'" in err and "no-interlock" in err
