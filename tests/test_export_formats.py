"""drystack export (issue 44): COMPAS data, URDF and SDF worlds, the robot's sequence, each read
back by its consumer (compas, PyBullet's loaders, drystack's own replay), on the demo wall and
on a small tower; the optional packages' one-line hints; the Rerun recording."""

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from drystack.cli import main
from drystack.geometry import Pose, rotation_angle, translation_distance
from drystack.physics import World, engine_friction, pybullet
from drystack.plan import Plan, Step, load_plan, save_plan
from drystack.stones import stone_from_mesh
from drystack.verify import StoneDisplacement, VerifyReport, planned_physics

ROOT = Path(__file__).resolve().parents[1]
# The plan `make demo` makes (drystack wall --generate shale:24 --seed 3, the mason planner),
# as the wall-variant benchmark kept it.
DEMO_WALL = ROOT / "results/wall-variants-runs/mason/shale24-seed3-62b43ba79d/plan.json"


@pytest.fixture(scope="module")
def wall():
    return DEMO_WALL, load_plan(DEMO_WALL)


@pytest.fixture(scope="module")
def tower(tmp_path_factory):
    """Three slabs, each turned a little more about the vertical, saved and reloaded."""
    box = trimesh.creation.box([0.1, 0.06, 0.02])
    stones = {f"s{i}": stone_from_mesh(box, f"s{i}") for i in range(3)}
    steps = [
        Step(
            f"s{i}",
            Pose.from_arrays(
                (x, 0.0, 0.01 + 0.02 * i), (0, 0, math.sin(0.1 * i), math.cos(0.1 * i))
            ),
            course=i,
            role="tower",
        )
        for i, x in enumerate([0.0, 0.005, -0.005])
    ]
    path = tmp_path_factory.mktemp("tower") / "plan.json"
    save_plan(Plan({"type": "tower"}, stones, steps, seed=0), path)
    return path, load_plan(path)


@pytest.fixture(params=["wall", "tower"])
def plan_file(request):
    return request.getfixturevalue(request.param)


def export(plan_path, fmt, out, capsys=None) -> Path:
    assert main(["export", str(plan_path), "--format", fmt, "--out", str(out)]) == 0
    return Path(out)


def standing(world: World, plan: Plan, bodies: list[int], seconds: float = 2.0) -> VerifyReport:
    """``drystack verify``'s check on bodies loaded from a file: let the structure stand,
    report each stone's displacement from its planned pose."""
    pb = world.pb
    world.step(int(round(seconds / world.config.timestep_s)))
    rows = []
    for step, b in zip(plan.steps, bodies):
        p, q = pb.getBasePositionAndOrientation(b, physicsClientId=world.client)
        now = Pose.from_arrays(p, q)
        rows.append(
            StoneDisplacement(
                step.stone,
                step.course,
                translation_distance(step.pose, now),
                rotation_angle(step.pose, now),
            )
        )
    return VerifyReport(seconds, 0.01, rows)


def assert_where_planned(world: World, plan: Plan, bodies: list[int]) -> None:
    for step, b in zip(plan.steps, bodies):
        p, q = world.pb.getBasePositionAndOrientation(b, physicsClientId=world.client)
        assert translation_distance(step.pose, Pose.from_arrays(p, q)) < 1e-6
        assert rotation_angle(step.pose, Pose.from_arrays(p, q)) < 1e-5


# -- COMPAS -----------------------------------------------------------------------------------


def test_compas_data_loads_with_compas_and_keeps_every_pose(plan_file, tmp_path):
    import compas
    from compas.datastructures import Mesh
    from compas.geometry import Frame, Transformation

    path, plan = plan_file
    data = compas.json_load(str(export(path, "compas", tmp_path / "plan.compas.json")))
    assert data["format"] == "drystack.compas/1"
    assert data["sequence"] == [s.stone for s in plan.steps]
    assert len(data["stones"]) == len(plan.steps)
    for k, (record, step) in enumerate(zip(data["stones"], plan.steps)):
        stone = plan.stones[step.stone]
        mesh, frame = record["mesh"], record["frame"]
        assert isinstance(mesh, Mesh) and isinstance(frame, Frame)
        assert np.allclose(list(frame.point), step.pose.position, atol=1e-12)
        w, x, y, z = frame.quaternion  # COMPAS orders w first
        assert abs(abs(np.dot([x, y, z, w], step.pose.quat_xyzw)) - 1.0) < 1e-9
        placed = mesh.transformed(Transformation.from_frame(frame))
        assert sorted(placed.vertices()) == list(range(len(stone.vertices)))
        xyz = placed.vertices_attributes("xyz", keys=range(len(stone.vertices)))
        assert np.allclose(xyz, step.pose.apply(stone.vertices), atol=1e-9)
        assert mesh.number_of_faces() == len(stone.faces)
        a = mesh.attributes
        assert (a["stone"], a["order"], a["course"], a["role"]) == (
            step.stone,
            k,
            step.course,
            step.role,
        )
        assert a["mass_kg"] == stone.mass_kg and a["friction"] == stone.friction


# -- URDF and SDF -----------------------------------------------------------------------------


def test_urdf_world_loads_into_pybullet_where_planned_and_stands(plan_file, tmp_path):
    path, plan = plan_file
    out = export(path, "urdf", tmp_path / "urdf")
    world_file = json.loads((out / "world.json").read_text())
    assert world_file["format"] == "drystack.urdf-world/1"
    assert [r["stone"] for r in world_file["stones"]] == [s.stone for s in plan.steps]
    pb = pybullet()
    flags = pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_INITIALIZE_SAT_FEATURES
    with World(planned_physics(plan), ground=False) as world:
        c = world.client
        ground = pb.loadURDF(str(out / world_file["ground"]["urdf"]), physicsClientId=c)
        assert pb.getDynamicsInfo(ground, -1, physicsClientId=c)[0] == 0.0  # static
        bodies = []
        for row in world_file["stones"]:
            b = pb.loadURDF(
                str(out / row["urdf"]),
                row["position"],
                row["quat_xyzw"],
                flags=flags,
                physicsClientId=c,
            )
            stone = plan.stones[row["stone"]]
            mass, friction, inertia, inertial_pos = pb.getDynamicsInfo(b, -1, physicsClientId=c)[:4]
            assert mass == pytest.approx(stone.mass_kg, rel=1e-12)
            assert friction == pytest.approx(engine_friction(stone.friction), rel=1e-12)
            assert np.allclose(inertia, stone.inertia_kg_m2, rtol=1e-12)
            assert np.allclose(inertial_pos, 0.0)  # the inertia is about the CoM
            assert len(pb.getCollisionShapeData(b, -1, physicsClientId=c)) == len(stone.parts)
            bodies.append(b)
        assert_where_planned(world, plan, bodies)
        report = standing(world, plan, bodies)
    assert report.passed, report.max_displacement_m


def test_sdf_world_loads_into_pybullet_where_planned_and_stands(plan_file, tmp_path):
    path, plan = plan_file
    out = export(path, "sdf", tmp_path / "sdf")
    pb = pybullet()
    with World(planned_physics(plan), ground=False) as world:
        c = world.client
        ids = pb.loadSDF(str(out / "world.sdf"), physicsClientId=c)
        names = [pb.getBodyInfo(b, physicsClientId=c)[1].decode() for b in ids]
        assert names == ["ground", *[s.stone for s in plan.steps]]
        assert pb.getDynamicsInfo(ids[0], -1, physicsClientId=c)[0] == 0.0  # static
        bodies = list(ids[1:])
        for step, b in zip(plan.steps, bodies):
            stone = plan.stones[step.stone]
            mass, friction = pb.getDynamicsInfo(b, -1, physicsClientId=c)[:2]
            assert mass == pytest.approx(stone.mass_kg, rel=1e-12)
            assert friction == pytest.approx(engine_friction(stone.friction), rel=1e-12)
        assert_where_planned(world, plan, bodies)
        # PyBullet's SDF reader builds hulls with Bullet's ~1 mm collision margin (it has no
        # SAT-features flag), so the stones ride ~2 mm higher per course: still within verify's
        # tolerance; and it guesses the inertia from the bounding box (see exports/worlds.py).
        report = standing(world, plan, bodies)
    assert report.passed, report.max_displacement_m


def test_urdf_and_sdf_files_say_what_each_stone_is(tower, tmp_path):
    path, plan = tower
    out = export(path, "sdf", tmp_path / "sdf")
    text = (out / "world.sdf").read_text()
    stone = plan.stones["s1"]
    assert f"<mass>{stone.mass_kg!r}</mass>" in text and f"<mu>{stone.friction!r}</mu>" in text
    assert f"<ixx>{stone.inertia_kg_m2[0]!r}</ixx>" in text
    urdf = (export(path, "urdf", tmp_path / "urdf") / "stones" / "s1.urdf").read_text()
    assert f'<mass value="{stone.mass_kg!r}"/>' in urdf and 'filename="../meshes/s1.obj"' in urdf


# -- The robot's sequence ---------------------------------------------------------------------


def _check_sequence(seq: dict, plan: Plan) -> None:
    assert seq["format"] == "drystack.sequence/1" and seq["quaternion_order"] == "xyzw"
    assert [r["stone"] for r in seq["steps"]] == [s.stone for s in plan.steps]
    pickup = np.array(seq["pickup"]["position"][:2])
    lift = seq["release_height_m"]
    for row, step in zip(seq["steps"], plan.steps):
        poses = {k: Pose.from_json(v) for k, v in row.items() if isinstance(v, dict)}
        for k, v in row.items():
            if isinstance(v, dict):
                assert abs(np.linalg.norm(v["quat_xyzw"]) - 1.0) < 1e-9, k
        assert np.allclose(poses["pick"].p[:2], pickup)
        assert translation_distance(poses["planned"], step.pose) < 1e-12
        assert np.allclose(poses["stone_place"].p, step.pose.p + [0, 0, lift])
        # top-down: the fingers point straight down at the grasp and at the release
        for k in ("grasp", "place"):
            assert np.allclose(poses[k].rotation.apply([0, 0, 1]), [0, 0, -1], atol=1e-9)
        # the hand holds the stone as it grasped it, from the pick-up area to the release
        held = poses["pick"].inverse().multiply(poses["grasp"])
        carried = poses["stone_place"].inverse().multiply(poses["place"])
        assert translation_distance(held, carried) < 1e-9 and rotation_angle(held, carried) < 1e-7
        for k, below in (
            ("pick_approach", "grasp"),
            ("place_approach", "place"),
            ("retreat", "place"),
        ):
            assert np.allclose(poses[k].p - poses[below].p, [0, 0, row["lift_m"]])
        assert 0 <= row["close_width_m"] < row["open_width_m"] <= 0.08


def test_sequence_lists_pick_grasp_place_for_every_step(plan_file, tmp_path):
    path, plan = plan_file
    seq_path = export(path, "sequence", tmp_path / "sequence.json")
    _check_sequence(json.loads(seq_path.read_text()), plan)


def _replay(seq_path: Path, out: Path) -> list[dict]:
    assert main(["execute", str(seq_path), "--arm", "--trials", "1", "--out", str(out)]) == 0
    report = json.loads((out / "execution.json").read_text())
    assert report["errors"]["placement_translation_sd_m"] == 0.0  # the program is followed
    return report["trial_results"][0]["steps"]


def test_execute_arm_replays_a_towers_sequence(tower, tmp_path):
    path, plan = tower
    steps = _replay(export(path, "sequence", tmp_path / "sequence.json"), tmp_path / "run")
    assert [s["stone"] for s in steps] == [s.stone for s in plan.steps]
    assert all(s["outcome"] == "success" and s["displacement_m"] < 0.003 for s in steps)


@pytest.mark.slow
def test_execute_arm_replays_the_demo_walls_sequence(wall, tmp_path):
    path, plan = wall
    steps = _replay(export(path, "sequence", tmp_path / "sequence.json"), tmp_path / "run")
    assert [s["stone"] for s in steps] == [s.stone for s in plan.steps]
    # The simulated Panda disturbs a wall of irregular stones as it works beside it (drystack
    # execute --arm with no error at all leaves 3 of these 12 placements a success); the first
    # placements, on open ground, go as programmed.
    assert [s["outcome"] for s in steps[:2]] == ["success", "success"]


def test_a_sequence_that_does_not_match_its_plan_is_refused_in_one_line(tower, tmp_path, capsys):
    path, _ = tower
    seq_path = export(path, "sequence", tmp_path / "sequence.json")
    capsys.readouterr()
    assert main(["execute", str(seq_path), "--trials", "1"]) == 2
    assert "add --arm" in capsys.readouterr().err
    data = json.loads(seq_path.read_text())
    data["steps"][1]["planned"]["position"][0] += 0.01
    seq_path.write_text(json.dumps(data))
    assert main(["execute", str(seq_path), "--arm", "--trials", "1"]) == 2
    err = capsys.readouterr().err
    assert "step #1" in err and "not the plan's" in err and len(err.strip().splitlines()) == 1


# -- Errors and optional packages -------------------------------------------------------------


def test_export_refuses_in_one_line(tower, tmp_path, capsys):
    path, plan = tower
    (tmp_path / "file").write_text("")
    assert main(["export", str(path), "--format", "urdf", "--out", str(tmp_path / "file")]) == 2
    assert "a urdf world is written to a folder" in capsys.readouterr().err
    empty = save_plan(
        Plan({"type": "tower"}, plan.stones, [], seed=0), tmp_path / "e" / "plan.json"
    )
    assert main(["export", str(empty), "--format", "sdf", "--out", str(tmp_path / "sdf")]) == 2
    assert "no steps" in capsys.readouterr().err


def test_without_compas_or_rerun_the_command_says_what_to_install(
    tower, tmp_path, capsys, monkeypatch
):
    path, _ = tower
    monkeypatch.setitem(sys.modules, "compas", None)  # import compas now raises ImportError
    monkeypatch.setitem(sys.modules, "rerun", None)
    out = tmp_path / "x.json"
    assert main(["export", str(path), "--format", "compas", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install 'drystack[compas]'" in err
    assert not out.exists()
    run = tmp_path / "run.rrd"
    assert (
        main(["wall", "--generate", "shale:2", "--record", str(run), "--out", str(tmp_path / "w")])
        == 2
    )
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "pip install 'drystack[rerun]'" in err
    assert not run.exists() and not (tmp_path / "w").exists()  # said before planning


# -- The Rerun recording ----------------------------------------------------------------------


def test_recording_of_a_plan_reads_back(tower, tmp_path):
    from rerun.chunk import RrdReader

    from drystack.cli import write_outputs

    _, plan = tower
    paths = write_outputs(
        plan, tmp_path / "out", "tower", gif=False, record=str(tmp_path / "run.rrd")
    )
    assert paths["record"] == tmp_path / "run.rrd" and paths["record"].stat().st_size > 0
    batches: dict[str, list] = {}
    for chunk in RrdReader(paths["record"]).stream():
        batches.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())

    def column(entity: str, name: str) -> list:
        return [v for b in batches[entity] for v in b.column(name).to_pylist()]

    for k, step in enumerate(plan.steps):
        entity = f"/world/stones/{step.stone}"
        assert column(entity, "placement") == [k + 1]
        assert np.allclose(column(entity, "Transform3D:translation")[0], [step.pose.position])
        assert np.allclose(column(entity, "Transform3D:quaternion")[0], [step.pose.quat_xyzw])
        vertices = column(f"{entity}/mesh", "Mesh3D:vertex_positions")[0]
        assert np.allclose(vertices, plan.stones[step.stone].vertices, atol=1e-7)  # float32
    assert column("/plan/height_m", "placement") == [1, 2, 3]
    heights = [v[0] for v in column("/plan/height_m", "Scalars:scalars")]
    assert heights == pytest.approx([0.02, 0.04, 0.06], abs=1e-6)
    assert column("/world/chosen", "placement") == [1, 2, 3]
    assert "s2, course 3, tower" in column("/plan/log", "TextLog:text")[2][0]
