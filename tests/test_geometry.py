import numpy as np
from scipy.spatial.transform import Rotation

from drystack.geometry import (
    Pose,
    exact_matmul,
    reduce_hull,
    rotation_angle,
    support_polygon,
    symmetric_eigh3,
    translation_distance,
)


def test_pose_inverse_and_multiply_compose_to_identity():
    a = Pose.from_rotation([0.1, -0.2, 0.3], Rotation.from_euler("xyz", [10, 20, 30], degrees=True))
    ident = a.multiply(a.inverse())
    assert translation_distance(ident, Pose()) < 1e-12
    assert rotation_angle(ident, Pose()) < 1e-9


def test_rotation_angle_and_distance_agree_with_scipy_and_numpy():
    rng = np.random.default_rng(3)
    for k in range(300):
        a = Pose.from_rotation(rng.normal(size=3), Rotation.random(random_state=k))
        # small turns (down to 1e-6 rad), where a formula through arccos loses its digits, and
        # any turn up to a half turn
        turn = Rotation.from_rotvec(rng.normal(size=3) * 10 ** rng.uniform(-6, 0.5))
        b = Pose.from_rotation(rng.normal(size=3), turn * a.rotation)
        expected = (a.rotation.inv() * b.rotation).magnitude()
        assert abs(rotation_angle(a, b) - expected) < 1e-12
        assert abs(rotation_angle(a, b) - rotation_angle(b, a)) < 1e-12
        assert abs(translation_distance(a, b) - np.linalg.norm(a.p - b.p)) < 1e-12
    assert rotation_angle(a, a) == 0.0  # the products cancel exactly


def test_pose_json_round_trip_and_canonical_sign():
    p = Pose.from_arrays([1, 2, 3], [0, 0, 0, -1])
    assert p.quat_xyzw[3] == 1.0
    assert Pose.from_json(p.to_json()) == p


def test_support_polygon_of_a_square_has_its_area_and_normal():
    pts = np.array([[0, 0, 1], [0.1, 0, 1], [0.1, 0.05, 1], [0, 0.05, 1], [0.05, 0.02, 1]], float)
    poly = support_polygon(pts)
    assert abs(poly.area - 0.005) < 1e-12
    assert np.allclose(poly.normal, [0, 0, 1])


def test_support_polygon_of_a_tilted_square_keeps_its_area():
    rot = Rotation.from_euler("x", 30, degrees=True)
    pts = rot.apply(np.array([[0, 0, 0], [0.1, 0, 0], [0.1, 0.1, 0], [0, 0.1, 0]], float))
    poly = support_polygon(pts)
    assert abs(poly.area - 0.01) < 1e-12
    assert abs(poly.normal @ rot.apply([0, 0, 1]) - 1) < 1e-9


def test_support_polygon_degenerate_cases():
    assert support_polygon(np.zeros((0, 3))) is None
    assert support_polygon(np.array([[0, 0, 0], [1, 0, 0]], float)).area == 0.0
    assert support_polygon(np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], float)).area == 0.0


def test_reduce_hull_stays_within_tolerance():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(3000, 3)) * [0.05, 0.03, 0.02]
    kept = reduce_hull(pts, tolerance_m=0.0005)
    assert len(kept) < 400
    from scipy.spatial import ConvexHull

    h = ConvexHull(kept)
    outside = (pts @ h.equations[:, :3].T + h.equations[:, 3]).max(axis=1)
    assert outside.max() <= 0.0005 + 1e-12


def test_exact_matmul_is_the_matrix_product():
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(3, 7))
    assert np.allclose(exact_matmul(a, b), a @ b, rtol=0, atol=1e-14)
    assert exact_matmul(a, b).shape == (50, 7)
    u = rng.normal(size=2)
    outline = rng.normal(size=(9, 2))
    assert np.allclose(exact_matmul(outline, u[:, None])[:, 0], outline @ u, rtol=0, atol=1e-14)


def test_symmetric_eigh3_agrees_with_lapack():
    rng = np.random.default_rng(5)
    matrices = [m + m.T for m in rng.normal(size=(100, 3, 3))]
    matrices += [np.diag([3.0, 1.0, 2.0]), np.diag([2.0, 2.0, 1.0]), np.eye(3), np.zeros((3, 3))]
    for m in matrices:
        values, vectors = symmetric_eigh3(m)
        assert np.all(np.diff(values) >= 0)
        assert np.allclose(values, np.linalg.eigvalsh(m), rtol=0, atol=1e-12)
        assert np.allclose(vectors.T @ vectors, np.eye(3), rtol=0, atol=1e-13)
        assert np.allclose(vectors @ np.diag(values) @ vectors.T, m, rtol=0, atol=1e-12)
