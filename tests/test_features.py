import numpy as np
import pytest
import trimesh
from shapes import extruded

from drystack.feasible import FeasibleConfig, FeasiblePose, drop_and_settle
from drystack.features import (
    bed_area,
    pose_features,
    slopes_inward,
    support_margin,
    top_surface,
)
from drystack.geometry import Pose
from drystack.physics import World
from drystack.stones import stone_from_mesh

CONFIG = FeasibleConfig()


def settle(world, stone, start):
    body = world.body(stone)
    world.set_static(body, False)
    out = drop_and_settle(world, body, start, CONFIG, {})
    assert out.accepted, out.reason
    return FeasiblePose(
        stone.id,
        0,
        start,
        out.pose,
        out.contacts,
        out.touching,
        out.steps,
        out.kinetic_energy_j,
        0.0,
    )


def wedge(length=0.08, width=0.05, low=0.01, high=0.04):
    """A prism whose top rises from ``low`` to ``high`` along x: slope atan((high-low)/length)."""
    outline = [(0, 0), (length, 0), (length, high), (0, low)]
    m = extruded(outline, [(0, 1, 2), (0, 2, 3)], width)
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return m


def test_box_on_box_has_the_area_and_normal_of_its_base():
    base = stone_from_mesh(trimesh.creation.box([0.12, 0.12, 0.04]), "base")
    top = stone_from_mesh(trimesh.creation.box([0.06, 0.04, 0.02]), "top")
    with World() as w:
        b = w.add_stone(base, Pose((0, 0, 0.0205)), static=True)
        fp = settle(w, top, Pose((0, 0, 0.0525)))
        f = pose_features(top, fp, ground=w.ground, placed_com={b: w.pose(b).p})
    assert f.support_area_m2 == pytest.approx(0.06 * 0.04, rel=0.03)
    assert np.allclose(f.support_normal, [0, 0, 1], atol=1e-3)
    assert f.thrust_alignment == pytest.approx(1.0, abs=1e-3)
    assert f.interlocking == 1 and not f.touches_ground
    assert f.top_slope_rad == pytest.approx(0.0, abs=1e-3)
    # resting on its whole 6 x 4 cm base: the CoM is 2 cm inside the long edges
    assert f.support_margin_m == pytest.approx(0.02, abs=1e-3)


def test_support_margin_is_the_plumb_lines_distance_inside_the_support_seen_from_above():
    # a 6 x 4 cm rectangle of points at varied heights (seen from above: their heights do not
    # matter)
    rect = np.array(
        [[0, 0, 0.0], [0.06, 0, 0.01], [0.06, 0.04, 0.0], [0, 0.04, 0.02], [0.03, 0.02, 0]]
    )
    assert support_margin(rect, (0.03, 0.02, 0.05)) == pytest.approx(0.02)
    assert support_margin(rect, (0.05, 0.02, 0.05)) == pytest.approx(0.01)  # 1 cm from x = 0.06
    assert support_margin(rect, (0.07, 0.02, 0.05)) == pytest.approx(-0.01)  # outside: negative
    # a ridge (points on a line) or too few points span no area
    ridge = np.array([[0, 0, 0.0], [0.03, 0, 0.0], [0.06, 0, 0.01]])
    assert support_margin(ridge, (0.03, 0.0, 0.05)) is None
    assert support_margin(rect[:2], (0.03, 0.0, 0.05)) is None


def test_off_centre_support_lowers_the_thrust_alignment():
    """A box resting across a step: its support is off to one side of the CoM."""
    # stone frames put the longest axis on x: turn the step 90 deg so it is 5 cm wide along x
    base = stone_from_mesh(trimesh.creation.box([0.1, 0.05, 0.02]), "step")
    top = stone_from_mesh(trimesh.creation.box([0.1, 0.04, 0.01]), "plank")
    with World() as w:
        b = w.add_stone(
            base,
            Pose((-0.045, 0, 0.0105), (0, 0, np.sin(np.pi / 4), np.cos(np.pi / 4))),
            static=True,
        )
        fp = settle(w, top, Pose((0, 0, 0.0275)))
        f = pose_features(top, fp, ground=w.ground, placed_com={b: w.pose(b).p})
    assert f.touches_ground and f.interlocking == 1
    assert f.thrust_alignment < 0.99
    assert f.support_margin_m is not None and f.support_margin_m > 0


def test_wedge_has_its_top_slope_and_downhill_direction():
    stone = stone_from_mesh(wedge(), "wedge")
    with World() as w:
        body = w.body(stone)
        # find the stone-frame pose that puts the wedge's flat bottom down and x along the rise
        file_to_stone = np.linalg.inv(stone.file_from_stone)
        pose = Pose.from_matrix(np.linalg.inv(file_to_stone))
        start = Pose.from_arrays(pose.p + [0, 0, 0.002], pose.quat_xyzw)
        fp = settle(w, stone, start)
        normal, slope = top_surface(stone, fp.pose)
        assert body == w.body(stone)
    assert slope == pytest.approx(np.arctan(0.03 / 0.08), abs=np.radians(1.0))
    # the top rises along +x, so downhill (the normal's horizontal part) is -x
    assert normal[0] < -0.3 and abs(normal[1]) < 0.02
    assert slopes_inward(normal, slope, [-1.0, 0.0], np.radians(3))
    assert not slopes_inward(normal, slope, [1.0, 0.0], np.radians(3))
    assert slopes_inward(normal, slope, [1.0, 0.0], np.radians(30))  # within the flat tolerance


def test_neighbour_and_previous_stone_features():
    box = stone_from_mesh(trimesh.creation.box([0.06, 0.04, 0.02]), "box")
    with World() as w:
        fp = settle(w, box, Pose((0, 0, 0.012)))
        f = pose_features(
            box,
            fp,
            ground=w.ground,
            previous_com=np.array([0.03, 0.04, 0.01]),
            left_com=np.array([-0.1, 0, 0.02]),
            right_com=None,
        )
    assert f.distance_to_previous_m == pytest.approx(0.05, abs=1e-3)
    assert f.left_height_m == pytest.approx(fp.pose.position[2] - 0.02)
    assert f.right_height_m is None
    assert f.touches_ground and f.interlocking == 0


def test_a_steep_inward_top_is_not_a_gentle_inward_slope():
    normal = np.array([np.sin(np.radians(30)), 0.0, np.cos(np.radians(30))])
    assert slopes_inward(normal, np.radians(30), [1.0, 0.0], np.radians(5))
    assert not slopes_inward(normal, np.radians(30), [1.0, 0.0], np.radians(5), np.radians(15))


def _as_in_file(stone, turn=None) -> Pose:
    """The pose that puts ``stone`` where its mesh file has it, turned by ``turn`` (4x4)."""
    m = stone.file_from_stone if turn is None else turn @ stone.file_from_stone
    return Pose.from_matrix(m)


def test_a_flat_top_offers_its_whole_face_as_bed_and_a_ridge_none():
    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    assert bed_area(box, _as_in_file(box)) == pytest.approx(0.08 * 0.06, rel=1e-6)
    # tilted 10 deg the top is still one plane (its area measured in that plane)
    tilt = trimesh.transformations.rotation_matrix(np.radians(10), [1, 0, 0])
    assert bed_area(box, _as_in_file(box, tilt)) == pytest.approx(0.08 * 0.06, rel=1e-6)
    # on its edge (45 deg) no hull face is near level: nothing to lay a stone on
    edge = trimesh.transformations.rotation_matrix(np.radians(45), [1, 0, 0])
    assert bed_area(box, _as_in_file(box, edge)) == 0.0
    # a roof (triangular prism) ridge up: its faces average out level, but it offers no bed
    roof = stone_from_mesh(extruded([(0, 0), (0.06, 0), (0.03, 0.03)], [(0, 1, 2)], 0.08), "roof")
    up = trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])  # outline y -> z
    assert bed_area(roof, _as_in_file(roof, up)) == 0.0
    _, slope = top_surface(roof, _as_in_file(roof, up))
    assert slope < np.radians(1.0)  # the top surface's mean normal reads it as flat
    # upside down, its base is a 6 x 8 cm bed
    down = trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])
    assert bed_area(roof, _as_in_file(roof, down)) == pytest.approx(0.06 * 0.08, rel=1e-6)


def test_a_bed_takes_the_points_within_its_gap_of_the_plane():
    def box_with_a_low_corner(drop_m):
        m = trimesh.creation.box([0.08, 0.06, 0.04])
        v = np.array(m.vertices)
        v[np.argmax(v.sum(axis=1))] -= [0.0, 0.0, drop_m]  # the top corner at +x, +y
        return stone_from_mesh(trimesh.Trimesh(v, m.faces), "dented")

    # 1 mm low: within the 2 mm gap, the whole top is bed; 3 mm low: only the other three
    # corners' triangle, half of it
    one = box_with_a_low_corner(0.001)
    assert bed_area(one, _as_in_file(one)) == pytest.approx(0.08 * 0.06, rel=0.01)
    three = box_with_a_low_corner(0.003)
    assert bed_area(three, _as_in_file(three)) == pytest.approx(0.5 * 0.08 * 0.06, rel=0.01)
