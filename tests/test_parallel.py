"""Parallel candidate evaluation (issue 7): worker processes with a copy of the structure find
the same feasible poses as the planner's own process, bit for bit."""

import numpy as np
import pytest

from drystack.feasible import FeasibleConfig, Region, evaluate_starts, place, release_poses
from drystack.parallel import CandidatePool, StandJob
from drystack.physics import World, rebuilt_moves
from drystack.planner import PlannerConfig, WallPlanner
from drystack.targets import Wall

FLAT = FeasibleConfig(orientations_per_position=3, sampler="flat", flat_yaw_spread_deg=30.0)


def _structure(w, stones):
    """Three stones in a row on the ground, then a moment of settling (so the engine carries
    contact history), and the starts of a fourth stone over the middle one."""
    for stone, x in zip(stones[:3], (-0.08, 0.0, 0.08)):
        run = evaluate_starts(
            w,
            stone,
            release_poses(w, stone, Region(x, x, 0.0, 0.0), FLAT, np.random.default_rng(3)),
            FLAT,
        )
        assert run.poses, run.reasons
        assert place(w, stone, run.poses[0], FLAT).accepted
    w.step(60)
    top = stones[3]
    w.body(top)
    x, y, _ = w.pose(w.body(stones[1])).p
    region = Region(x - 0.03, x + 0.03, y - 0.01, y + 0.01)
    return top, release_poses(w, top, region, FLAT, np.random.default_rng(8))


def _same(a, b) -> bool:
    """The same poses, outcomes (in the same order, as a plan file records them) and steps."""
    return [(p.index, p.pose, p.contacts, p.steps) for p in a.poses] == [
        (p.index, p.pose, p.contacts, p.steps) for p in b.poses
    ] and (list(a.reasons.items()), a.steps, a.settled) == (
        list(b.reasons.items()),
        b.steps,
        b.settled,
    )


def test_a_world_rebuilt_from_a_snapshot_finds_the_same_poses(shale_stones):
    with World() as w:
        top, starts = _structure(w, shale_stones)
        other = shale_stones[4]
        # history: another stone's candidates first
        evaluate_starts(
            w,
            other,
            release_poses(w, other, Region(0, 0, 0, 0), FLAT, np.random.default_rng(1)),
            FLAT,
        )
        snapshot = w.refresh()  # the state a world built from it is in
        here = evaluate_starts(w, top, starts, FLAT)
        stones = {s.id: s for s in w.stone_bodies.values()}
        with World.from_snapshot(snapshot, stones) as copy:
            # a world built from a snapshot is the world refreshed from it: no second refresh
            there = evaluate_starts(copy, top, starts, FLAT, refresh=False)
            # and in another order: every candidate depends on the structure and its start alone
            backwards = evaluate_starts(copy, top, starts[::-1], FLAT, refresh=False)
    assert here.poses, here.reasons
    assert _same(here, there)
    flipped = {len(starts) - 1 - p.index: p.pose for p in backwards.poses}
    assert flipped == {p.index: p.pose for p in here.poses}


def test_a_snapshot_of_other_stones_is_refused(shale_stones):
    with World() as w:
        w.body(shale_stones[0])
        snap = w.snapshot()
    with pytest.raises(ValueError, match="differs"):
        World.from_snapshot(snap, {shale_stones[0].id: shale_stones[1]})


@pytest.mark.parametrize("dynamics", ["full", "local", "frozen"])
def test_a_pool_of_workers_finds_what_one_process_finds(shale_stones, dynamics):
    from dataclasses import replace

    config = replace(FLAT, dynamics=dynamics)
    with World() as w:
        top, starts = _structure(w, shale_stones)
        serial = evaluate_starts(w, top, starts, config)
        after_serial = w.snapshot()
    seen = []
    with World() as w, CandidatePool(2) as pool:
        top, starts = _structure(w, shale_stones)
        parallel = evaluate_starts(
            w, top, starts, config, progress=lambda d, n: seen.append((d, n)), pool=pool
        )
        # the world is left as serial evaluation leaves it, and a replay of the last pose
        # found in parallel is exact
        assert w.snapshot() == after_serial
        assert serial.poses, serial.reasons
        late = parallel.poses[-1]
        assert place(w, top, late, config).pose == late.pose
    assert _same(serial, parallel)
    assert seen[-1] == (len(starts), len(starts))


@pytest.mark.parametrize("reseat, baseline", [(False, False), (True, False), (True, True)])
def test_a_wall_planned_with_workers_is_the_same_plan(shale_stones, reseat, baseline, monkeypatch):
    # a worker stands the fresh copy of each commit and, with the commit baseline, measures
    # the structure's own motion while the planner runs the commit's tests
    wall = Wall(length_m=0.2, thickness_m=0.07, courses=2 if baseline else 1)
    config = PlannerConfig(
        feasible=FeasibleConfig(sampler="flat", orientations_per_position=2),
        max_trials=2,
        reseat=reseat,
        commit_baseline=baseline,
    )
    measured = {None: [], "pool": []}  # the commits' measures, read after the plan

    class Recording(WallPlanner):
        def _commit(self, stone, chosen, course):
            failure = super()._commit(stone, chosen, course)
            if baseline:
                measured["pool" if self.pool else None].append(self._bare)
            return failure

    stands = []
    moves = StandJob.moves

    def spy(job):
        stands.append((job.snapshot, moves(job)))
        return stands[-1][1]

    monkeypatch.setattr(StandJob, "moves", spy)
    serial = Recording(shale_stones, wall, None, config, 4).plan()
    with CandidatePool(2) as pool:
        parallel = Recording(shale_stones, wall, None, config, 4, pool=pool).plan()
        own = [[job.all() for job in jobs] for jobs in measured.values()]
    assert serial.steps, serial.metrics
    assert [(s.stone, s.pose) for s in serial.steps] == [(s.stone, s.pose) for s in parallel.steps]
    assert serial.metrics["placements"] == parallel.metrics["placements"]
    # what the workers measured is what the planner's process measures, bit for bit
    assert own[0] == own[1]
    if baseline:
        assert any(m > 0.0 for run in own[0] for d in run for m in d.values())
    assert len(stands) >= len(parallel.steps)
    stones = {s.id: s for s in shale_stones}
    for snapshot, m in stands:
        assert rebuilt_moves(snapshot, stones, config.physics, list(m), config.fresh_stand_s) == m


def test_jobs_wait_for_a_free_worker_and_a_failing_one_is_a_clear_error(shale_stones):
    from drystack.errors import DrystackError
    from drystack.geometry import Pose

    stones = {s.id: s for s in shale_stones[:1]}
    with World() as w, CandidatePool(1) as pool:
        b = w.add_stone(shale_stones[0], Pose.from_arrays([0, 0, 0.05], [0, 0, 0, 1]))
        first = pool.start_stand(w, [b], 0.1)
        second = pool.start_stand(w, [b], 0.2)  # the one worker's first job answers first
        assert second.moves() == rebuilt_moves(second.snapshot, stones, w.config, [b], 0.2)
        assert first.moves() == rebuilt_moves(first.snapshot, stones, w.config, [b], 0.1)
        failing = pool.start_stand(w, [b + 99], 0.1)  # no such body
        with pytest.raises(DrystackError, match="worker 1 failed"):
            failing.moves()
        assert pool.workers == 0
        with pytest.raises(DrystackError, match="closed"):
            pool.start_stand(w, [b], 0.1)
    with World() as w, CandidatePool(1) as pool:  # closed with a job running
        b = w.add_stone(shale_stones[0], Pose.from_arrays([0, 0, 0.05], [0, 0, 0, 1]))
        pool.start_stand(w, [b], 5.0)
        pool.close()
        assert pool.workers == 0 and not pool._jobs


def test_a_pool_needs_a_worker():
    from drystack.errors import DrystackError

    with pytest.raises(DrystackError, match="at least 1"):
        CandidatePool(0)


def test_a_worker_that_dies_is_a_clear_error_and_closes_the_pool(shale_stones):
    from drystack.errors import DrystackError

    with World() as w, CandidatePool(2) as pool:
        top, starts = _structure(w, shale_stones)
        pool._procs[1].kill()
        pool._procs[1].wait()
        with pytest.raises(DrystackError, match="worker 2 stopped"):
            evaluate_starts(w, top, starts, FLAT, pool=pool)
        assert pool.workers == 0
        with pytest.raises(DrystackError, match="closed"):
            evaluate_starts(w, top, starts, FLAT, pool=pool)
        # the world is still usable in this process
        assert evaluate_starts(w, top, starts[:3], FLAT).tried == 3
