"""The named wall variants side by side on the same stones and seeds: each plans the default
wall (0.32 m x 0.07 m, 4 courses) from generated stones, and every wall is verified (rebuilt from
its file, 5 s, 10 mm), shaken (2 mm at 2 Hz across, 5 s) and tilted (the tilt margin), with the
wall-quality figures of :func:`drystack.walls.quality.quality`. Prints a Markdown table and
writes results/<name>.json and .md. Resumable: each wall is kept in results/<name>-runs/ and
not planned again (a wall of changed stones, settings or planner code is).

    python benchmarks/wall_variants.py [--variants mason,greedy,paper] [--seeds 1-10]
                                       [--generate shale:24] [--workers 2] [--name wall-variants]
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from common import RESULTS, print_table, settings_digest, write_result

from drystack.bench.towers import stone_set_hash
from drystack.commands import candidate_pool, parse_generate
from drystack.fileio import atomic_write_json
from drystack.plan import load_plan, save_plan, stage_stones
from drystack.planner import plan_wall
from drystack.stonegen import generate_mesh
from drystack.stones import stone_from_mesh
from drystack.targets import Wall
from drystack.variants import wall_variant
from drystack.verify import planned_physics, shake, verify
from drystack.walls.mason import plan_mason_wall
from drystack.walls.quality import quality, tilt_margin_deg


def seeds_of(spec: str) -> list[int]:
    """``1-10`` or ``1,4,7``."""
    if "-" in spec:
        lo, hi = spec.split("-")
        return list(range(int(lo), int(hi) + 1))
    return [int(s) for s in spec.split(",")]


PLANNER_SOURCES = (
    "walls/*.py",
    "commit.py",
    "planner.py",
    "planner_config.py",
    "wall_courses.py",
    "motion.py",
    "feasible.py",
    "feasible_config.py",
    "orientations.py",
    "physics.py",
    "policies.py",
    "verify.py",
)
"""The planners' code: a kept wall planned by other code is planned again."""


def planner_code_hash() -> str:
    import hashlib
    from pathlib import Path

    import drystack

    root = Path(drystack.__file__).parent
    h = hashlib.sha256()
    for pattern in PLANNER_SOURCES:
        for path in sorted(root.glob(pattern)):
            h.update(path.read_bytes())
    return h.hexdigest()[:12]


def settings_of(variant) -> dict:
    config = variant.settings()
    return config.to_json()


def plan_one(name: str, kind: str, count: int, seed: int, wall: Wall, workers: int, runs) -> dict:
    variant = wall_variant(name)
    stones = [
        stone_from_mesh(generate_mesh(kind, seed, i), f"{kind}-{i:03d}") for i in range(count)
    ]
    digest = settings_digest(
        {
            "settings": settings_of(variant),
            "wall": wall.to_json(),
            "stones": stone_set_hash(stones),
            "code": planner_code_hash(),
        }
    )
    folder = runs / name / f"{kind}{count}-seed{seed}-{digest}"
    done = folder / "result.json"
    if done.exists():
        return json.loads(done.read_text())
    folder.mkdir(parents=True, exist_ok=True)
    stones = stage_stones(stones, folder)
    config = variant.settings()
    with candidate_pool(workers) as pool:
        t0 = time.perf_counter()
        if variant.planner == "mason":
            plan = plan_mason_wall(stones, wall, config, seed=seed, pool=pool)
        else:
            plan = plan_wall(stones, wall, config=config, seed=seed, pool=pool)
        seconds = time.perf_counter() - t0
    plan = load_plan(save_plan(plan, folder / "plan.json"))
    physics = planned_physics(plan)
    v = verify(plan, 5.0, 0.01, physics)
    sh = shake(plan, 0.002, 2.0, 5.0, physics=physics)
    q = quality(plan, wall)
    result = {
        "variant": name,
        "seed": seed,
        "stones": f"{kind}:{count}",
        "workers": workers,
        "seconds": seconds,
        "stones_placed": len(plan.steps),
        "seconds_per_stone": seconds / max(1, len(plan.steps)),
        "verify_passed": v.passed,
        "verify_max_m": v.max_displacement_m,
        "shake_survived": not sh.failed,
        "tilt_margin_deg": tilt_margin_deg(plan, physics),
        **q,
    }
    atomic_write_json(done, result)
    return result


def row(name: str, results: list[dict], baseline: dict[int, dict] | None) -> list:
    n = len(results)
    per_course = np.mean([r["stones_per_course"] for r in results], axis=0)
    joints = sum(r["joints"] for r in results)
    broken = sum(r["joints_broken"] for r in results)
    placed = sum(r["stones_placed"] for r in results)
    per_stone = sum(r["seconds"] for r in results) / max(1, placed)
    speed = "-"
    if baseline:
        base = [baseline[r["seed"]] for r in results if r["seed"] in baseline]
        if base:
            b = sum(x["seconds"] for x in base) / max(1, sum(x["stones_placed"] for x in base))
            speed = f"{b / per_stone:.1f}x"
    return [
        name,
        n,
        " ".join(f"{v:.1f}" for v in per_course),
        f"{sum(r['complete'] and r['widest_opening_m'] <= 0.03 for r in results)}/{n}",
        f"{sum(r['complete'] for r in results)}/{n}",
        f"{sum(r['verify_passed'] for r in results)}/{n}",
        f"{sum(r['shake_survived'] for r in results)}/{n}",
        f"{broken}/{joints}" + (f" ({100 * broken / joints:.0f} %)" if joints else ""),
        f"{max(r['widest_opening_m'] for r in results) * 1000:.0f}",
        f"{np.mean([r['filling_ratio'] for r in results]):.3f}",
        f"{np.mean([r['levelness_m'] for r in results]) * 1000:.1f}",
        f"{np.median([r['tilt_margin_deg'] for r in results]):.1f}",
        f"{per_stone:.1f}",
        speed,
    ]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default="mason,greedy,paper")
    ap.add_argument("--seeds", default="1-10")
    ap.add_argument("--generate", default="shale:24", metavar="KIND:N")
    ap.add_argument("--courses", type=int, default=4)
    ap.add_argument("--length", type=float, default=0.32)
    ap.add_argument("--thickness", type=float, default=0.07)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--name", default="wall-variants")
    args = ap.parse_args()
    kind, count = parse_generate(args.generate)
    wall = Wall(length_m=args.length, thickness_m=args.thickness, courses=args.courses)
    names = [v.strip() for v in args.variants.split(",") if v.strip()]
    for n in names:
        wall_variant(n)  # a one-line error for an unknown name, before any wall is planned
    runs = RESULTS / f"{args.name}-runs"
    seeds = seeds_of(args.seeds)
    results: dict[str, list[dict]] = {n: [] for n in names}
    for seed in seeds:
        for n in names:
            r = plan_one(n, kind, count, seed, wall, args.workers, runs)
            results[n].append(r)
            print(
                f"{n} seed {seed}: {r['stones_per_course']} verify {r['verify_passed']} "
                f"shake {r['shake_survived']} {r['seconds_per_stone']:.1f} s/stone",
                flush=True,
            )
    paper = {r["seed"]: r for r in results.get("paper", [])}
    header = [
        "variant",
        "walls",
        "stones per course",
        "complete, no opening > 30 mm",
        "3+ every course",
        "verify",
        "shake",
        "joints broken",
        "widest opening (mm)",
        "filling",
        "levelness (mm)",
        "tilt margin (deg, median)",
        "s / stone",
        "faster / stone than paper",
    ]
    rows = [row(n, results[n], paper if n != "paper" else None) for n in names]
    title = (
        f"Wall variants: {wall.length_m:g} m x {wall.thickness_m:g} m, {wall.courses} courses, "
        f"{kind}:{count}, seeds {args.seeds}, {args.workers} workers"
    )
    table = print_table(title, header, rows)
    write_result(args.name, {"results": results}, table)


if __name__ == "__main__":
    main()
