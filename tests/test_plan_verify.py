import json

import numpy as np
import pytest
import trimesh

from drystack.errors import DrystackError
from drystack.geometry import Pose
from drystack.plan import Plan, Step, load_plan, save_plan
from drystack.stones import stone_from_mesh
from drystack.verify import shake, verify


def boxes():
    a = stone_from_mesh(trimesh.creation.box([0.1, 0.06, 0.04]), "a")
    b = stone_from_mesh(trimesh.creation.box([0.08, 0.05, 0.03]), "b")
    return a, b


def stack_plan(offset_x=0.0):
    """Box b resting on box a; ``offset_x`` moves b along a's length (0.05 is a's edge)."""
    a, b = boxes()
    steps = [
        Step("a", Pose((0.0, 0.0, 0.02)), course=0, role="corner"),
        Step("b", Pose((offset_x, 0.0, 0.0551)), course=1, role="middle", filter_sizes={"X_F": 3}),
    ]
    return Plan(
        target={"type": "wall"}, stones={"a": a, "b": b}, steps=steps, seed=3, parameters={"p": 1}
    )


def test_plan_round_trip(tmp_path):
    plan = stack_plan()
    path = save_plan(plan, tmp_path / "plan.json")
    data = json.loads(path.read_text())
    assert data["format"] == "drystack.plan/1" and data["quaternion_order"] == "xyzw"
    assert data["stones"][0]["mesh"] == "stones/a.obj" and (tmp_path / "stones" / "a.obj").exists()
    back = load_plan(path)
    assert [s.stone for s in back.steps] == ["a", "b"]
    assert all(
        s.pose == t.pose and s.course == t.course and s.role == t.role
        for s, t in zip(back.steps, plan.steps)
    )
    assert (
        back.steps[1].filter_sizes == {"X_F": 3} and back.seed == 3 and back.parameters == {"p": 1}
    )
    for sid in ("a", "b"):
        assert back.stones[sid].mass_kg == pytest.approx(plan.stones[sid].mass_kg)
        assert np.allclose(back.stones[sid].inertia_kg_m2, plan.stones[sid].inertia_kg_m2)
        assert np.allclose(back.stones[sid].vertices, plan.stones[sid].vertices, atol=1e-7)


def _err(path):
    with pytest.raises(DrystackError) as e:
        load_plan(path)
    msg = str(e.value)
    assert "\n" not in msg and str(path) in msg
    return msg


def test_corrupt_and_foreign_plan_files(tmp_path):
    assert "no such file" in _err(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "drystack.plan/1", "steps": [')
    assert "not valid JSON" in _err(bad)
    bad.write_text(json.dumps({"type": "FeatureCollection"}))
    assert "no 'format'" in _err(bad)
    bad.write_text(json.dumps({"format": "drystack.stones/1"}))
    assert "not a drystack plan" in _err(bad)
    bad.write_text(json.dumps({"format": "drystack.plan/9"}))
    assert "not supported" in _err(bad)
    path = save_plan(stack_plan(), tmp_path / "plan.json")
    data = json.loads(path.read_text())
    data["steps"][1]["quat_xyzw"] = [0, 0, 0]
    path.write_text(json.dumps(data))
    assert "quat_xyzw" in _err(path)
    data["steps"][1]["quat_xyzw"] = [0, 0, 0, 1]
    data["steps"][1]["stone"] = "zz"
    path.write_text(json.dumps(data))
    assert "'zz'" in _err(path)
    del data["steps"][1]["stone"]
    path.write_text(json.dumps(data))
    assert "missing field 'stone'" in _err(path)


def test_changed_or_missing_mesh_is_refused(tmp_path):
    path = save_plan(stack_plan(), tmp_path / "plan.json")
    mesh = tmp_path / "stones" / "b.obj"
    mesh.write_text(mesh.read_text().replace("v ", "v  ", 1))
    with pytest.raises(DrystackError, match="changed"):
        load_plan(path)
    mesh.unlink()
    with pytest.raises(DrystackError, match="missing"):
        load_plan(path)


def test_verify_passes_a_stable_stack_and_fails_a_doctored_one(tmp_path):
    good = load_plan(save_plan(stack_plan(0.0), tmp_path / "good" / "plan.json"))
    report = verify(good, seconds=2.0)
    assert report.passed and report.max_displacement_m < 0.002
    # doctored: the top box's CoM put beyond the edge of the one below -> it topples
    bad = load_plan(save_plan(stack_plan(0.07), tmp_path / "bad" / "plan.json"))
    report = verify(bad, seconds=2.0)
    assert not report.passed
    worst = max(report.stones, key=lambda s: s.displacement_m)
    assert worst.stone == "b" and worst.displacement_m > 0.01
    # it falls before the shake starts: that is no wall surviving a shake
    fell = shake(bad, seconds=1.0)
    assert fell.failed and fell.failure_time_s == 0.0 and fell.first_stone == "b"
    assert not shake(good, seconds=1.0).failed


def test_shake_fails_only_above_the_friction_limit():
    """A box on the ground (mu = 0.7) slides once the base's peak acceleration passes mu g."""
    a, _ = boxes()
    plan = Plan(
        target={"type": "wall"}, stones={"a": a}, steps=[Step("a", Pose((0, 0, 0.02)))], seed=0
    )
    omega = 2 * np.pi * 2.0
    gentle = shake(
        plan, amplitude_m=3.0 / omega**2, frequency_hz=2.0, seconds=2.0, tolerance_m=0.005
    )
    strong = shake(
        plan, amplitude_m=12.0 / omega**2, frequency_hz=2.0, seconds=2.0, tolerance_m=0.005
    )
    assert not gentle.failed and gentle.max_displacement_m < 0.002
    assert strong.failed and strong.first_stone == "a" and 0 < strong.failure_time_s < 2.0
