"""Local dynamics (issue 7): while a candidate settles only the stones near it are simulated."""

import numpy as np
import pytest

from drystack.feasible import (
    FeasibleConfig,
    Region,
    feasible_poses,
    local_bodies,
    place,
    structure_layout,
)
from drystack.geometry import rotation_angle, translation_distance
from drystack.physics import World

FLAT = FeasibleConfig(orientations_per_position=3, sampler="flat", flat_yaw_spread_deg=10.0)
LOCAL = FeasibleConfig(
    orientations_per_position=4, sampler="flat", flat_yaw_spread_deg=10.0, dynamics="local"
)


def _row(w, stones, xs):
    """Place one stone flat at each x on the ground; returns their bodies."""
    bodies = []
    for stone, x in zip(stones, xs):
        run = feasible_poses(
            w, stone, Region(x, x, 0.0, 0.0), FLAT, np.random.default_rng(int(100 * x) + 50)
        )
        assert run.poses, run.reasons
        assert place(w, stone, run.poses[0], FLAT).accepted
        bodies.append(w.body(stone))
    w.step(120)
    return bodies


def test_only_stones_within_reach_are_dynamic(shale_stones):
    with World() as w:
        near, far = _row(w, shale_stones[:2], [0.0, 0.4])
        top = shale_stones[2]
        body = w.body(top)
        layout = structure_layout(w, body)
        x, y, z = w.pose(near).p
        run = feasible_poses(w, top, Region(x, x, y, y), LOCAL, np.random.default_rng(0))
        for start in run.starts:
            assert local_bodies(top, start, LOCAL, *layout) == frozenset({near})
        assert any(near in p.touching for p in run.poses), run.reasons
        assert all(p.dynamic == frozenset({near}) for p in run.poses)
        # Algorithm 1 leaves the whole structure dynamic again.
        assert not w.is_static(near) and not w.is_static(far)


def test_local_runs_repeat_bit_for_bit_and_place_replays_a_late_candidate(shale_stones):
    results = []
    for _ in range(2):
        with World() as w:
            bodies = _row(w, shale_stones[:3], [-0.08, 0.0, 0.08])
            top = shale_stones[3]
            x, y, _ = w.pose(bodies[1]).p
            region = Region(x - 0.04, x + 0.04, y, y)
            run = feasible_poses(w, top, region, LOCAL, np.random.default_rng(5))
            assert len({p.dynamic for p in run.poses}) >= 2  # the neighbourhoods differ
            late = max(run.poses, key=lambda p: p.index)
            assert late.index > 0
            before = {b: w.pose(b) for b in bodies}
            out = place(w, top, late, LOCAL)
            assert out.accepted and out.pose == late.pose
            assert not any(w.is_static(b) for b in bodies + [w.body(top)])
            assert all(translation_distance(before[b], w.pose(b)) < 0.003 for b in bodies)
            results.append([(p.index, p.pose, p.steps) for p in run.poses])
    assert results[0] == results[1]


def test_local_and_full_dynamics_agree_on_the_same_candidates(shale_stones):
    runs = {}
    for dynamics in ("full", "local"):
        with World() as w:
            bodies = _row(w, shale_stones[:4], [-0.12, -0.04, 0.04, 0.12])
            top = shale_stones[4]
            x, y, _ = w.pose(bodies[1]).p
            config = FeasibleConfig(orientations_per_position=4, sampler="flat", dynamics=dynamics)
            runs[dynamics] = feasible_poses(
                w, top, Region(x - 0.02, x + 0.02, y, y), config, np.random.default_rng(9)
            )
    full = {p.index: p for p in runs["full"].poses}
    local = {p.index: p for p in runs["local"].poses}
    assert full, runs["full"].reasons
    agree = sum((i in full) == (i in local) for i in range(runs["full"].tried))
    assert agree >= 0.9 * runs["full"].tried
    both = set(full) & set(local)
    assert both
    close = [
        translation_distance(full[i].pose, local[i].pose) < 0.002
        and rotation_angle(full[i].pose, local[i].pose) < np.radians(2)
        for i in both
    ]
    assert np.mean(close) >= 0.9


def test_unknown_dynamics_is_refused():
    with pytest.raises(ValueError, match="dynamics"):
        FeasibleConfig(dynamics="partial")


def test_frozen_candidates_settle_on_a_static_structure_and_place_frees_it(shale_stones):
    frozen = FeasibleConfig(
        orientations_per_position=4, sampler="flat", flat_yaw_spread_deg=10.0, dynamics="frozen"
    )
    with World() as w:
        bodies = _row(w, shale_stones[:2], [0.0, 0.08])
        top = shale_stones[2]
        x, y, _ = w.pose(bodies[0]).p
        run = feasible_poses(
            w, top, Region(x - 0.02, x + 0.02, y, y), frozen, np.random.default_rng(3)
        )
        assert run.poses, run.reasons
        # nothing placed was simulated while the candidates settled
        assert all(p.dynamic == frozenset() for p in run.poses)
        assert any(bodies[0] in p.touching for p in run.poses)
        late = max(run.poses, key=lambda p: p.index)
        assert late.index > 0
        out = place(w, top, late, frozen)
        assert out.accepted and out.pose == late.pose  # the replay is exact
        # placed, the stone and the structure under it are dynamic again, as in the paper
        assert not any(w.is_static(b) for b in bodies + [w.body(top)])
