from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from drystack.feasible import FeasibleConfig, Region, feasible_poses, place
from drystack.geometry import Pose, rotation_angle, translation_distance
from drystack.physics import World

REGION = Region(-0.01, 0.01, -0.01, 0.01)
CONFIG = FeasibleConfig(orientations_per_position=4)


def test_region_grid_is_centred_and_covers_the_region():
    g = Region(0.0, 0.1, 0.0, 0.025).grid(0.01)
    assert g.shape == (11 * 3, 2)
    assert g[:, 0].min() == pytest.approx(0.0) and g[:, 1].min() == pytest.approx(0.0025)
    assert len(Region(0, 0.001, 0, 0.001).grid(0.01)) == 1


def test_an_edge_region_releases_the_stones_end_at_the_grid_however_it_is_turned(shale_stones):
    from drystack.feasible import _park, release_poses

    stone = shale_stones[0]
    hull = np.vstack(stone.parts)
    config = FeasibleConfig(sampler="flat", orientations_per_position=6)
    with World() as w:
        _park(w, stone)
        for edge in ("min", "max"):
            region = Region(0.05, 0.06, -0.01, 0.01, edge, 0.005)
            starts = release_poses(w, stone, region, config, np.random.default_rng(0))
            assert len(starts) == 3 * 3 * 6  # x at 5 mm pitch, y at the run's 1 cm
            x = np.array([p.apply(hull)[:, 0] for p in starts])
            ends = x.min(axis=1) if edge == "min" else x.max(axis=1)
            assert np.allclose(np.unique(np.round(ends, 9)), [0.05, 0.055, 0.06])
            # the CoM lies on the side the stone reaches to, by at least half its thickness
            com = np.array([p.p[0] for p in starts])
            reach = com - ends if edge == "min" else ends - com
            assert reach.min() > 0.5 * min(stone.extents_m)
    with pytest.raises(ValueError, match="edge"):
        Region(0, 1, 0, 1, "left")


def test_feasible_poses_on_flat_ground_stay_put_for_two_more_seconds(shale_stones):
    stone = shale_stones[0]
    with World() as w:
        run = feasible_poses(w, stone, REGION, CONFIG, np.random.default_rng(1))
        assert run.tried == 9 * 4
        assert len(run.poses) >= 5
        body = w.body(stone)
        turned = []
        for fp in run.poses[:6]:
            w.set_static(body, False)
            w.set_pose(body, fp.pose)
            w.step(480)
            after = w.pose(body)
            assert translation_distance(fp.pose, after) < 0.002
            turned.append(rotation_angle(fp.pose, after))
            assert fp.touching == frozenset({w.ground})
            assert len(fp.contacts) >= 3 * CONFIG.contact_steps
        # the rest check holds 0.5 s: a pose that rocks slowly can pass it and turn a little more
        # over 2 s (shale-000's sixth here: 3.3 deg), but not far, and not most poses
        assert max(turned) < np.radians(5)
        assert sum(t < np.radians(2) for t in turned) >= 5


def test_feasible_poses_are_identical_for_the_same_seed(shale_stones):
    results = []
    for _ in range(2):
        with World() as w:
            run = feasible_poses(w, shale_stones[1], REGION, CONFIG, np.random.default_rng(7))
            results.append([(p.index, p.pose, p.steps) for p in run.poses])
    assert results[0] == results[1]
    with World() as w:
        other = feasible_poses(w, shale_stones[1], REGION, CONFIG, np.random.default_rng(8))
    assert [p.pose for p in other.poses] != [r[1] for r in results[0]]


def test_placing_a_feasible_pose_replays_it_exactly_and_the_structure_is_restored(shale_stones):
    base, top = shale_stones[2], shale_stones[3]
    with World() as w:
        w.body(base)
        w.body(top)
        first = feasible_poses(
            w,
            base,
            REGION,
            FeasibleConfig(orientations_per_position=2, sampler="flat"),
            np.random.default_rng(0),
        )
        out = place(
            w, base, first.poses[0], FeasibleConfig(orientations_per_position=2, sampler="flat")
        )
        assert out.accepted and out.pose == first.poses[0].pose
        base_body = w.body(base)
        before = w.pose(base_body)
        x, y = before.position[:2]
        flat = FeasibleConfig(orientations_per_position=4, sampler="flat")
        run = feasible_poses(
            w,
            top,
            Region(x - 0.005, x + 0.005, y - 0.005, y + 0.005),
            flat,
            np.random.default_rng(3),
        )
        # Algorithm 1 leaves the structure as it found it (to the engine's rounding: it is
        # rebuilt from its state first, see World.refresh)
        assert translation_distance(w.pose(base_body), before) < 1e-12
        assert rotation_angle(w.pose(base_body), before) < 1e-12
        assert w.is_parked(w.body(top))
        on_top = [p for p in run.poses if base_body in p.touching]
        assert on_top, run.reasons
        assert all(p.pose.position[2] > before.position[2] for p in on_top)


def test_the_paper_settings_skip_the_extra_checks(shale_stones):
    paper = FeasibleConfig(
        orientations_per_position=4,
        hold_steps=0,
        max_structure_shift_m=np.inf,
        early_exit_factor=np.inf,
    )
    with World() as w:
        run = feasible_poses(w, shale_stones[4], REGION, paper, np.random.default_rng(2))
    assert "not_at_rest" not in run.reasons and "disturbed" not in run.reasons
    assert run.tried == sum(run.reasons.values())


def test_flat_sampler_accepts_more_than_uniform(shale_stones):
    rates = {}
    for sampler in ("uniform", "flat"):
        with World() as w:
            run = feasible_poses(
                w,
                shale_stones[5],
                REGION,
                FeasibleConfig(orientations_per_position=6, sampler=sampler),
                np.random.default_rng(4),
            )
        rates[sampler] = run.acceptance
    assert rates["flat"] > rates["uniform"]


def test_unknown_sampler_is_refused():
    with pytest.raises(ValueError, match="sampler"):
        FeasibleConfig(sampler="nope")


def test_hull_tops_read_the_structure_as_the_engines_rays_do(shale_stones):
    import trimesh

    from drystack.feasible import HULL_MARGIN_M, HullTops
    from drystack.stones import stone_from_mesh

    box = stone_from_mesh(trimesh.creation.box([0.08, 0.06, 0.04]), "box")
    turn = Rotation.from_euler("xy", [12, -20], degrees=True)
    with World() as w:
        w.add_stone(box, Pose((0, 0, 0.02)), static=True)
        w.add_stone(shale_stones[0], Pose.from_rotation((0.06, 0.0, 0.07), turn), static=True)
        w.body(shale_stones[1])  # parked: not part of the structure
        xy = np.random.default_rng(0).uniform(-0.15, 0.15, (1200, 2))
        tops = HullTops(w)
        assert len(tops.parts) == 2  # the box and the stone, not the parked stone
        rays, hulls = w.heights(xy), tops(xy)
        assert hulls[np.abs(xy).max(axis=1) > 0.12].max() == 0.0  # beside both: bare ground
        # the box's level top, uncovered by the stone: a margin above the face, as the rays
        level = (np.abs(xy[:, 0] + 0.015) < 0.02) & (np.abs(xy[:, 1]) < 0.025)
        assert level.sum() > 5 and np.allclose(hulls[level], 0.04 + HULL_MARGIN_M, atol=1e-6)
        # where the rays meet the structure the hulls mostly agree; they read it higher only
        # where grown faces meet above a sharp edge, by a fraction of a millimetre (the rays
        # meet a stone up to ~1.7 mm outside its grown hull beside steep faces: lower there)
        hit = rays > 0
        diff = hulls[hit] - rays[hit]
        assert hit.sum() > 100 and np.median(np.abs(diff)) < 1e-4 and diff.max() < 1e-3


def test_release_heights_from_hulls_release_the_stone_about_where_the_rays_do(shale_stones):
    from drystack.feasible import _park, release_poses

    stone, below = shale_stones[0], shale_stones[2]
    region = Region(-0.01, 0.01, -0.01, 0.01)
    config = FeasibleConfig(sampler="flat", orientations_per_position=4)
    with World() as w:
        w.add_stone(below, Pose((0, 0, 0.03)), static=True)
        _park(w, stone)
        starts = {
            h: release_poses(
                w, stone, region, replace(config, release_heights=h), np.random.default_rng(1)
            )
            for h in ("rays", "hulls")
        }
        dz = np.array([b.p[2] - a.p[2] for a, b in zip(starts["rays"], starts["hulls"])])
        assert len(dz) == 36 and np.abs(dz).max() < config.clearance_m / 2
        assert [a.quat_xyzw for a in starts["rays"]] == [b.quat_xyzw for b in starts["hulls"]]
    with pytest.raises(ValueError, match="release_heights"):
        FeasibleConfig(release_heights="laser")
