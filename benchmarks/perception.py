"""Benchmark of pose detection (Section 3.3) on simulated wrist RGB-D views: success rate
(< 5 deg and < 5 mm), median and 90th-percentile errors, flips and seconds per detection, for
generated shale, cobble and block stones with the default depth noise (1 mm at 0.4 m) and
camera-pose error (2 mm, 0.5 deg). Prints a Markdown table and writes results/perception.json
and results/perception.md.

    python benchmarks/perception.py [--trials 40] [--stones 10] [--kinds shale,cobble,block] [--seed 0]
"""

from __future__ import annotations

import argparse
import time

from common import print_table, write_result

from drystack.perception.bench import BenchConfig, experiment, table_rows
from drystack.stonegen import generate_mesh
from drystack.stones import stone_from_mesh


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=40, help="trials per stone kind")
    ap.add_argument("--stones", type=int, default=10, help="stones per kind (used in turn)")
    ap.add_argument("--kinds", default="shale,cobble,block")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    sets = {
        kind: [
            stone_from_mesh(generate_mesh(kind, args.seed, i), f"{kind}-{i:03d}")
            for i in range(args.stones)
        ]
        for kind in args.kinds.split(",")
    }
    config = BenchConfig(trials=args.trials, seed=args.seed)
    t0 = time.perf_counter()

    def progress(kind: str, done: int, total: int) -> None:
        if done == total or done % 10 == 0:
            print(f"  {kind}: {done}/{total} ({time.perf_counter() - t0:.0f} s)", flush=True)

    result = experiment(sets, config, progress)
    header, rows = table_rows(result["kinds"])
    table = print_table(
        f"Pose detection on simulated wrist views ({config.view_plan.views} views at "
        f"{config.view_plan.distance_m:g} m, depth noise 1 mm at 0.4 m, camera pose error "
        "2 mm / 0.5 deg; success: < 5 deg and < 5 mm)",
        header,
        rows,
    )
    k = result["kinds"]
    notes = (
        "\n\nSeconds per detection: `detect_pose` alone (table removal, merge, registration, "
        "flip guard), on one Open3D thread; each stone's mesh model (samples + FPFH) is prepared "
        "once per stone and not counted, nor are the settling and rendering of the views "
        "(~0.5 s a trial). Flips: detections that ended a half or quarter turn off; "
        "(caught): detections the flip guard turned from the global registration's flipped "
        "match to the right one. Untrusted: results flagged not trustworthy (wrong: of those, "
        "how many were really wrong). Smallest fitness gap to the best alternative pose among "
        "right answers: "
        + ", ".join(f"{kind} {v['min_flip_gap_when_right']:.3f}" for kind, v in k.items())
        + f". Total wall time {time.perf_counter() - t0:.0f} s."
    )
    print(notes.strip())
    path = write_result("perception", result, table + notes)
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
