"""Parallel candidate evaluation (issue 7): one placement's candidates evaluated in this process
and by pools of worker processes, on the same structure and candidates, timed in the same run,
with a check that every run found the same poses, bit for bit.

    python benchmarks/parallel.py [--k 10] [--candidates 96] [--workers 1,2]

``--candidates N`` gives N // 16 orientations at each of the region's 8 release positions (N / 2
candidates; the table prints how many there were).

Prints a Markdown table and writes results/parallel.json and results/parallel.md. This machine
has 2 vCPUs; a second process adds about 1.4x (DESIGN.md), which bounds what 2 workers can give.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
from common import build_pile, print_table, write_result

from drystack.feasible import FeasibleConfig, Region, evaluate_starts, release_poses
from drystack.parallel import CandidatePool
from drystack.physics import World
from drystack.stonegen import generate_mesh
from drystack.stones import stone_from_mesh


def structure(stones, k: int, seed: int) -> World:
    world = World()
    for s in stones:
        world.body(s)
    build_pile(world, stones, k, np.random.default_rng([seed, k]))
    world.step(480)
    return world


def run(stones, k, n, seed, workers: int | None, dynamics: str) -> dict:
    """Candidates of the last stone over the middle of a K-stone structure; ``workers`` None is
    this process alone."""
    config = FeasibleConfig(
        grid_step_m=0.02,
        orientations_per_position=max(1, n // 16),
        sampler="flat",
        dynamics=dynamics,
    )
    world = structure(stones, k, seed)
    stone = stones[-1]
    world.body(stone)
    starts = release_poses(
        world, stone, Region(-0.03, 0.03, -0.01, 0.01), config, np.random.default_rng(seed)
    )
    pool = CandidatePool(workers) if workers else None
    try:
        if pool is not None:  # the workers' start-up is not the candidates' cost
            evaluate_starts(world, stone, starts[:2], config, pool=pool)
        t0 = time.perf_counter()
        out = evaluate_starts(world, stone, starts, config, pool=pool)
        seconds = time.perf_counter() - t0
    finally:
        if pool is not None:
            pool.close()
        world.close()
    return {
        "candidates": len(starts),
        "seconds": seconds,
        "accepted": [(p.index, p.pose.position, p.pose.quat_xyzw) for p in out.poses],
        "reasons": dict(out.reasons),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--k", type=int, default=10, help="placed stones in the structure")
    ap.add_argument("--candidates", type=int, default=96)
    ap.add_argument("--workers", default="1,2", help="pool sizes to time besides this process")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    pools = [int(w) for w in args.workers.split(",") if w]
    stones = [stone_from_mesh(generate_mesh("shale", 5, i), f"s{i}") for i in range(args.k + 1)]
    rows, payload = [], []
    for dynamics in ("full", "local"):
        base = run(stones, args.k, args.candidates, args.seed, None, dynamics)
        for workers in [None, *pools]:
            r = (
                base
                if workers is None
                else run(stones, args.k, args.candidates, args.seed, workers, dynamics)
            )
            same = r["accepted"] == base["accepted"] and r["reasons"] == base["reasons"]
            payload.append({"dynamics": dynamics, "workers": workers or 0, **r, "same": same})
            rows.append(
                [
                    dynamics,
                    "this process" if workers is None else f"pool of {workers}",
                    r["candidates"],
                    len(r["accepted"]),
                    f"{1000 * r['seconds'] / r['candidates']:.1f}",
                    f"{base['seconds'] / r['seconds']:.2f}x",
                    "yes" if same else "NO",
                ]
            )
    table = print_table(
        f"One placement's candidates on a {args.k}-stone structure ({os.cpu_count()} CPUs here)",
        ["dynamics", "evaluated by", "candidates", "accepted", "ms/cand", "speed-up", "same poses"],
        rows,
    )
    write_result("parallel", {"runs": payload}, table)


if __name__ == "__main__":
    main()
