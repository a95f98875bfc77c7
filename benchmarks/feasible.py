"""Benchmark of Algorithm 1: candidates per second, steps per candidate and acceptance rate on
structures of K = 0, 5, 10, 20 placed stones, for the paper's uniform orientations and the flat
sampler. Prints a Markdown table and writes results/feasible.json and results/feasible.md.

    python benchmarks/feasible.py [--candidates 48] [--ks 0,5,10,20] [--seed 0]
"""

from __future__ import annotations

import argparse

import numpy as np
from common import build_pile, print_table, write_result

from drystack.feasible import FeasibleConfig, Region, feasible_poses
from drystack.physics import World
from drystack.stonegen import generate_mesh
from drystack.stones import stone_from_mesh


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--candidates", type=int, default=48, help="candidates per (K, sampler)")
    ap.add_argument("--ks", default="0,5,10,20")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    ks = [int(k) for k in args.ks.split(",")]
    stones = [
        stone_from_mesh(generate_mesh("shale", args.seed, i), f"shale-{i:03d}")
        for i in range(max(ks) + 4)
    ]
    rows, payload = [], []
    for k in ks:
        for sampler in ("uniform", "flat"):
            rng = np.random.default_rng([args.seed, k])
            with World() as world:
                for s in stones:
                    world.body(s)
                build_pile(world, stones, k, rng)
                # Four candidate stones, each released along the structure's top: 4 positions x N.
                n = max(1, args.candidates // 16)
                config = FeasibleConfig(
                    grid_step_m=0.08, orientations_per_position=n, sampler=sampler
                )
                runs = [
                    feasible_poses(world, c, Region(-0.12, 0.12, 0.0, 0.0), config, rng)
                    for c in stones[-4:]
                ]
            run = runs[0]
            for r in runs[1:]:
                run.poses += r.poses
                run.starts += r.starts
                run.reasons += r.reasons
                run.steps += r.steps
                run.seconds += r.seconds
            cps = run.tried / run.seconds
            rec = {
                "k": k,
                "sampler": sampler,
                "candidates": run.tried,
                "feasible": len(run.poses),
                "acceptance": run.acceptance,
                "candidates_per_s": cps,
                "ms_per_candidate": 1000 * run.seconds / run.tried,
                "steps_per_candidate": run.steps / run.tried,
                "outcomes": dict(run.reasons),
            }
            payload.append(rec)
            rows.append(
                [
                    k,
                    sampler,
                    run.tried,
                    f"{cps:.1f}",
                    f"{rec['ms_per_candidate']:.1f}",
                    f"{rec['steps_per_candidate']:.0f}",
                    f"{100 * run.acceptance:.0f} %",
                ]
            )
    table = print_table(
        "Algorithm 1 on structures of K placed stones (full dynamics, rest check on)",
        [
            "K",
            "sampler",
            "candidates",
            "candidates/s",
            "ms/candidate",
            "steps/candidate",
            "acceptance",
        ],
        rows,
    )
    path = write_result("feasible", {"runs": payload}, table)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
