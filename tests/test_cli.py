import json
import subprocess
import sys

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
