"""The engine's rate and a tall stack (issue 8): does a block tower stand still, and does the
next stone's feasible test accept anything on it, at other engine rates and solver iterations?

The tower: tower TOWER of METHOD in the tower experiment of ``--generate KIND:23 --seed SEED
--max-stones 16`` (``drystack bench towers``' job, planned at the default engine settings,
240 Hz and 50 solver iterations; kept, not committed, in results/engine-rate/, so that a rerun
reuses it). For each setting (HZ:ITERATIONS) the tower is rebuilt from the plan in a fresh world at
that setting and stands 1 s (its largest displacement is reported), then the next stone (the
broadest one not in it, as broad-first tries it) runs the feasible test over it:
CANDIDATES of its release poses, drawn from the same random stream at every setting, the test's step counts scaled with the rate
(:meth:`drystack.towers.TowerConfig.at_rate`), so that its durations stay the same. Prints a
Markdown table and writes results/engine-rate.{json,md}.

    .venv/bin/python benchmarks/engine_rate.py [--settings 240:50,480:50] [--candidates 24]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS, print_table, write_result  # noqa: E402

from drystack.bench.towers import Experiment  # noqa: E402
from drystack.feasible import feasible_poses  # noqa: E402
from drystack.geometry import translation_distance  # noqa: E402
from drystack.physics import World  # noqa: E402
from drystack.plan import load_plan, save_plan  # noqa: E402
from drystack.policies import tower_policy  # noqa: E402
from drystack.stonegen import generate_mesh  # noqa: E402
from drystack.stones import stone_from_mesh  # noqa: E402
from drystack.targets import Tower  # noqa: E402
from drystack.towers import TowerConfig, plan_tower  # noqa: E402
from drystack.verify import rebuild  # noqa: E402


def the_tower(kind: str, seed: int, method: str, index: int):
    """The experiment's stones and the planned tower (planned once, then read back)."""
    stones = tuple(
        stone_from_mesh(generate_mesh(kind, seed, i), f"{kind}-{i:03d}") for i in range(23)
    )
    job = Experiment(stones, seed, Tower(max_stones=16), TowerConfig()).job(method, index)
    path = RESULTS / "engine-rate" / f"{kind}-{seed}-{method}-{index}" / "plan.json"
    if not path.exists():
        plan = plan_tower(list(job.stones), job.tower, tower_policy(method), job.config, job.seed)
        save_plan(plan, path)
    return job, load_plan(path)


def measure(job, plan, hz: float, iterations: int, candidates: int) -> dict:
    config = job.config.at_rate(hz)
    config = replace(config, physics=replace(config.physics, solver_iterations=iterations))
    used = {s.stone for s in plan.steps}
    nxt = max((s for s in job.stones if s.id not in used), key=lambda s: s.footprint_m2)
    with World(config.physics) as world:
        bodies = rebuild(world, plan)
        before = {b: world.pose(b) for b in bodies.values()}
        world.step(int(round(1.0 / config.physics.timestep_s)))
        drift = max(translation_distance(p, world.pose(b)) for b, p in before.items())
        top = world.pose(bodies[plan.steps[-1].stone]).p[:2]
        t0 = time.perf_counter()
        run = feasible_poses(
            world,
            nxt,
            job.tower.region(top),
            config.feasible,
            np.random.default_rng(0),
            releases=candidates,
        )
        seconds = time.perf_counter() - t0
    return {
        "hz": hz,
        "solver_iterations": iterations,
        "stand_drift_m": drift,
        "candidates": run.tried,
        "accepted": len(run.poses),
        "reasons": dict(run.reasons),
        "ms_per_candidate": 1e3 * seconds / max(1, run.tried),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--generate", default="block", help="stone kind (23 stones)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--method", default="broad-filter")
    ap.add_argument("--tower", type=int, default=0, help="the experiment's tower index")
    ap.add_argument("--candidates", type=int, default=24)
    ap.add_argument("--settings", default="240:50,240:100,240:150,240:300,480:50,480:100")
    args = ap.parse_args()
    job, plan = the_tower(args.generate, args.seed, args.method, args.tower)
    runs = []
    for item in args.settings.split(","):
        hz, iterations = item.split(":")
        runs.append(measure(job, plan, float(hz), int(iterations), args.candidates))
        print(f"{item}: done", flush=True)
    base = runs[0]["ms_per_candidate"]
    rows = [
        [
            f"{r['hz']:g}",
            r["solver_iterations"],
            f"{1e3 * r['stand_drift_m']:.2f}",
            f"{r['accepted']} / {r['candidates']}",
            ", ".join(f"{k} {v}" for k, v in sorted(r["reasons"].items()) if k != "accepted"),
            f"{r['ms_per_candidate']:.0f}",
            f"{r['ms_per_candidate'] / base:.1f}x",
        ]
        for r in runs
    ]
    table = print_table(
        f"A {len(plan.steps)}-stone {args.generate} tower (seed {args.seed}, {args.method} tower "
        f"{args.tower}) rebuilt at each engine setting: its drift standing 1 s, and the next "
        "stone's feasible test on it",
        [
            "Hz",
            "solver iterations",
            "drift in 1 s (mm)",
            "accepted",
            "rejected because",
            "ms / candidate",
            "cost",
        ],
        rows,
    )
    write_result("engine-rate", {"runs": runs}, table)


if __name__ == "__main__":
    main()
