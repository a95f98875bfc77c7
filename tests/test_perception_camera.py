"""The simulated wrist camera: intrinsics, rendering, back-projection, noise and pose error."""

from __future__ import annotations

import numpy as np
import pytest

from drystack.geometry import Pose
from drystack.perception.camera import (
    NOISE_FREE,
    DepthNoise,
    Intrinsics,
    PoseError,
    ViewPlan,
    WristCamera,
    depth_to_points,
    look_at,
)
from drystack.perception.pipeline import SurfaceDistance


@pytest.fixture(scope="module")
def camera():
    with WristCamera() as cam:
        yield cam


def test_intrinsics_default_like_a_realsense():
    k = Intrinsics()
    assert (k.width_px, k.height_px) == (640, 480)
    m = k.matrix()
    assert m.shape == (3, 3) and m[0, 0] == m[1, 1] > 0 and m[2, 2] == 1.0
    assert Intrinsics.from_matrix(m, 640, 480) == k
    # a point on the optical axis lands on the principal point
    assert np.allclose(k.project([[0.0, 0.0, 0.5]]), [[k.cx_px, k.cy_px]])


def test_look_at_is_an_optical_frame():
    pose = look_at([0.3, 0.0, 0.4], [0.0, 0.0, 0.0])
    r = pose.rotation.as_matrix()
    z = r[:, 2]
    assert np.allclose(z, -np.array([0.3, 0.0, 0.4]) / 0.5)  # z along the view
    assert r[2, 1] < 0  # image "down" (y) points down in the world
    assert np.isclose(np.linalg.det(r), 1.0)


def test_plane_at_known_distance_comes_back_at_that_distance(camera):
    camera.place(None)
    down = look_at([0.05, -0.02, 0.4], [0.05, -0.02, 0.0], up=(0.0, 1.0, 0.0))
    frame = camera.render(down)
    assert frame.depth_m.shape == (480, 640) and frame.color.shape == (480, 640, 3)
    assert np.all(frame.depth_m > 0)
    assert np.allclose(frame.depth_m, 0.4, atol=2e-6)
    # Oblique views: every back-projected pixel lies on the table plane z = 0. A one-row error
    # in the pixel-centre convention puts the points ~0.5 mm off the plane.
    for pose in ViewPlan(views=3).poses():
        frame = camera.render(pose)
        pts, _ = depth_to_points(frame.depth_m, camera.intrinsics)
        assert len(pts) == 640 * 480
        world = pose.apply(pts)
        assert np.abs(world[:, 2]).max() < 5e-6


def test_rendered_stone_points_lie_on_its_surface(camera, shale_stones):
    stone = shale_stones[0]
    truth = Pose.from_arrays([0.01, -0.005, -stone.vertices[:, 2].min()], [0, 0, 0.3, 0.954])
    camera.place(stone, truth)
    pose = ViewPlan(views=4).poses([0.01, -0.005, 0.0])[1]
    frame = camera.render(pose)
    body = camera.body_of(stone)
    on_stone = frame.segmentation == body
    assert on_stone.sum() > 2000
    depth = np.where(on_stone, frame.depth_m, 0.0)
    pts, cols = depth_to_points(depth, camera.intrinsics, frame.color)
    assert cols is not None and cols.shape == pts.shape and 0 <= cols.min() <= cols.max() <= 1
    d = SurfaceDistance(stone)(truth.inverse().apply(pose.apply(pts)))
    assert np.percentile(d, 99) < 2e-5 and d.max() < 2e-4


def test_depth_noise_grows_with_depth_squared_and_is_quantised():
    noise = DepthNoise()
    assert np.isclose(noise.sigma_m(0.4), 0.001) and np.isclose(noise.sigma_m(0.8), 0.004)
    rng = np.random.default_rng(0)
    for depth, sigma in ((0.4, 0.001), (0.6, 0.00225)):
        noisy = noise.apply(np.full((200, 200), depth), rng)
        assert np.allclose(
            noisy / noise.depth_unit_m, np.round(noisy / noise.depth_unit_m), atol=1e-3
        )
        # quantisation adds unit^2 / 12 of variance
        expected = np.sqrt(sigma**2 + noise.depth_unit_m**2 / 12)
        assert abs(noisy.std() - expected) < 0.05 * expected
        assert abs(noisy.mean() - depth) < 2e-4
    out_of_range = noise.apply(np.array([[0.0, 0.05, 5.0]]), rng)
    assert np.all(out_of_range == 0)
    assert np.array_equal(NOISE_FREE.apply(np.array([[0.4123456]]), rng), [[np.float32(0.4123456)]])


def test_camera_pose_error_has_the_stated_size():
    err = PoseError()
    rng = np.random.default_rng(1)
    true = look_at([0.2, 0.1, 0.35], [0.0, 0.0, 0.0])
    shifts, turns = [], []
    for _ in range(2000):
        rep = err.apply(true, rng)
        shifts.append(np.linalg.norm(rep.p - true.p))
        turns.append((true.rotation.inv() * rep.rotation).magnitude())
    assert abs(np.sqrt(np.mean(np.square(shifts))) - 0.002) < 0.0001
    assert abs(np.degrees(np.sqrt(np.mean(np.square(turns)))) - 0.5) < 0.03


def test_depth_image_of_the_wrong_size_is_refused():
    with pytest.raises(ValueError, match="640x480"):
        depth_to_points(np.ones((10, 10)), Intrinsics())
