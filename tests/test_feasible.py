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


def test_a_region_with_a_span_releases_the_stone_turned_to_fit_it(shale_stones):
    from drystack.feasible import _park, release_poses

    stone = shale_stones[0]
    hull = np.vstack(stone.parts)
    config = FeasibleConfig(sampler="flat", orientations_per_position=4)
    thin, middle, long = sorted(stone.extents_m)
    fits = (middle + 0.3 * (long - middle), middle + 0.6 * (long - middle))
    with World() as w:
        _park(w, stone)

        def spans(span):
            region = Region(0.05, 0.07, -0.01, 0.01, span_m=span and (span,))
            starts = release_poses(w, stone, region, config, np.random.default_rng(3))
            assert len(starts) == 3 * 3 * 4  # as many as without a span
            return np.array([np.ptp(p.apply(hull)[:, 0]) for p in starts])

        free, fitted = spans(None), spans(fits)
        assert not np.all((free >= fits[0]) & (free <= fits[1]))
        assert np.all((fitted >= fits[0] - 1e-12) & (fitted <= fits[1] + 1e-12))
        # two spans: each orientation fits one of them, and both are found
        step = 0.1 * (long - middle)
        two = ((fits[0], fits[0] + step), (fits[1] - step, fits[1]))
        region = Region(0.05, 0.07, -0.01, 0.01, span_m=two)
        starts = release_poses(w, stone, region, config, np.random.default_rng(3))
        both = np.array([np.ptp(p.apply(hull)[:, 0]) for p in starts])
        inside = [(both >= lo - 1e-12) & (both <= hi + 1e-12) for lo, hi in two]
        assert np.all(inside[0] | inside[1]) and inside[0].any() and inside[1].any()
        # a span no orientation has: the nearest misses, so the run's size stays the same
        assert spans((2 * long, 3 * long)).min() > long
    for bad in ((), ((0.05, 0.04),), ((-0.01, 0.02),)):  # none, reversed, negative
        with pytest.raises(ValueError, match="spans"):
            Region(0.05, 0.07, -0.01, 0.01, span_m=bad)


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


def test_reseeding_releases_a_stone_again_where_it_came_to_rest():
    """A box released tilted on flat ground rocks flat: with a 3 deg acceptance angle that is
    "moved", although it came to rest. Reseeded, it is released again lying flat, where it
    stays; the pose found so replays exactly."""
    import trimesh

    from drystack.stones import stone_from_mesh

    box = stone_from_mesh(trimesh.creation.box([0.08, 0.05, 0.03]), "box")
    base = FeasibleConfig(
        orientations_per_position=3,
        sampler="flat",
        flat_tilt_deg=12.0,
        accept_angle_deg=3.0,
        early_exit_factor=np.inf,  # else a stone turning past 6 deg is given up before it rests
    )
    runs = {}
    for reseed in (False, True):
        with World() as w:
            config = FeasibleConfig(**{**base.__dict__, "reseed": reseed})
            run = feasible_poses(w, box, REGION, config, np.random.default_rng(2))
            runs[reseed] = run
            if reseed:  # a pose of the second pass replays exactly
                late = [p for p in run.poses if p.index >= 27]  # the second pass
                assert late
                assert place(w, box, late[0], config).pose == late[0].pose
            ground = w.ground
    first, again = runs[False], runs[True]
    assert first.tried == 27 and len(first.settled) == first.reasons["moved"] > 0
    assert again.tried == 27 + len(first.settled)
    # the first pass is the same; the second adds poses, each lying flat on the ground
    assert [p.pose for p in again.poses if p.index < 27] == [p.pose for p in first.poses]
    extra = [p for p in again.poses if p.index >= 27]
    assert len(extra) >= len(first.settled) // 2
    assert all(p.touching == frozenset({ground}) for p in extra)


def test_hull_margin_is_the_distance_to_the_nearest_edge_inside_and_negative_outside():
    from drystack.feasible import _hull_margin

    square = np.array([[0, 0], [0.04, 0], [0.04, 0.02], [0, 0.02], [0.02, 0.01]])
    assert _hull_margin(np.array([0.02, 0.01]), square) == pytest.approx(0.01)
    assert _hull_margin(np.array([0.035, 0.01]), square) == pytest.approx(0.005)
    assert _hull_margin(np.array([0.05, 0.01]), square) == pytest.approx(-0.01)
    assert _hull_margin(np.zeros(2), square[:2]) == -np.inf  # two points span no area
    assert _hull_margin(np.zeros(2), np.array([[0, 0], [1, 1], [2, 2.0]])) == -np.inf


def test_support_margin_of_a_box_is_its_overlap_with_the_box_below():
    """A flat box over a flat box: the points within the gap are those over the lower box, so
    the margin is the distance from the CoM to the nearer edge of the overlap; with the CoM
    beyond the lower box's edge it is negative (the stone would tip off)."""
    import trimesh

    from drystack.feasible import _park, support_margins
    from drystack.stones import stone_from_mesh

    base = stone_from_mesh(trimesh.creation.box([0.10, 0.10, 0.04]), "base")
    top = stone_from_mesh(trimesh.creation.box([0.08, 0.04, 0.02]), "top")
    config = FeasibleConfig(screen_gap_m=0.002, screen_grid_m=0.001)
    with World() as w:
        w.add_stone(base, Pose.from_rotation([0.0, 0.0, 0.02], Rotation.identity()), static=True)
        _park(w, top)
        xy = np.array([[0.0, 0.0], [0.03, 0.0], [0.07, 0.0]])
        m = support_margins(w, top, xy, Rotation.identity(len(xy)), config)
    # centred: the whole underside bears, 2 cm to its long sides; 3 cm along: the overlap
    # runs to the base's edge at 5 cm, 2 cm beyond the CoM; 7 cm along: 2 cm past that edge
    assert m == pytest.approx([0.02, 0.02, -0.02], abs=0.0015)


def test_a_screened_run_releases_as_many_candidates_with_better_promised_support(shale_stones):
    import trimesh

    from drystack.feasible import _park, release_poses, support_margins
    from drystack.stones import stone_from_mesh

    stone = shale_stones[1]
    base = stone_from_mesh(trimesh.creation.box([0.06, 0.05, 0.04]), "base")
    region = Region(-0.02, 0.02, -0.01, 0.01)  # some releases hang off the base
    with World() as w:
        w.add_stone(base, Pose.from_rotation([0.0, 0.0, 0.02], Rotation.identity()), static=True)
        _park(w, stone)
        plain = FeasibleConfig(sampler="flat", orientations_per_position=4)
        screened = replace(plain, screen_factor=4)
        runs = {}
        for name, config in (("plain", plain), ("screened", screened)):
            starts = release_poses(w, stone, region, config, np.random.default_rng(5))
            again = release_poses(w, stone, region, config, np.random.default_rng(5))
            assert [p.quat_xyzw for p in starts] == [p.quat_xyzw for p in again]
            rotations = Rotation.concatenate([p.rotation for p in starts])
            xy = np.array([p.p[:2] for p in starts])
            runs[name] = support_margins(w, stone, xy, rotations, plain)
    assert len(runs["screened"]) == len(runs["plain"]) == 5 * 3 * 4
    assert np.median(runs["screened"]) > np.median(runs["plain"])


def test_screen_settings_are_checked():
    with pytest.raises(ValueError, match="screen_factor"):
        FeasibleConfig(screen_factor=0)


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
