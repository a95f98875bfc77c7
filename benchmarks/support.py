"""Support polygon from contact points vs from geometry, against a dense reference.

Shale stones (generated, seed 11) are dropped one on another (the lower one static, flat on
the ground); for each settled pair the support polygon is measured three ways: the engine's
contact points pooled over 10 steps (the paper), the geometric patch (drystack.support), and a
dense reference (200,000 samples on each collision surface, nearest-sample distances within the
same 1 mm gap). Prints a Markdown table and writes results/support.{json,md}.

    .venv/bin/python benchmarks/support.py --pairs 16
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import print_table, write_result  # noqa: E402

from drystack.feasible import FeasibleConfig, drop_and_settle  # noqa: E402
from drystack.geometry import Pose, support_polygon  # noqa: E402
from drystack.physics import World  # noqa: E402
from drystack.stonegen import generate_mesh  # noqa: E402
from drystack.stones import stone_from_mesh  # noqa: E402
from drystack.support import SupportConfig, support_patch, surface_mesh, surface_samples  # noqa: E402


def reference(upper, pose, lower, lower_pose, gap, n=200_000):
    mine = pose.apply(surface_samples(surface_mesh(upper, "collision"), n, seed=1))
    theirs = lower_pose.apply(surface_samples(surface_mesh(lower, "collision"), n, seed=2))
    d, _ = cKDTree(theirs).query(mine, distance_upper_bound=2 * gap)
    return support_polygon(mine[d <= gap])


def angle_deg(a, b) -> float:
    return float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(a, b)))))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=16)
    ap.add_argument("--stones", type=int, default=8)
    args = ap.parse_args()
    stones = [
        stone_from_mesh(generate_mesh("shale", 11, i), f"shale-{i:03d}") for i in range(args.stones)
    ]
    config = FeasibleConfig()
    methods = {
        "contacts": None,
        "geometric": SupportConfig(method="geometric"),
        "geometric, 2000 samples": SupportConfig(method="geometric", face_samples=2000),
        "geometric, mesh surface": SupportConfig(method="geometric", surface="mesh"),
    }
    rows_raw = {m: [] for m in methods}
    pairs = [(i, j) for i in range(args.stones) for j in range(args.stones) if i != j]
    done = 0
    for i, j in pairs:
        if done >= args.pairs:
            break
        lower, upper = stones[i], stones[j]
        with World() as w:
            b = w.add_stone(lower, Pose((0, 0, 0)), static=True)
            z = w.pose(b).apply(lower.vertices)[:, 2].min()
            w.set_pose(b, Pose((0, 0, -z + 0.0005)))
            top = w.pose(b).apply(lower.vertices)[:, 2].max()
            body = w.body(upper)
            w.set_static(body, False)
            start = Pose((0, 0, top - upper.vertices[:, 2].min() + 0.003))
            out = drop_and_settle(w, body, start, config, {})
            if not out.accepted:
                continue
            lower_pose = w.pose(b)
            ref = reference(upper, out.pose, lower, lower_pose, SupportConfig().gap_m)
            if ref is None or ref.area <= 0:
                continue
            done += 1
            structure = [(b, lower, lower_pose)]
            for name, sc in methods.items():
                if sc is None:
                    t = time.perf_counter()
                    poly = support_polygon(np.array([c.point for c in out.contacts]).reshape(-1, 3))
                    ms = 1e3 * (time.perf_counter() - t)
                else:
                    support_patch(upper, out.pose, structure, ground=w.ground, config=sc)  # cache
                    t = time.perf_counter()
                    for _ in range(5):
                        poly = support_patch(
                            upper, out.pose, structure, ground=w.ground, config=sc
                        ).polygon
                    ms = 1e3 * (time.perf_counter() - t) / 5
                area = 0.0 if poly is None else poly.area
                rows_raw[name].append(
                    {
                        "pair": [lower.id, upper.id],
                        "reference_cm2": ref.area * 1e4,
                        "area_cm2": area * 1e4,
                        "normal_error_deg": 90.0
                        if poly is None
                        else angle_deg(poly.normal, ref.normal),
                        "ms": ms,
                    }
                )
    header = [
        "support",
        "pairs",
        "median area cm^2",
        "median |area err| %",
        "90th pct |area err| %",
        "median normal err deg",
        "ms / pose",
    ]
    rows = []
    for name, r in rows_raw.items():
        err = [abs(x["area_cm2"] - x["reference_cm2"]) / x["reference_cm2"] * 100 for x in r]
        rows.append(
            [
                name,
                len(r),
                f"{np.median([x['area_cm2'] for x in r]):.2f}",
                f"{np.median(err):.1f}",
                f"{np.percentile(err, 90):.1f}",
                f"{np.median([x['normal_error_deg'] for x in r]):.2f}",
                f"{np.median([x['ms'] for x in r]):.2f}",
            ]
        )
    ref_med = np.median([x["reference_cm2"] for x in rows_raw["contacts"]])
    table = print_table(
        f"Support polygon vs a dense reference (shale on shale, median reference {ref_med:.2f} cm^2)",
        header,
        rows,
    )
    write_result("support", {"pairs": rows_raw}, table)


if __name__ == "__main__":
    main()
