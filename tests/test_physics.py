import numpy as np
import pytest
import trimesh
from shapes import u_block

from drystack.geometry import Pose, rotation_angle, translation_distance
from drystack.physics import PhysicsConfig, World
from drystack.stones import stone_from_mesh


def _settle(world, n=480):
    world.step(n)


def test_box_rests_on_the_ground_at_its_half_height():
    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    with World() as w:
        b = w.add_stone(box, Pose((0, 0, 0.03)))
        _settle(w)
        z = w.pose(b).position[2]
        # Bullet's convex margin keeps hull shapes ~1 mm off the ground
        assert 0.020 <= z < 0.0225
        assert w.near(b, 0.001) == {w.ground}
        # from the shapes alone: also in a world just rebuilt, which has no contact points yet
        w.refresh()
        assert not w.contacts(b) and w.near(b, 0.001) == {w.ground}
        assert w.kinetic_energy(b) < 1e-6


def test_concave_stone_rests_on_its_real_shape_not_its_hull():
    """A small cube dropped into a U channel falls into the groove; on the U's hull it would
    stop at the channel's top."""
    u = stone_from_mesh(u_block(width=0.10, height=0.06, wall=0.02, depth=0.06), "u")
    assert len(u.parts) >= 3
    cube = stone_from_mesh(trimesh.creation.box([0.03, 0.03, 0.03]), "cube")
    with World() as w:
        ub = w.add_stone(u, Pose((0, 0, 0.031)))
        _settle(w)
        top = float((w.pose(ub).apply(u.vertices))[:, 2].max())
        cb = w.add_stone(cube, Pose((w.pose(ub).position[0], w.pose(ub).position[1], top + 0.03)))
        _settle(w)
        z = w.pose(cb).position[2]
        assert z < top - 0.02, (z, top)


def test_static_and_dynamic_switch_keeps_true_mass_and_inertia():
    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    with World() as w:
        b = w.add_stone(box, Pose((0, 0, 0.2)), static=True)
        w.step(60)
        assert w.pose(b).position[2] == pytest.approx(0.2)
        w.set_static(b, False)
        info = w.pb.getDynamicsInfo(b, -1, physicsClientId=w.client)
        assert info[0] == pytest.approx(box.mass_kg)
        assert np.allclose(info[2], box.inertia_kg_m2)
        w.step(60)
        assert w.pose(b).position[2] < 0.19


def test_a_moving_stone_made_static_stays_put_and_the_dynamic_ones_keep_moving():
    """Bullet moves a static body by the velocity it had: frozen mid-fall, a stone went on
    turning. Frozen, it stops; kept dynamic by set_dynamic_only, it moves on as it moved."""
    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    other = stone_from_mesh(trimesh.creation.box([0.05, 0.05, 0.05]), "other")
    with World() as w:
        a = w.add_stone(box, Pose((0, 0, 0.2)))
        b = w.add_stone(other, Pose((0.3, 0, 0.2)))
        for body in (a, b):
            w.pb.resetBaseVelocity(body, [0.1, 0, 0], [0, 0, 1.0], physicsClientId=w.client)
        w.set_dynamic_only(frozenset({b}))
        assert np.allclose(w.velocity(b)[0], [0.1, 0, 0]) and np.allclose(
            w.velocity(b)[1], [0, 0, 1]
        )
        start = w.pose(a)
        w.step(24)  # 0.1 s, before it lands
        assert w.pose(b).position[0] == pytest.approx(0.31, abs=5e-4)  # it flew on
        w.step(216)
        assert translation_distance(start, w.pose(a)) == 0.0
        assert rotation_angle(start, w.pose(a)) == 0.0


def test_save_and_restore_state_is_exact():
    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    with World() as w:
        b = w.add_stone(box, Pose((0, 0, 0.1), (0.1, 0.2, 0.0, 1.0)))
        s = w.save_state()
        w.step(100)
        first = w.pose(b)
        w.restore_state(s)
        w.step(100)
        assert w.pose(b) == first


def test_bodies_are_reused_not_recreated():
    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    with World() as w:
        b1 = w.add_stone(box, Pose((0, 0, 0.1)))
        w.park(b1)
        assert w.is_parked(b1) and w.placed() == []
        b2 = w.add_stone(box, Pose((0, 0, 0.1)))
        assert b1 == b2 and w.placed() == [b1]
        assert w.pb.getNumBodies(physicsClientId=w.client) == 2  # ground and the box


def test_heights_see_the_structure_from_above():
    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    with World() as w:
        w.add_stone(box, Pose((0, 0, 0.02)), static=True)
        h = w.heights(np.array([[0.0, 0.0], [0.5, 0.5]]))
        assert h[0] == pytest.approx(0.04, abs=0.003) and h[1] == pytest.approx(0.0, abs=1e-6)


def test_worlds_are_independent_and_silent(capfd):
    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    with World() as a, World() as b:
        ba = a.add_stone(box, Pose((0, 0, 0.1)))
        bb = b.add_stone(box, Pose((0, 0, 0.3)))
        a.step(50)
        assert b.pose(bb).position[2] == pytest.approx(0.3)
        assert a.pose(ba).position[2] < 0.1
    out = capfd.readouterr()
    assert out.out == "" and out.err == ""


def test_friction_is_the_coefficient_between_two_stones():
    """A box on a slope of 30 deg slides when mu < tan(30 deg) = 0.577 and sticks when above."""
    results = {}
    for mu in (0.4, 0.8):
        plank = stone_from_mesh(trimesh.creation.box([0.4, 0.2, 0.02]), "plank").with_physics(
            friction=mu
        )
        box = stone_from_mesh(trimesh.creation.box([0.05, 0.05, 0.05]), "box").with_physics(
            friction=mu
        )
        with World() as w:
            tilt = Pose.from_arrays(
                (0, 0, 0.1),
                trimesh.transformations.quaternion_from_euler(0, np.radians(30), 0)[[1, 2, 3, 0]],
            )
            w.add_stone(plank, tilt, static=True)
            normal = tilt.rotation.apply([0, 0, 1])
            start = Pose.from_arrays(tilt.p + normal * 0.0365, tilt.quat_xyzw)
            b = w.add_stone(box, start)
            w.step(240)
            results[mu] = translation_distance(start, w.pose(b))
    assert results[0.4] > 0.05 and results[0.8] < 0.005


def test_friction_anchors_stop_a_sticking_box_creeping_but_not_a_sliding_one():
    """On a 10 deg slope (friction 0.8) a box sticks; without anchors it creeps a little from
    1 s to 10 s, with them not at all. On 30 deg with friction 0.4 it slides either way."""

    def creep(anchor: bool, deg: float, mu: float) -> tuple[float, float]:
        plank = stone_from_mesh(trimesh.creation.box([0.4, 0.2, 0.02]), "plank").with_physics(
            friction=mu
        )
        box = stone_from_mesh(trimesh.creation.box([0.05, 0.05, 0.05]), "box").with_physics(
            friction=mu
        )
        with World(PhysicsConfig(friction_anchor=anchor)) as w:
            tilt = Pose.from_arrays(
                (0, 0, 0.1),
                trimesh.transformations.quaternion_from_euler(0, np.radians(deg), 0)[[1, 2, 3, 0]],
            )
            w.add_stone(plank, tilt, static=True)
            start = Pose.from_arrays(
                tilt.p + tilt.rotation.apply([0, 0, 1]) * 0.0365, tilt.quat_xyzw
            )
            b = w.add_stone(box, start)
            w.step(240)
            at_1s = w.pose(b)
            w.step(240 * 9)
            return translation_distance(start, at_1s), translation_distance(at_1s, w.pose(b))

    assert creep(False, 10, 0.8)[1] > 2e-5
    assert creep(True, 10, 0.8)[1] < 1e-6
    assert creep(True, 30, 0.4)[0] > 0.05 and creep(False, 30, 0.4)[0] > 0.05


def test_stone_pose_is_the_centre_of_mass_frame():
    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    with World() as w:
        q = (0.0, 0.0, np.sin(0.3), np.cos(0.3))
        b = w.add_stone(box, Pose((0.1, 0.2, 0.3), q), static=True)
        p = w.pose(b)
        assert (
            translation_distance(p, Pose((0.1, 0.2, 0.3), q)) < 1e-9
            and rotation_angle(p, Pose((0, 0, 0), q)) < 1e-6
        )


def test_a_resting_box_stands_rebuilt_and_a_falling_one_does_not():
    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    other = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "other")
    with World() as w:
        b = w.add_stone(box, Pose((0, 0, 0.03)))
        _settle(w)
        before = w.snapshot()
        assert w.stands_rebuilt([b], 1.0, 0.001)
        assert w.snapshot() == before  # this world is left as it is
        high = w.add_stone(other, Pose((0.2, 0, 0.2)))  # in the air: it falls in the copy
        assert not w.stands_rebuilt([b, high], 0.5, 0.001)
        assert w.stands_rebuilt([b], 0.5, 0.001)


def test_held_still_allows_each_body_its_allowance():
    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    other = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "other")
    with World() as w:
        a = w.add_stone(box, Pose((0, 0, 0.021)))
        b = w.add_stone(other, Pose((0.2, 0, 0.021)))
        start = {a: w.pose(a), b: w.pose(b)}
        w.set_pose(a, Pose((0.002, 0, 0.021)))  # 2 mm along x
        assert w.moves(start) == pytest.approx({a: 0.002, b: 0.0})
        assert not w.held_still(start, 0.001)
        assert w.held_still(start, 0.001, {a: 0.0011})
        assert not w.held_still(start, 0.001, {a: 0.0009})
        assert not w.held_still(start, 0.001, {b: 0.01})  # an allowance is the body's own
        assert w.held_still(start, 0.003) and w.held_still(start, 0.003, {})
