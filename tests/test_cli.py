import json
import re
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


def test_verify_of_a_corrupt_plan_is_a_one_line_error(tmp_path, capsys):
    bad = tmp_path / "plan.json"
    bad.write_text("{ nope")
    assert main(["verify", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "plan.json" in err and "Traceback" not in err


def write_config(path, settings) -> str:
    path.write_text(json.dumps(settings))
    return str(path)


def test_wall_command_writes_plan_picture_and_glb_and_verify_passes(tmp_path, capsys):
    out = tmp_path / "wall"
    args = ["wall", "--variant", "greedy", "--generate", "shale:6", "--seed", "2"]
    args += ["--length", "0.2", "--courses", "1"]
    settings = {
        "tilt_test_deg": 2,
        "max_commits": 4,
        "plan_drift_m": 0.004,
        "max_trials": 2,
        "feasible": {"orientations_per_position": 2},
        "wall": {"corner_offset_m": 0.01, "joint_m": 0.003},
    }
    config = write_config(tmp_path / "settings.json", settings)
    assert main([*args, "--config", config, "--out", str(out)]) == 0
    for name in ("plan.json", "wall.png", "wall.glb"):
        assert (out / name).stat().st_size > 0
    written = json.loads((out / "plan.json").read_text())
    planner = written["parameters"]["planner"]
    assert planner["tilt_test_deg"] == 2 and planner["max_commits"] == 4
    assert planner["plan_drift_m"] == 0.004 and planner["max_trials"] == 2
    assert planner["feasible"]["orientations_per_position"] == 2
    # left out: the variant's (flat), which a plan does not record (format 2)
    from drystack.planner import PlannerConfig

    assert "sampler" not in planner["feasible"] and PlannerConfig().feasible.sampler == "flat"
    assert written["target"]["corner_offset_m"] == 0.01 and written["target"]["joint_m"] == 0.003
    assert written["target"]["length_m"] == 0.2  # --length over the file's wall
    assert "support" not in planner  # the default, geometric (the paper's: contacts)
    assert PlannerConfig().support.method == "geometric"
    assert (out / "wall.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "wall.glb").read_bytes()[:4] == b"glTF"
    assert "course" in capsys.readouterr().out
    assert main(["verify", str(out / "plan.json"), "--seconds", "1", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["verify"]["passed"] and len(report["verify"]["stones"]) >= 2
    # the plan's own file as --config plans the same wall again, bit for bit
    again = tmp_path / "again"
    plan_file = str(out / "plan.json")
    assert main([*args[:7], "--config", plan_file, "--out", str(again)]) == 0
    replanned = json.loads((again / "plan.json").read_text())
    assert replanned["steps"] == written["steps"]
    assert replanned["parameters"] == written["parameters"]
    assert replanned["target"] == written["target"]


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
    loose = {"feasible": {"orientations_per_position": 2}, "max_trials": 4}
    loose["wall"] = {"joint_m": None}  # released by their CoM (the paper)
    config = write_config(tmp_path / "loose.json", loose)
    args = ["wall", "--variant", "greedy", "--stones", str(scans), "--length", "0.2"]
    args += ["--courses", "1", "--config", config]
    assert main([*args, "--out", str(out)]) == 2
    assert "--scale 0.001" in capsys.readouterr().err
    assert main([*args, "--scale", "0.001", "--out", str(out)]) == 0
    plan = json.loads((out / "plan.json").read_text())
    assert len(plan["steps"]) >= 2 and all(s["stone"].startswith("scan") for s in plan["steps"])
    assert plan["target"]["joint_m"] is None


def test_wall_command_plans_at_the_engine_rate_and_with_the_settings_asked(
    tmp_path, monkeypatch, capsys
):
    import drystack.planner as planner
    from drystack.planner import PlannerConfig

    seen, walls = [], []

    class Stop(Exception):
        pass

    def capture(stones, wall, policy, config, **kwargs):
        seen.append(config)
        walls.append(wall)
        raise Stop

    monkeypatch.setattr(planner, "plan_wall", capture)
    args = ["wall", "--variant", "greedy", "--generate", "shale:6", "--courses", "1"]
    args += ["--out", str(tmp_path / "w")]
    lean = {
        "feasible": {
            "release_heights": "hulls",
            "hold_steps": 0,
            "early_exit_factor": 1,
            "flat_yaw_deg": 90,
            "flat_yaw_spread_deg": 15,
            "dynamics": "frozen",
        },
        "max_empty_trials": 3,
        "header_courses": [0],
        "commit_baseline": True,
    }
    extras = (
        [],
        ["--physics-hz", "480"],
        ["--config", write_config(tmp_path / "reseat.json", {"reseat": True})],
        ["--config", write_config(tmp_path / "lean.json", lean), "--friction-anchor"],
    )
    for extra in extras:
        with pytest.raises(Stop):
            main([*args, *extra])
    default, fast, reseated, leaner = seen
    assert default == PlannerConfig() and walls[0].courses == 1
    assert not default.reseat and reseated.reseat
    assert leaner.feasible.release_heights == "hulls" and leaner.feasible.hold_steps == 0
    assert leaner.feasible.early_exit_factor == 1.0 and leaner.max_empty_trials == 3
    assert (leaner.feasible.flat_yaw_deg, leaner.feasible.flat_yaw_spread_deg) == (90.0, 15.0)
    assert leaner.header_courses == (0,) and leaner.feasible.dynamics == "frozen"
    assert leaner.commit_baseline and leaner.physics.friction_anchor
    assert leaner.feasible.sampler == default.feasible.sampler  # left out: the variant's
    assert fast.physics.timestep_s == 1 / 480
    for name in ("max_settle_steps", "hold_steps", "max_drop_steps"):
        assert getattr(fast.feasible, name) == 2 * getattr(default.feasible, name)
    assert fast.at_rate(240.0).feasible == default.feasible
    # the paper's variant, and a file's settings over it
    paper = write_config(tmp_path / "paper.json", {"max_trials": 5})
    with pytest.raises(Stop):
        main([*args[:2], "paper", *args[3:], "--config", paper])
    assert seen[-1].feasible.sampler == "uniform" and seen[-1].support.method == "contacts"
    assert seen[-1].max_trials == 5
    # settings recorded at 480 Hz stay at 480 Hz unless --physics-hz says otherwise
    at_480 = write_config(tmp_path / "480.json", fast.to_json())
    with pytest.raises(Stop):
        main([*args, "--config", at_480])
    assert seen[-1] == fast


@pytest.mark.parametrize(
    "settings, message",
    [
        ({"max_trails": 3}, "settings.json: unknown field 'max_trails'"),
        ({"max_trials": "many"}, "settings.json.max_trials: 'many' is not an integer"),
        ({"max_trials": 2.5}, "settings.json.max_trials: 2.5 is not an integer"),
        ({"reseat": 1}, "settings.json.reseat: 1 is not true or false"),
        ({"plan_drift_m": "3 mm"}, "settings.json.plan_drift_m: '3 mm' is not a finite number"),
        ({"feasible": {"sampler": "telepathy"}}, "settings.json.feasible: unknown orientation"),
        ({"feasible": {"orientationz": 2}}, "settings.json.feasible: unknown field 'orientationz'"),
        ({"feasible": []}, "settings.json.feasible: [] is not an object"),
        ({"physics": {"timestep_s": 0}}, "settings.json.physics.timestep_s: 0 is not positive"),
        ({"support": {"method": "telepathy"}}, "settings.json.support.method: 'telepathy' is not"),
        ({"header_courses": [0, "1"]}, "settings.json.header_courses[1]: '1' is not an integer"),
        ({"header_courses": [5]}, "settings.json.header_courses: course 5 (0 the first)"),
        (
            {"load_test_weights": 1.5},
            "settings.json.load_test_weights: 1.5: this option was retired",
        ),
        ({"quoins": True}, "in git tag lab-2026-12"),
        ({"wall": {"bond_m": 0.02}}, "settings.json.wall.bond_m: 0.02: this option was retired"),
        ({"wall": {"length_m": -1}}, "settings.json.wall: a wall needs a positive length"),
        ({"policy": "telepathy"}, "settings.json.policy: 'telepathy' is not one of hierarchical"),
        ({"planner": "mason"}, "settings of the mason planner, but --variant greedy plans with"),
    ],
)
def test_a_bad_wall_config_is_a_one_line_error_and_plans_nothing(
    tmp_path, capsys, settings, message
):
    config = write_config(tmp_path / "settings.json", settings)
    out = tmp_path / "w"
    args = ["wall", "--variant", "greedy", "--generate", "shale:6", "--courses", "1"]
    assert main([*args, "--config", config, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and message in err, err
    assert "\n" not in err and "Traceback" not in err
    assert not out.exists()


def test_a_wall_config_takes_retired_settings_off_as_records_hold_them(
    tmp_path, monkeypatch, capsys
):
    import drystack.planner as planner
    from drystack.planner import PlannerConfig

    seen = []

    class Stop(Exception):
        pass

    monkeypatch.setattr(planner, "plan_wall", lambda *a, **k: seen.append(a[3]) or _raise(Stop))
    # as plans recorded the greedy planner's settings before format 2: retired options, off
    record = {"bed_probes": 0, "min_bed_m2": None, "quoins": False, "course_retries": 0}
    record["feasible"] = {"reseed": False, "screen_factor": 1}
    config = write_config(tmp_path / "old.json", record)
    out = ["--generate", "shale:6", "--out", str(tmp_path / "w")]
    with pytest.raises(Stop):
        main(["wall", "--variant", "greedy", "--config", config, *out])
    assert seen == [PlannerConfig()]
    # without --variant a file says its planner ("greedy" or "mason"), else it is the mason's
    with pytest.raises(Stop):
        main(["wall", "--config", write_config(tmp_path / "g.json", {"planner": "greedy"}), *out])
    assert seen[-1] == PlannerConfig()
    assert main(["wall", "--config", config, *out]) == 2
    err = capsys.readouterr().err.strip()
    assert "unknown field" in err and "--variant greedy" in err and "\n" not in err
    # a missing or broken file
    assert main(["wall", "--config", str(tmp_path / "none.json"), *out]) == 2
    assert "none.json: no such file" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{ nope")
    assert main(["wall", "--config", str(tmp_path / "bad.json"), *out]) == 2
    assert "not valid JSON" in capsys.readouterr().err


def _raise(e):
    raise e


def test_drystack_wall_help_lists_at_most_twenty_options(capsys):
    with pytest.raises(SystemExit):
        main(["wall", "--help"])
    text = capsys.readouterr().out
    options = set(re.findall(r"^  (--[\w-]+)", text, re.M))  # one line per option
    assert "--config" in options and "--variant" in options
    assert len(options) <= 20, sorted(options)
