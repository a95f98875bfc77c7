"""The detection pipeline: table removal, merging, registration, the flip guard, trust."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from drystack.errors import DrystackError
from drystack.geometry import Pose, rotation_angle, translation_distance
from drystack.perception.camera import (
    EXACT_POSES,
    NOISE_FREE,
    View,
    ViewPlan,
    WristCamera,
    resting_pose,
    simulate_views,
)
from drystack.perception.pipeline import (
    PerceptionConfig,
    SurfaceDistance,
    detect_pose,
    merge_views,
    register_model,
    stone_cluster,
    stone_model,
    symmetry_turns,
)
from drystack.physics import World
from drystack.stonegen import generate_mesh
from drystack.stones import stone_from_mesh

CONFIG = PerceptionConfig()


def _scene(stone, seed, noisy):
    """Views of ``stone`` resting on the table: (truth, views)."""
    rng = np.random.default_rng(seed)
    with World() as world:
        truth = resting_pose(world, stone, rng, (0.01, -0.015))
    with WristCamera() as cam:
        cam.place(stone, truth)
        poses = ViewPlan(azimuth_rad=0.4).poses([0.01, -0.015, 0.0])
        if noisy:
            views = simulate_views(cam, poses, rng)
        else:
            views = simulate_views(cam, poses, rng, NOISE_FREE, EXACT_POSES)
    return truth, views


@pytest.fixture(scope="module")
def shale(shale_stones):
    return shale_stones[2]


@pytest.fixture(scope="module")
def clean_scene(shale):
    return _scene(shale, 3, noisy=False)


@pytest.fixture(scope="module")
def block():
    """A near-symmetric stone: a chipped box, which matches almost as well half a turn off."""
    return stone_from_mesh(generate_mesh("block", 2, 1), "block-001")


def test_table_removal_keeps_only_the_stone(clean_scene, shale):
    truth, views = clean_scene
    cl = stone_cluster(views[0], CONFIG)
    # the table: the plane z = 0 seen from above
    assert np.degrees(np.arccos(cl.table.normal[2])) < 0.05
    assert abs(cl.table.offset_m) < 1e-4
    assert cl.table.inlier_fraction > 0.5
    # every kept point lies on the stone (within voxel averaging), none on the table
    d = SurfaceDistance(shale)(truth.inverse().apply(cl.points))
    assert np.percentile(d, 99) < 0.001
    assert cl.points[:, 2].min() > CONFIG.above_table_m - 1e-6
    assert len(cl.points) > 500
    # normals point toward the camera
    to_cam = views[0].camera_pose.p - cl.points
    assert np.mean(np.sum(cl.normals * to_cam, axis=1) > 0) > 0.99


def test_merging_noise_free_views_changes_nothing(clean_scene):
    _, views = clean_scene
    clusters = [stone_cluster(v, CONFIG) for v in views]
    points, normals, used, rejected = merge_views(clusters, CONFIG)
    assert len(used) == len(views) and not rejected
    raw = np.vstack([c.points for c in clusters])
    assert points.shape == raw.shape == normals.shape
    assert np.abs(points - raw).max() < 3e-4


def test_known_pose_from_noise_free_views(clean_scene, shale):
    truth, views = clean_scene
    res = detect_pose(views, shale, CONFIG)
    assert np.degrees(rotation_angle(res.pose, truth)) < 0.5
    assert translation_distance(res.pose, truth) < 0.0005
    assert res.trustworthy and res.fitness > 0.95 and res.rmse_m < 0.0005
    assert len(res.views_used) == 6
    # same input, same answer, bit for bit (Open3D runs on one thread)
    again = detect_pose(views, stone_model(shale, CONFIG), CONFIG)
    assert again.pose == res.pose


def test_pose_from_noisy_views_within_a_few_mm(shale):
    truth, views = _scene(shale, 5, noisy=True)
    res = detect_pose(views, shale, CONFIG)
    assert np.degrees(rotation_angle(res.pose, truth)) < 2.0
    assert translation_distance(res.pose, truth) < 0.004
    assert res.trustworthy


def test_symmetry_turns_of_a_square_section_add_quarter_turns():
    box = stone_from_mesh(trimesh.creation.box([0.09, 0.05, 0.048]), "square")
    slab = stone_from_mesh(trimesh.creation.box([0.09, 0.06, 0.03]), "slab")
    assert sorted(symmetry_turns(slab)) == ["flip-x", "flip-y", "flip-z"]
    turns = symmetry_turns(box)
    assert len(turns) == 7 and "quarter-x+" in turns
    for t in turns.values():
        assert np.allclose(t @ t.T, np.eye(3)) and np.isclose(np.linalg.det(t), 1.0)
        # each turn maps the box onto itself
        assert np.allclose(
            np.sort(np.abs(box.vertices @ t.T), axis=0),
            np.sort(np.abs(box.vertices), axis=0),
            atol=2e-3,
        )


def test_flip_guard_recovers_a_near_symmetric_stone_started_half_a_turn_off(block):
    truth, views = _scene(block, 7, noisy=False)
    clusters = [stone_cluster(v, CONFIG) for v in views]
    points, normals, _, _ = merge_views(clusters, CONFIG)
    model = stone_model(block, CONFIG)
    flipped = Pose.from_rotation(truth.p, truth.rotation * _half_turn(0))
    candidates = register_model(points, normals, model, CONFIG, initial_pose=flipped)
    start = next(c for c in candidates if c.origin == "start")
    # ICP alone stays in the flipped minimum, and it fits nearly as well ...
    assert np.degrees(rotation_angle(start.pose, truth)) > 170
    assert start.fitness > 0.8
    # ... but the guard's rescoring picks the true pose
    best = candidates[0]
    assert best.origin.startswith("flip")
    assert np.degrees(rotation_angle(best.pose, truth)) < 1.0
    assert best.fitness > start.fitness


def _half_turn(axis: int):
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(np.pi * np.eye(3)[axis])


def test_the_wrong_stone_is_not_trustworthy(clean_scene, shale_stones):
    _, views = clean_scene
    other = shale_stones[5]
    res = detect_pose(views, other, CONFIG)
    assert not res.trustworthy
    assert any("fitness" in r or "RMSE" in r for r in res.reasons)


def test_bad_views_give_clear_messages(clean_scene, shale):
    _, views = clean_scene
    cam = views[0].camera_pose
    with pytest.raises(DrystackError, match="empty"):
        stone_cluster(View(np.zeros((0, 3)), cam, name="a.ply"), CONFIG)
    # only the stone, no table around it
    rng = np.random.default_rng(0)
    blob = rng.normal(size=(5000, 3)) * 0.02 + [0, 0, 0.4]
    with pytest.raises(DrystackError, match=r"b\.ply: no table plane found"):
        stone_cluster(View(blob, cam, name="b.ply"), CONFIG)
    # a bare table
    xy = rng.uniform(-0.1, 0.1, size=(20000, 2))
    table = np.hstack([xy, np.full((20000, 1), 0.4)])
    with pytest.raises(DrystackError, match=r"c\.ply: nothing stands on the table.*in view"):
        stone_cluster(View(table, cam, name="c.ply"), CONFIG)
    # a view without the stone is skipped when others have it
    bare = View(cam.inverse().apply(np.hstack([xy, np.zeros((20000, 1))])), cam, name="bare")
    res = detect_pose([bare, *views[1:]], shale, CONFIG)
    assert "bare" not in res.views_used
    assert any(r.startswith("view skipped: bare") for r in res.reasons)
    with pytest.raises(DrystackError, match="no views"):
        detect_pose([], shale, CONFIG)
