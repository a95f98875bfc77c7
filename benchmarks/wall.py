"""Benchmark of the wall planner: plan N walls with different seeds (the default wall: 4 courses,
0.32 m, shale stones), then verify and shake each. Reports walls completed (every course with at
least 3 stones), stones per course, verify pass rate, shake survival, joints broken (of the
joints between two stones of a course above the first, those at least 2 cm along the wall from
the nearest joint of the course below; :data:`common.BROKEN_M`) and planning seconds per stone.
Prints a Markdown table; writes results/wall.json and results/wall.md. Resumable: walls already
in results/wall-runs/ are not planned again.

    python benchmarks/wall.py [--walls 5] [--stones 24] [--first-seed 1 | --seeds 1,4] [--shake-mm 2 --shake-hz 2]
                              [--support contacts|geometric] [--plan-drift MM] [--max-trials N]
                              [--level on|off] [--fresh-stand S] [--joints tight|loose]
                              [--orientations N] [--yaw-spread DEG] [--yaw DEG] [--tilt-test DEG]
                              [--reseat on|off] [--min-gap CM] [--dynamics full|local|frozen]
                              [--anchors on|off]

A stone count other than 24 (``--stones N``) names the result ``...-stonesN``.

With ``--support contacts`` Filters 2-3 use the engine's contact points (the paper) instead of
the geometric support patch (the default); ``--plan-drift MM`` sets the drift check's limit (0:
off), ``--max-trials N`` the stones tried per placement, ``--level off`` lays courses of random
stones and poses (the paper) instead of to a line, ``--fresh-stand S`` sets the fresh-world stand
check's seconds (0: off), ``--joints loose`` releases stones by their CoM over a band (the
paper) instead of laying them tight (``Wall.joint_m``), ``--orientations N`` releases N
orientations per position (``FeasibleConfig.orientations_per_position``), ``--yaw-spread DEG``
turns each stone's longest axis to within DEG of the wall's (stretchers;
``FeasibleConfig.flat_yaw_spread_deg``, 180: any yaw), or of ``--yaw DEG`` from it (90: headers,
across the wall; ``FeasibleConfig.flat_yaw_deg``), ``--tilt-test DEG`` sets the commit check's
base tilt (``PlannerConfig.tilt_test_deg``; 0: off), ``--reseat on`` puts the placed stones back
at their plan poses after each commit (``PlannerConfig.reseat``), ``--min-gap CM`` sets the
smallest gap a course fills (``Wall.min_gap_m``), ``--dynamics frozen`` settles the candidates
on a static structure, the commit checks standing it dynamic (``FeasibleConfig.dynamics``),
``--anchors on`` plans in an engine whose contacts keep their friction anchors
(``PhysicsConfig.friction_anchor``; every wall is verified and shaken at the engine settings it
was planned with). Their results are written to results/wall-reseat.*, results/wall-contacts.*,
results/wall-drift0.*, results/wall-trials16.*, results/wall-unlevelled.*, results/wall-frozen.*
and so on. The options retired in issue 43 (the load test, bed probes, ``--inward``,
``--centre-on-bed``, ``--fit-spans``, ``--min-bed``, ``--rebuilt-stand``, ``--course-retries``,
``--max-tilt``, ``--screen``, ``--reserve-top``, ``--bond*``, ``--quoins``) and the results
they wrote are in git tag ``lab-2026-12``. Each set of
settings keeps its walls in its own folder of results/wall-runs/, named by a hash of the planner
settings, the wall, the stone count and the shake, so that a changed default is never answered
from walls planned under the old one. The stones are planned as the plan file has them
(:func:`~drystack.plan.stage_stones`, as ``drystack wall`` does), so that seed 3 of the default
settings is ``make demo``'s wall; walls planned before that (their folders' hashes lack
``staged``) were planned with the stones as generated.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace

import numpy as np
from common import RESULTS, broken, joint_offsets, print_table, settings_digest, write_result

from drystack.argtypes import non_negative_float, positive_float, positive_int
from drystack.bench.towers import stone_set_hash
from drystack.feasible import DYNAMICS
from drystack.fileio import atomic_write_json
from drystack.plan import load_plan, save_plan, stage_stones
from drystack.planner import PlannerConfig, plan_wall
from drystack.stonegen import generate_mesh
from drystack.stones import stone_from_mesh
from drystack.support import SupportConfig
from drystack.targets import Wall
from drystack.verify import planned_physics, shake, verify


def settings(
    support: str | None = None,
    drift_mm: float | None = None,
    max_trials: int | None = None,
    level: bool | None = None,
    fresh_s: float | None = None,
    tight: bool | None = None,
    orientations: int | None = None,
    yaw_spread: float | None = None,
    yaw: float | None = None,
    tilt_test: float | None = None,
    reseat: bool | None = None,
    min_gap_cm: float | None = None,
    dynamics: str | None = None,
    anchors: bool | None = None,
) -> tuple[str, PlannerConfig, Wall]:
    """The name of the result, the planner settings and the wall for these options
    (``drift_mm``: the drift check's limit, 0 off, None the default)."""
    config = PlannerConfig()
    name = "wall"
    wall = Wall()
    if tight is not None and tight != (wall.joint_m is not None):
        wall = replace(wall, joint_m=Wall.joint_m if tight else None)
        name += "-tight" if tight else "-loose"
    wall, name = _override(
        wall, name, "min_gap_m", None if min_gap_cm is None else min_gap_cm / 100, "-mingap{:g}"
    )
    feasible, name = _override(
        config.feasible, name, "orientations_per_position", orientations, "-orient{}"
    )
    feasible, name = _override(feasible, name, "flat_yaw_spread_deg", yaw_spread, "-yaw{:g}")
    feasible, name = _override(feasible, name, "flat_yaw_deg", yaw, "-yawto{:g}")
    feasible, name = _override(feasible, name, "dynamics", dynamics, "-{}")
    config = replace(config, feasible=feasible)
    config, name = _override(config, name, "tilt_test_deg", tilt_test, "-tilttest{:g}")
    config, name = _override(config, name, "reseat", reseat, "-reseat" if reseat else "-unreseated")
    if drift_mm is not None:
        config = replace(config, plan_drift_m=drift_mm / 1000 if drift_mm > 0 else None)
        name += f"-drift{drift_mm:g}"
    config, name = _override(config, name, "max_trials", max_trials, "-trials{}")
    config, name = _override(config, name, "fresh_stand_s", fresh_s, "-fresh{:g}")
    if level is not None:
        config, name = _override(
            config, name, "level_courses", level, "-level" if level else "-unlevelled"
        )
    physics, name = _override(config.physics, name, "friction_anchor", anchors, "-anchored")
    config = replace(config, physics=physics)
    if support is not None and support != config.support.method:
        config = replace(config, support=SupportConfig(method=support))
        name += f"-{support}"
    return name, config, wall


def _override(settings, name: str, field: str, value, suffix: str):
    """``settings`` (a frozen dataclass) with ``field`` set to ``value`` and ``name`` with
    ``suffix.format(value)``; both as they are when ``value`` is None or already the field's
    value."""
    if value is None or value == getattr(settings, field):
        return settings, name
    return replace(settings, **{field: value}), name + suffix.format(value)


def run_one(
    seed: int,
    n_stones: int,
    shake_mm: float,
    shake_hz: float,
    name: str,
    config: PlannerConfig,
    wall: Wall,
) -> dict:
    stones = [
        stone_from_mesh(generate_mesh("shale", seed, i), f"shale-{i:03d}") for i in range(n_stones)
    ]
    digest = settings_digest(
        {
            "planner": config.to_json(),
            "wall": wall.to_json(),
            "stones": n_stones,
            "shake": [shake_mm, shake_hz],
            "staged": True,
            # stones changed by the code (their last bits) are other walls: planned again
            "stone_set_sha256": stone_set_hash(stones),
        }
    )
    folder = RESULTS / "wall-runs" / f"{name}-{digest}" / f"seed-{seed}"
    done = folder / "result.json"
    if done.exists():
        result = json.loads(done.read_text())
        if "joint_offsets_m" not in result and (folder / "plan.json").exists():
            # walls planned before the column: measured from their plan files
            result["joint_offsets_m"] = joint_offsets(load_plan(folder / "plan.json"), wall)
        return result
    # planned with the stones as the plan file has them, as `drystack wall` does: seed 3 is the demo
    stones = stage_stones(stones, folder)
    plan = plan_wall(stones, wall, config=config, seed=seed)
    plan = load_plan(save_plan(plan, folder / "plan.json"))  # verify what the file says
    physics = planned_physics(plan)  # as `drystack verify` rebuilds it
    ver = verify(plan, seconds=5.0, tolerance_m=0.01, physics=physics)
    sh = shake(
        plan, amplitude_m=shake_mm / 1000, frequency_hz=shake_hz, seconds=5.0, physics=physics
    )
    per = plan.stones_per_course()
    result = {
        "seed": seed,
        "stones_per_course": per,
        "complete": len(per) == 4 and min(per) >= 3,
        "stones": len(plan.steps),
        "verify_passed": ver.passed,
        "max_displacement_m": ver.max_displacement_m,
        "shake_survived": not sh.failed,
        "shake_failure_s": sh.failure_time_s,
        "planning_seconds": plan.metrics["planning_seconds"],
        "seconds_per_stone": plan.metrics["seconds_per_stone"],
        "candidates": plan.metrics["candidates"],
        "joint_offsets_m": joint_offsets(plan, wall),
    }
    atomic_write_json(done, result)
    return result


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--walls", type=int, default=5)
    ap.add_argument("--stones", type=int, default=24)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument(
        "--seeds",
        type=lambda t: [int(x) for x in t.split(",")],
        default=None,
        metavar="S,S,...",
        help="these seeds instead of --walls from --first-seed",
    )
    ap.add_argument("--shake-mm", type=float, default=2.0)
    ap.add_argument("--shake-hz", type=float, default=2.0)
    ap.add_argument("--support", choices=("contacts", "geometric"), default=None)
    ap.add_argument("--plan-drift", type=non_negative_float, default=None, metavar="MM")
    ap.add_argument("--max-trials", type=positive_int, default=None, metavar="N")
    ap.add_argument("--level", choices=("on", "off"), default=None)
    ap.add_argument("--fresh-stand", type=non_negative_float, default=None, metavar="S")
    ap.add_argument("--joints", choices=("tight", "loose"), default=None)
    ap.add_argument("--orientations", type=positive_int, default=None, metavar="N")
    ap.add_argument("--yaw-spread", type=non_negative_float, default=None, metavar="DEG")
    ap.add_argument("--yaw", type=float, default=None, metavar="DEG")
    ap.add_argument("--tilt-test", type=non_negative_float, default=None, metavar="DEG")
    ap.add_argument("--reseat", choices=("on", "off"), default=None)
    ap.add_argument("--min-gap", type=positive_float, default=None, metavar="CM")
    ap.add_argument("--dynamics", choices=DYNAMICS, default=None)
    ap.add_argument("--anchors", choices=("on", "off"), default=None)
    args = ap.parse_args()

    def on(value: str | None) -> bool | None:
        return None if value is None else value in ("on", "tight")

    name, config, wall = settings(
        support=args.support,
        drift_mm=args.plan_drift,
        max_trials=args.max_trials,
        level=on(args.level),
        fresh_s=args.fresh_stand,
        tight=on(args.joints),
        orientations=args.orientations,
        yaw_spread=args.yaw_spread,
        yaw=args.yaw,
        tilt_test=args.tilt_test,
        reseat=on(args.reseat),
        min_gap_cm=args.min_gap,
        dynamics=args.dynamics,
        anchors=on(args.anchors),
    )
    if args.stones != 24:
        name += f"-stones{args.stones}"
    results = []
    seeds = args.seeds or range(args.first_seed, args.first_seed + args.walls)
    for seed in seeds:
        r = run_one(seed, args.stones, args.shake_mm, args.shake_hz, name, config, wall)
        print(
            f"seed {seed}: courses {r['stones_per_course']}, verify {'pass' if r['verify_passed'] else 'FAIL'}, {r['planning_seconds']:.0f} s",
            flush=True,
        )
        results.append(r)
    rows = [
        [
            r["seed"],
            " ".join(map(str, r["stones_per_course"])),
            "yes" if r["complete"] else "no",
            "pass" if r["verify_passed"] else "FAIL",
            f"{r['max_displacement_m'] * 1000:.1f}",
            "yes" if r["shake_survived"] else f"no ({r['shake_failure_s']:.1f} s)",
            broken([r]),
            f"{r['planning_seconds']:.0f}",
            f"{r['seconds_per_stone']:.1f}",
        ]
        for r in results
    ]
    n = len(results)
    rows.append(
        [
            "all",
            " ".join(
                f"{np.mean([r['stones_per_course'][c] if c < len(r['stones_per_course']) else 0 for r in results]):.1f}"
                for c in range(4)
            ),
            f"{sum(r['complete'] for r in results)}/{n}",
            f"{sum(r['verify_passed'] for r in results)}/{n}",
            f"{np.median([r['max_displacement_m'] for r in results]) * 1000:.1f}",
            f"{sum(r['shake_survived'] for r in results)}/{n}",
            broken(results),
            f"{np.mean([r['planning_seconds'] for r in results]):.0f}",
            f"{np.mean([r['seconds_per_stone'] for r in results]):.1f}",
        ]
    )
    table = print_table(
        f"Default wall (0.32 m x 0.07 m, 4 courses, {args.stones} shale stones), settings "
        f"'{name}' (support {config.support.method}, {config.max_trials} trials per placement), "
        f"shake {args.shake_mm:g} mm at {args.shake_hz:g} Hz",
        [
            "seed",
            "stones per course",
            "complete",
            "verify",
            "max disp. (mm)",
            "shake survived",
            "joints broken",
            "planning s",
            "s / stone",
        ],
        rows,
    )
    path = write_result(
        name, {"walls": results, "planner": config.to_json(), "wall": Wall().to_json()}, table
    )
    print(f"\nwrote {path}")


if __name__ == "__main__":
    main()
