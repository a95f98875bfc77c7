import json
import subprocess
import sys

import pytest
import trimesh

from drystack.cli import main


def test_stones_generate_and_info(tmp_path, capsys):
    out = tmp_path / "set"
    assert (
        main(
            [
                "stones",
                "generate",
                "--kind",
                "block",
                "--count",
                "3",
                "--seed",
                "4",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    assert (out / "stones.json").exists() and len(list(out.glob("*.obj"))) == 3
    capsys.readouterr()
    assert main(["stones", "info", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert [s["id"] for s in data["stones"]] == ["block-000", "block-001", "block-002"]
    assert all(s["convex_parts"] >= 1 and s["watertight"] for s in data["stones"])
    assert main(["stones", "info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "block-002" in text and "mean" in text


def test_bad_input_gives_one_line_error_and_status_2(tmp_path, capsys):
    assert main(["stones", "info", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "missing" in err and "\n" not in err
    trimesh.creation.box([80.0, 60.0, 40.0]).export(tmp_path / "mm.stl")
    assert main(["stones", "info", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--scale 0.001" in err and "Traceback" not in err
    assert main(["stones", "info", str(tmp_path), "--scale", "0.001"]) == 0


@pytest.mark.parametrize(
    "command",
    [
        ["wall", "--generate", "shale:24"],
        ["tower", "--generate", "shale:10"],
        ["stones", "generate", "--count", "3"],
    ],
)
def test_out_at_an_existing_file_is_a_one_line_error_and_writes_nothing(tmp_path, capsys, command):
    taken = tmp_path / "notes.txt"
    taken.write_text("mine")
    assert main([*command, "--out", str(taken)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: --out {taken}: is a file, not a folder"
    assert taken.read_text() == "mine" and sorted(tmp_path.iterdir()) == [taken]


def test_feasible_command_reports_a_run(capsys):
    assert (
        main(
            ["feasible", "--generate", "shale:1", "--orientations", "2", "--size", "0.01", "--json"]
        )
        == 0
    )
    data = json.loads(capsys.readouterr().out)
    assert data["candidates"] == 4 * 2
    assert data["feasible"] == len(data["poses"]) and sum(data["outcomes"].values()) == 4 * 2


def test_python_m_drystack_runs():
    r = subprocess.run(
        [sys.executable, "-m", "drystack", "--version"], capture_output=True, text=True, check=True
    )
    assert r.stdout.startswith("drystack ")


def test_wall_command_writes_plan_picture_and_glb_and_verify_passes(tmp_path, capsys):
    out = tmp_path / "wall"
    args = ["wall", "--variant", "greedy", "--generate", "shale:6", "--seed", "2"]
    args += ["--length", "0.2", "--courses", "1"]
    checks = ["--tilt-test", "2", "--max-commits", "4", "--corner-offset", "0.01"]
    checks += ["--plan-drift", "4", "--bed-probes", "6", "--joint", "3"]
    checks += ["--min-bed", "4", "--centre-on-bed"]  # one course: neither changes the plan
    assert (
        main([*args, *checks, "--orientations", "2", "--max-trials", "2", "--out", str(out)]) == 0
    )
    for name in ("plan.json", "wall.png", "wall.glb"):
        assert (out / name).stat().st_size > 0
    written = json.loads((out / "plan.json").read_text())
    planner = written["parameters"]["planner"]
    assert planner["tilt_test_deg"] == 2 and planner["max_commits"] == 4
    assert planner["plan_drift_m"] == 0.004 and planner["bed_probes"] == 6
    assert planner["min_bed_m2"] == pytest.approx(0.0004) and planner["centre_on_bed"]
    assert written["target"]["corner_offset_m"] == 0.01 and written["target"]["joint_m"] == 0.003
    assert planner["support"]["method"] == "geometric"  # the default (the paper's: contacts)
    assert (out / "wall.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "wall.glb").read_bytes()[:4] == b"glTF"
    assert "course" in capsys.readouterr().out
    assert main(["verify", str(out / "plan.json"), "--seconds", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["verify"]["passed"] and len(report["verify"]["stones"]) >= 2


def test_verify_of_a_corrupt_plan_is_a_one_line_error(tmp_path, capsys):
    bad = tmp_path / "plan.json"
    bad.write_text("{ nope")
    assert main(["verify", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "plan.json" in err and "Traceback" not in err


def test_wall_from_scanned_like_meshes_in_millimetres_of_another_kind(tmp_path, capsys):
    """A folder of block meshes written in millimetres plans with --scale 0.001 (and is refused
    without it)."""
    from drystack.stonegen import generate_mesh

    scans = tmp_path / "scans"
    scans.mkdir()
    for i in range(6):
        mesh = generate_mesh("block", 8, i)
        mesh.apply_scale(1000.0)
        mesh.export(scans / f"scan{i}.stl")
    out = tmp_path / "wall"
    args = [
        "wall",
        "--variant",
        "greedy",
        "--stones",
        str(scans),
        "--length",
        "0.2",
        "--courses",
        "1",
        "--orientations",
        "2",
        "--max-trials",
        "4",
    ]
    assert main([*args, "--out", str(out)]) == 2
    assert "--scale 0.001" in capsys.readouterr().err
    assert main([*args, "--scale", "0.001", "--loose-joints", "--out", str(out)]) == 0
    plan = json.loads((out / "plan.json").read_text())
    assert len(plan["steps"]) >= 2 and all(s["stone"].startswith("scan") for s in plan["steps"])
    assert plan["target"]["joint_m"] is None


def test_wall_with_beds_asked_lays_the_middle_course_on_them(tmp_path):
    out = tmp_path / "beds"
    args = ["wall", "--variant", "greedy", "--generate", "shale:8", "--seed", "2"]
    args += [
        "--length",
        "0.2",
        "--courses",
        "3",
        "--orientations",
        "2",
        "--max-trials",
        "2",
        "--min-bed",
        "6",
        "--out",
        str(out),
    ]
    assert main(args) == 0
    steps = json.loads((out / "plan.json").read_text())["steps"]
    middle = [s["features"]["bed_area_m2"] for s in steps if s["course"] == 1]
    # without it this wall's second course has stones offering 5.2 and 5.8 cm^2; the first and
    # top courses are not asked
    assert middle and min(middle) >= 6e-4


def test_wall_command_plans_at_the_engine_rate_asked(tmp_path, monkeypatch, capsys):
    import drystack.planner as planner
    from drystack.planner import PlannerConfig

    seen = []

    class Stop(Exception):
        pass

    walls = []

    def capture(stones, wall, policy, config, **kwargs):
        seen.append(config)
        walls.append(wall)
        raise Stop

    monkeypatch.setattr(planner, "plan_wall", capture)
    args = ["wall", "--variant", "greedy", "--generate", "shale:6", "--courses", "1"]
    args += ["--out", str(tmp_path / "w")]
    lean = [
        "--release-heights",
        "hulls",
        "--hold",
        "0",
        "--early-exit",
        "1",
        "--give-up-after",
        "3",
        "--yaw",
        "90",
        "--yaw-spread",
        "15",
        "--header-courses",
        "1",
        "--dynamics",
        "frozen",
        "--bond-spans",
        "20",
        "--commit-baseline",
        "--friction-anchor",
    ]
    for extra in ([], ["--physics-hz", "480"], ["--reseat"], lean, ["--bond-corners", "15"]):
        with pytest.raises(Stop):
            main([*args, *extra])
    default, fast, reseated, leaner, _ = seen
    assert not default.reseat and reseated.reseat
    assert default.feasible.release_heights == "rays" and default.feasible.hold_steps == 120
    assert leaner.feasible.release_heights == "hulls" and leaner.feasible.hold_steps == 0
    assert default.feasible.early_exit_factor == 2.0 and leaner.feasible.early_exit_factor == 1.0
    assert default.max_empty_trials is None and leaner.max_empty_trials == 3
    assert (default.feasible.flat_yaw_deg, default.feasible.flat_yaw_spread_deg) == (0.0, 180.0)
    assert (leaner.feasible.flat_yaw_deg, leaner.feasible.flat_yaw_spread_deg) == (90.0, 15.0)
    assert default.header_courses == () and leaner.header_courses == (0,)  # 1 the first
    assert default.feasible.dynamics == "full" and leaner.feasible.dynamics == "frozen"
    assert walls[0].bond_spans_m is None and walls[3].bond_spans_m == pytest.approx(0.02)
    assert walls[0].bond_corners_m is None and walls[4].bond_corners_m == pytest.approx(0.015)
    # both at once: a one-line error, not a traceback
    assert main([*args, "--bond-spans", "20", "--bond-corners", "15"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bond_corners_m" in err[0]
    assert not default.commit_baseline and leaner.commit_baseline
    assert not default.physics.friction_anchor and leaner.physics.friction_anchor
    assert default.physics == PlannerConfig().physics
    assert fast.physics.timestep_s == 1 / 480
    for name in ("max_settle_steps", "hold_steps", "max_drop_steps"):
        assert getattr(fast.feasible, name) == 2 * getattr(default.feasible, name)
    assert fast.at_rate(240.0).feasible == default.feasible
