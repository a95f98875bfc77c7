"""``drystack detect`` on point-cloud files and ``drystack bench perception``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from drystack.cli import main
from drystack.geometry import Pose, rotation_angle, translation_distance
from drystack.perception.camera import (
    EXACT_POSES,
    NOISE_FREE,
    View,
    ViewPlan,
    WristCamera,
    simulate_views,
)
from drystack.perception.clouds import _write_ply, load_views, write_views


@pytest.fixture(scope="module")
def capture(tmp_path_factory, shale_stones):
    """Noise-free views of a shale stone written as PLY files, and its mesh as an OBJ."""
    stone = shale_stones[1]
    folder = tmp_path_factory.mktemp("capture")
    truth = Pose.from_arrays([0.0, 0.01, -stone.vertices[:, 2].min()], [0, 0, 0.5, 0.866])
    with WristCamera() as cam:
        cam.place(stone, truth)
        views = simulate_views(
            cam,
            ViewPlan(views=4).poses([0.0, 0.01, 0.0]),
            np.random.default_rng(0),
            NOISE_FREE,
            EXACT_POSES,
        )
    clouds = write_views(views, folder)
    mesh = folder / "stone.obj"
    stone.mesh.export(mesh)
    return folder, clouds, mesh, truth, views


def _detect(folder, clouds, mesh, *extra):
    return main(
        [
            "detect",
            "--clouds",
            *map(str, clouds),
            "--camera-poses",
            str(folder / "camera_poses.json"),
            "--stone",
            str(mesh),
            *extra,
        ]
    )


def test_written_views_read_back_the_same(capture):
    folder, clouds, _, _, views = capture
    back = load_views(clouds, folder / "camera_poses.json")
    for a, b in zip(views, back):
        assert np.abs(a.points - b.points).max() < 1e-9
        assert a.camera_pose == b.camera_pose
        assert b.colors is not None


def test_detect_prints_and_writes_the_pose(capture, capsys):
    folder, clouds, mesh, truth, _ = capture
    out = folder / "result.json"
    assert _detect(folder, clouds, mesh, "--out", str(out)) == 0
    text = capsys.readouterr().out
    assert "position" in text and "quat_xyzw" in text and "trustworthy" in text
    data = json.loads(out.read_text())
    assert data["format"] == "drystack.detection/1" and data["trustworthy"] is True
    found = Pose.from_json(data)
    # the mesh file's frame is the stone frame here (the mesh was exported from it)
    assert np.degrees(rotation_angle(found, truth)) < 0.5
    assert translation_distance(found, truth) < 0.0005
    assert _detect(folder, clouds, mesh, "--out", str(out), "--json") == 0
    assert json.loads(capsys.readouterr().out)["position"] == data["position"]


def _error(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "Traceback" not in err
    assert "\n" not in err, err
    return err


def test_detect_bad_input_gives_one_line_errors(capture, tmp_path, capsys):
    folder, clouds, mesh, _, views = capture
    poses = folder / "camera_poses.json"
    # a missing cloud
    assert _detect(folder, [tmp_path / "missing.ply"], mesh) == 2
    assert "missing.ply" in _error(capsys)
    # an empty cloud
    (tmp_path / "camera_poses.json").write_text(poses.read_text())
    empty = tmp_path / "view0.ply"
    empty.write_bytes(b"")
    assert _detect(tmp_path, [empty], mesh) == 2
    err = _error(capsys)
    assert "view0.ply" in err and "empty" in err
    # a well-formed PLY with no points
    (tmp_path / "view1.ply").write_text(
        "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
        "property float z\nend_header\n"
    )
    assert _detect(tmp_path, [tmp_path / "view1.ply"], mesh) == 2
    assert "empty" in _error(capsys)
    # no table: a cloud cropped to the stone
    on_stone = views[2].world_points()[:, 2] > 0.003
    _write_ply(tmp_path / "view2.ply", views[2].points[on_stone], None)
    assert _detect(tmp_path, [tmp_path / "view2.ply"], mesh) == 2
    assert "no table plane found" in _error(capsys)
    # a stone not in view: a bare table
    xy = np.random.default_rng(0).uniform(-0.15, 0.15, (30000, 2))
    table = np.hstack([xy, np.zeros((30000, 1))])
    _write_ply(tmp_path / "view3.ply", views[3].camera_pose.inverse().apply(table), None)
    assert _detect(tmp_path, [tmp_path / "view3.ply"], mesh) == 2
    assert "is the stone in view" in _error(capsys)
    # millimetres
    _write_ply(tmp_path / "view0.ply", views[0].points * 1000, None)
    assert _detect(tmp_path, [tmp_path / "view0.ply"], mesh) == 2
    assert "--cloud-scale 0.001" in _error(capsys)
    # a pose file that does not match
    _write_ply(tmp_path / "extra.ply", views[0].points, None)
    assert _detect(folder, clouds[:2] + [tmp_path / "extra.ply"], mesh) == 2
    assert "no pose for cloud 'extra.ply'" in _error(capsys)
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps([{"position": [0, 0, 0], "quat_xyzw": [0, 0, 0, 1]}]))
    assert (
        main(
            [
                "detect",
                "--clouds",
                *map(str, clouds),
                "--camera-poses",
                str(bare),
                "--stone",
                str(mesh),
            ]
        )
        == 2
    )
    assert "1 camera poses for 4 point clouds" in _error(capsys)
    bad = tmp_path / "bad.json"
    bad.write_text('{"poses": [{"position": [0, 0], "quat_xyzw": [0, 0, 0, 1]}]}')
    assert (
        main(
            ["detect", "--clouds", str(clouds[0]), "--camera-poses", str(bad), "--stone", str(mesh)]
        )
        == 2
    )
    assert "pose #0" in _error(capsys)
    bad.write_text("{not json")
    assert (
        main(
            ["detect", "--clouds", str(clouds[0]), "--camera-poses", str(bad), "--stone", str(mesh)]
        )
        == 2
    )
    assert "bad.json" in _error(capsys)
    # an unsupported format
    (tmp_path / "view.xyz").write_text("0 0 0\n")
    assert _detect(tmp_path, [tmp_path / "view.xyz"], mesh) == 2
    assert "PLY or PCD" in _error(capsys)


def test_detect_flags_an_untrustworthy_match_with_status_1(capture, tmp_path, capsys, shale_stones):
    folder, clouds, _, _, _ = capture
    other = tmp_path / "other.obj"
    shale_stones[6].mesh.export(other)
    assert _detect(folder, clouds, other, "--out", str(tmp_path / "r.json")) == 1
    assert "no" in capsys.readouterr().out
    assert json.loads((tmp_path / "r.json").read_text())["trustworthy"] is False


def test_bench_perception_reports_each_kind(capsys):
    code = main(
        [
            "bench",
            "perception",
            "--generate",
            "shale:1,block:1",
            "--trials",
            "1",
            "--views",
            "4",
            "--json",
        ]
    )
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    assert set(data["kinds"]) == {"shale", "block"}
    for summary in data["kinds"].values():
        assert summary["trials"] == 1 and 0.0 <= summary["success_rate"] <= 1.0
        assert summary["seconds_per_detection"] > 0
    assert len(data["trials"]) == 2 and data["config"]["view_plan"]["views"] == 4


def _table_only(camera_pose: Pose) -> np.ndarray:
    """Camera-frame points of a bare table (the plane z = 0, 30 cm square, 4 mm pitch) seen
    from ``camera_pose``: a view with no stone in it."""
    g = np.arange(-0.15, 0.15, 0.004)
    x, y = np.meshgrid(g, g)
    world = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    return camera_pose.inverse().apply(world)


def test_view_names_carry_into_messages(capture, tmp_path, capsys, shale_stones):
    from drystack.errors import DrystackError
    from drystack.perception.pipeline import PerceptionConfig, detect_pose, stone_cluster

    folder, clouds, mesh, _, views = capture
    # the pipeline names the view it could not use, by the name the view carries
    bare = View(_table_only(views[0].camera_pose), views[0].camera_pose, name="left.ply")
    with pytest.raises(DrystackError, match=r"^left\.ply: nothing stands on the table"):
        stone_cluster(bare, PerceptionConfig())
    with pytest.raises(DrystackError, match=r"^left\.ply: the point cloud is empty"):
        stone_cluster(View(np.zeros((0, 3)), Pose(), name="left.ply"), PerceptionConfig())

    # from files: each view is named by its file, and the bare one (third of five) is the
    # one skipped, by that name, while the others are used
    paths = write_views(views, tmp_path)
    left = tmp_path / "left.ply"
    _write_ply(left, bare.points, None)
    poses = json.loads((tmp_path / "camera_poses.json").read_text())
    poses["poses"].append({"cloud": "left.ply", **views[0].camera_pose.to_json()})
    (tmp_path / "camera_poses.json").write_text(json.dumps(poses))
    order = [*paths[:2], left, *paths[2:]]
    loaded = load_views(order, tmp_path / "camera_poses.json")
    assert [v.name for v in loaded] == [str(p) for p in order]
    result = detect_pose(loaded, shale_stones[1])
    skipped = [r for r in result.reasons if r.startswith("view skipped")]
    assert len(skipped) == 1, result.reasons
    assert skipped[0].startswith(f"view skipped: {left}: nothing stands on the table")
    assert str(left) not in (*result.views_used, *result.views_rejected)
    assert set(result.views_used) | set(result.views_rejected) == {str(p) for p in paths}
    assert result.trustworthy

    # and the command says which file it was, in its one-line error
    assert _detect(tmp_path, [left], mesh) == 2
    err = _error(capsys)
    assert f"{left}: nothing stands on the table" in err
