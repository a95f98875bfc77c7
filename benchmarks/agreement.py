"""How far local dynamics' accept/reject decisions can agree with full simulation (issue 7): on
the speed benchmark's structures and candidates, the decisions of local dynamics against full
simulation, beside those of full simulation against itself with every release moved 1 um
along x. A stone settling on an irregular structure is chaotic, so two full simulations that
differ by 1 um do not agree on every candidate either: that is the floor for any approximation.

    python benchmarks/agreement.py [--ks 6,20] [--samplers flat,resting] [--candidates 96]

Prints a Markdown table and writes results/agreement.json and results/agreement.md.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from common import build_columns, print_table, write_result

from drystack.feasible import FeasibleConfig, Region, evaluate_starts, release_poses
from drystack.geometry import Pose
from drystack.physics import World
from drystack.stonegen import generate_mesh
from drystack.stones import stone_from_mesh

NUDGE_M = 1e-6
"""How far every release is moved for the second full simulation."""


def decisions(snapshot, stones, stone, starts, sampler: str, dynamics: str) -> set[int]:
    """The indices of ``starts`` that Algorithm 1 accepts on the structure of ``snapshot``."""
    config = FeasibleConfig(sampler=sampler, dynamics=dynamics)
    with World.from_snapshot(snapshot, stones) as world:
        return {p.index for p in evaluate_starts(world, stone, starts, config).poses}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ks", default="6,20")
    ap.add_argument("--samplers", default="flat,resting")
    ap.add_argument("--candidates", type=int, default=96, help="per (K, sampler)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    t0 = time.perf_counter()
    ks = [int(k) for k in args.ks.split(",")]
    # the speed benchmark's stones, structures and candidates
    stones = [
        stone_from_mesh(generate_mesh("shale", args.seed, i), f"shale-{i:03d}")
        for i in range(2 * max(ks) + 4)
    ]
    structure_stones, candidates = stones[:-4], stones[-4:]
    by_id = {s.id: s for s in stones}
    with World() as world:
        for s in stones:
            world.body(s)
        built = build_columns(world, structure_stones, ks, args.seed)
    rows, payload = [], []
    per_position = max(1, args.candidates // (4 * len(candidates)))
    for sampler in args.samplers.split(","):
        for k in ks:
            counts = {"local": 0, "nudged": 0}
            total = 0
            for j, c in enumerate(candidates):
                config = FeasibleConfig(
                    grid_step_m=0.02, orientations_per_position=per_position, sampler=sampler
                )
                with World.from_snapshot(built[k], by_id) as world:  # the stone lies parked
                    starts = release_poses(
                        world,
                        c,
                        Region(-0.03, 0.03, 0.0, 0.0),
                        config,
                        np.random.default_rng([args.seed, k, j]),
                    )
                nudged = [Pose.from_arrays(p.p + [NUDGE_M, 0.0, 0.0], p.quat_xyzw) for p in starts]
                full = decisions(built[k], by_id, c, starts, sampler, "full")
                local = decisions(built[k], by_id, c, starts, sampler, "local")
                again = decisions(built[k], by_id, c, nudged, sampler, "full")
                total += len(starts)
                counts["local"] += len(starts) - len(full ^ local)
                counts["nudged"] += len(starts) - len(full ^ again)
            rec = {"k": k, "sampler": sampler, "candidates": total}
            rec.update({f"agree_{n}": v / total for n, v in counts.items()})
            payload.append(rec)
            rows.append(
                [
                    k,
                    sampler,
                    total,
                    f"{100 * rec['agree_local']:.1f} %",
                    f"{100 * rec['agree_nudged']:.1f} %",
                ]
            )
    table = print_table(
        "Accept/reject decisions that agree with full simulation, same structures and candidates",
        ["K", "sampler", "candidates", "local dynamics", "full, releases moved 1 um"],
        rows,
    )
    path = write_result("agreement", {"runs": payload, "seconds": time.perf_counter() - t0}, table)
    print(f"\nwrote {path} ({time.perf_counter() - t0:.0f} s)")


if __name__ == "__main__":
    main()
