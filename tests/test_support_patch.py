"""The geometric support patch: exact answers on boxes and wedges, a dense reference on shale."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation
from test_features import settle, wedge

from drystack.features import pose_features
from drystack.geometry import Pose, support_polygon
from drystack.physics import World
from drystack.stones import stone_from_mesh
from drystack.support import SupportConfig, support_patch, surface_mesh, surface_samples

GAP = SupportConfig().gap_m


def box(x, y, z, name):
    return stone_from_mesh(trimesh.creation.box([x, y, z]), name)


def test_box_face_down_on_the_ground_has_its_face_area_and_normal_up():
    b = box(0.06, 0.04, 0.02, "box")
    patch = support_patch(b, Pose((0.1, -0.2, 0.01)), [], ground=0)
    assert patch.area_m2 == pytest.approx(0.06 * 0.04, rel=1e-4)
    assert np.allclose(patch.polygon.normal, [0, 0, 1], atol=1e-3)
    assert np.allclose(patch.polygon.centroid[:2], [0.1, -0.2], atol=1e-3)
    assert patch.bodies == {0}


def test_box_half_over_the_edge_of_a_box_has_the_overlap_area():
    base, top = box(0.06, 0.04, 0.02, "base"), box(0.06, 0.04, 0.02, "top")
    structure = [(7, base, Pose((0, 0, 0.01)))]
    patch = support_patch(top, Pose((0.03, 0, 0.03)), structure, ground=1)
    # the overlap is 3 x 4 cm; points up to the gap beyond the base's edge also count
    assert 0.03 * 0.04 <= patch.area_m2 <= (0.03 + GAP) * 0.04 + 1e-9
    assert patch.bodies == {7}
    assert np.allclose(patch.polygon.normal, [0, 0, 1], atol=5e-3)
    assert patch.polygon.centroid[0] == pytest.approx(0.015, abs=1e-3)


def test_a_box_just_above_the_gap_has_no_patch_and_a_bad_method_is_named():
    b = box(0.06, 0.04, 0.02, "box")
    assert support_patch(b, Pose((0, 0, 0.01 + 1.5 * GAP)), [], ground=0).polygon is None
    with pytest.raises(ValueError, match="unknown support method 'mesh'"):
        SupportConfig(method="mesh")
    with pytest.raises(ValueError, match="gap_m must be positive"):
        SupportConfig(gap_m=0.0)


def slope_face(stone):
    """(unit outward normal (3,), offset c of its plane n.x = c, area) of the wedge's slope."""
    mesh = surface_mesh(stone, "mesh")
    normals = mesh.face_normals
    # the slope is the one face direction not along the wedge's outline or extrusion: the
    # normals in the file's frame (where those are the axes) are n_file = R n, rows n @ R.T
    to_file = stone.file_from_stone[:3, :3]
    off = np.all(np.abs(normals @ to_file.T).max(axis=1, keepdims=True) < 0.999, axis=1)
    n = normals[off][0]
    same = np.all(np.isclose(normals, n, atol=1e-9), axis=1)
    return n, float(mesh.triangles_center[same][0] @ n), float(mesh.area_faces[same].sum())


def test_wedge_on_its_slope_on_the_ground_and_on_a_matching_wedge():
    w = stone_from_mesh(wedge(), "wedge")
    n, c, area = slope_face(w)
    assert area == pytest.approx(0.05 * np.hypot(0.08, 0.03), rel=1e-6)
    rot, _ = Rotation.align_vectors([[0, 0, -1]], [n])
    pose = Pose.from_rotation([0, 0, -rot.apply(w.vertices)[:, 2].min()], rot)
    patch = support_patch(w, pose, [], ground=0)
    # the low end's face meets the slope at 90 - 20.6 deg: within the gap for a little more
    beyond = 0.05 * GAP / np.tan(np.pi / 2 - np.arctan(0.03 / 0.08))
    assert area <= patch.area_m2 <= area + beyond + 1e-9
    assert np.allclose(patch.polygon.normal, [0, 0, 1], atol=1e-3)

    # a second wedge turned half a turn about the slope's rise direction, its slope on the
    # first one's: the patch is the whole slope, tilted as the slope is
    width = w.file_from_stone[:3, :3].T @ [0, 1, 0]  # wedge() extrudes along the file's y
    u = np.cross(n, width)
    flip = Rotation.from_rotvec(np.pi * u / np.linalg.norm(u))
    above = Pose.from_rotation(2 * c * n, flip)
    patch = support_patch(w, above, [(3, w, Pose((0, 0, 0)))], ground=None)
    assert patch.area_m2 == pytest.approx(area, rel=0.01)
    assert abs(patch.polygon.normal @ n) == pytest.approx(1.0, abs=1e-4)
    assert patch.bodies == {3}


def test_samples_are_seeded_and_the_patch_is_repeatable():
    mesh = trimesh.creation.box([0.06, 0.04, 0.02])
    assert np.array_equal(surface_samples(mesh, 500), surface_samples(mesh, 500))
    b = box(0.06, 0.04, 0.02, "box")
    pose = Pose((0, 0, 0.0102), Rotation.from_euler("x", 0.01).as_quat())
    a, c = support_patch(b, pose, [], ground=0), support_patch(b, pose, [], ground=0)
    assert a.area_m2 == c.area_m2 and np.array_equal(a.points, c.points)


def dense_reference(stone, pose, other, other_pose, gap, n=200_000):
    """The stone's surface points within ``gap`` of the other's, both sampled finely (no
    triangles: nearest-sample distances), as a support polygon."""
    mine = pose.apply(surface_samples(surface_mesh(stone, "collision"), n, seed=1))
    theirs = other_pose.apply(surface_samples(surface_mesh(other, "collision"), n, seed=2))
    d, _ = cKDTree(theirs).query(mine, distance_upper_bound=2 * gap)
    return support_polygon(mine[d <= gap])


@pytest.mark.parametrize("pair", [(0, 1), (0, 5), (1, 3)])
def test_shale_on_shale_matches_a_dense_reference(shale_stones, pair):
    lower, upper = (shale_stones[i] for i in pair)
    with World() as w:
        b = w.add_stone(lower, Pose((0, 0, 0.0)), static=True)
        # rest the lower stone flat on the ground, then drop the upper one on it
        z = w.pose(b).apply(lower.vertices)[:, 2].min()
        w.set_pose(b, Pose((0, 0, -z + 0.0005)))
        top = w.pose(b).apply(lower.vertices)[:, 2].max()
        fp = settle(w, upper, Pose((0.0, 0.0, top - upper.vertices[:, 2].min() + 0.003)))
        patch = support_patch(upper, fp.pose, [(b, lower, w.pose(b))], ground=w.ground)
        ref = dense_reference(upper, fp.pose, lower, w.pose(b), GAP)
        feats = pose_features(
            upper, fp, ground=w.ground, support=SupportConfig(method="geometric"), world=w
        )
    assert ref is not None and ref.area > 1e-4  # a real patch, > 1 cm^2
    assert patch.area_m2 == pytest.approx(ref.area, rel=0.15)
    assert np.degrees(np.arccos(min(1.0, abs(patch.polygon.normal @ ref.normal)))) < 3.0
    assert np.linalg.norm(patch.polygon.centroid - ref.centroid) < 0.003
    assert feats.support_area_m2 == patch.area_m2
