"""The JSON Schemas of drystack.plan/1 and drystack.stones/1 (issue 44): shipped, valid, every
plan file kept in the repository validates, and a bad file is named in one line."""

import json
from pathlib import Path

import pytest
import trimesh

from drystack.errors import DrystackError
from drystack.geometry import Pose
from drystack.plan import Plan, Step, load_plan, save_plan
from drystack.schema import problems, schema, validate
from drystack.stones import load_stone_set, stone_from_mesh

ROOT = Path(__file__).resolve().parents[1]


def repository_plans() -> list[Path]:
    """Every JSON file under results/ and tests/ whose format is drystack.plan/1."""
    found = []
    for folder in (ROOT / "results", ROOT / "tests"):
        for path in sorted(folder.rglob("*.json")):
            text = path.read_text(encoding="utf-8", errors="replace")
            if '"drystack.plan/1"' in text:
                found.append(path)
    return found


def test_the_schemas_are_shipped_and_valid():
    from jsonschema import Draft202012Validator

    for fmt in ("drystack.plan/1", "drystack.stones/1"):
        s = schema(fmt)
        Draft202012Validator.check_schema(s)
        assert s["title"] == fmt and s["properties"]["format"]["const"] == fmt


def test_every_plan_file_in_results_and_tests_validates():
    plans = repository_plans()
    assert len(plans) >= 6  # the wall-variant runs' plans
    for path in plans:
        data = json.loads(path.read_text(encoding="utf-8"))
        if data.get("format") != "drystack.plan/1":
            continue  # a file that mentions the format inside, not a plan
        assert problems(data, "drystack.plan/1") == [], path


def _plan(tmp_path) -> Path:
    box = trimesh.creation.box([0.1, 0.06, 0.02])
    stones = {k: stone_from_mesh(box, k) for k in ("a", "b")}
    steps = [Step(k, Pose((0.0, 0.0, 0.01 + 0.02 * i)), course=i) for i, k in enumerate(stones)]
    return save_plan(Plan({"type": "tower"}, stones, steps, seed=1), tmp_path / "plan.json")


def _error(path) -> str:
    with pytest.raises(DrystackError) as e:
        load_plan(path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg
    return msg


def test_a_plan_that_does_not_validate_is_named_by_its_first_bad_field(tmp_path):
    path = _plan(tmp_path)
    good = json.loads(path.read_text())
    assert load_plan(path).steps[1].stone == "b"

    data = json.loads(path.read_text())
    data["steps"][1]["position"] = [0.0, 0.0]
    data["steps"][0]["course"] = -1  # earlier in the file: named first
    path.write_text(json.dumps(data))
    msg = _error(path)
    assert "steps[0].course" in msg and "1 more" in msg and "schema drystack.plan/1" in msg

    data = json.loads(json.dumps(good))
    data["stones"][1]["mass_kg"] = "heavy"
    path.write_text(json.dumps(data))
    assert "stones[1].mass_kg: has the wrong type (str" in _error(path)

    data = json.loads(json.dumps(good))
    data["stones"][0]["friction"] = 0
    path.write_text(json.dumps(data))
    assert "stones[0].friction" in _error(path)

    data = json.loads(json.dumps(good))
    data["seed"] = 1.5
    data["units"]["length"] = "mm"
    path.write_text(json.dumps(data))
    assert "units.length: must be 'm', not 'mm'" in _error(path)

    data = json.loads(json.dumps(good))
    data["steps"][1]["positon"] = [0.0, 0.0, 0.1]  # a misspelt field is not left aside
    path.write_text(json.dumps(data))
    assert "steps[1]: unknown field 'positon'" in _error(path)

    data = json.loads(json.dumps(good))
    data["plan_version"] = 2
    path.write_text(json.dumps(data))
    assert "(top level): unknown field 'plan_version'" in _error(path)

    data = json.loads(json.dumps(good))
    del data["target"]
    path.write_text(json.dumps(data))
    assert "(top level): missing field 'target'" in _error(path)


def test_validate_names_nested_fields_of_a_stone_manifest(tmp_path):
    trimesh.creation.box([0.08, 0.06, 0.04]).export(tmp_path / "a.obj")
    manifest = {"format": "drystack.stones/1", "stones": [{"id": 7, "mesh": "a.obj"}]}
    (tmp_path / "stones.json").write_text(json.dumps(manifest))
    with pytest.raises(DrystackError) as e:
        load_stone_set(tmp_path)
    assert "stones.json: stones[0].id: has the wrong type (int" in str(e.value)
    manifest["stones"][0] = {"mesh": "a.obj", "mass_kg": 0.3}  # the plan's name, not the manifest's
    (tmp_path / "stones.json").write_text(json.dumps(manifest))
    with pytest.raises(DrystackError, match=r"stones\[0\]: unknown field 'mass_kg'"):
        load_stone_set(tmp_path)
    with pytest.raises(DrystackError, match=r"x\.json: stones: \[\] should be non-empty"):
        validate({"format": "drystack.stones/1", "stones": []}, "drystack.stones/1", "x.json")
