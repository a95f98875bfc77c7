"""``drystack tower``: plan one vertical tower with a method of the tower experiment, write
it, rebuild it from its file and say whether it stands. Its planner options are those of
``drystack bench towers`` (:mod:`drystack.bench.commands`)."""

from __future__ import annotations

import numpy as np
from rich.table import Table

from drystack.argtypes import positive_int
from drystack.bench.commands import tower_options, tower_setup, weights_for
from drystack.cli.common import (
    add_stone_source,
    candidate_pool,
    console,
    load_stones,
    out_folder,
    progress_bar,
    write_outputs,
)


def cmd_tower(args) -> int:
    from drystack.plan import stage_stones
    from drystack.policies import tower_policy
    from drystack.towers import method_config, plan_tower
    from drystack.verify import verify

    out = out_folder(args.out)
    tower, config = tower_setup(args)
    config = method_config(args.method, config)
    weights = weights_for(args, args.method == "weighted")
    stones = load_stones(args)
    out.mkdir(parents=True, exist_ok=True)
    stones = stage_stones(stones, out)
    policy = tower_policy(args.method, weights, local_search=not args.no_local_search)
    with (
        candidate_pool(args.workers) as pool,
        progress_bar(f"planning a tower ({args.method})", tower.max_stones) as update,
    ):
        plan = plan_tower(
            stones,
            tower,
            policy,
            config,
            seed=args.seed,
            progress=lambda d, t, w: update(d, t),
            pool=pool,
        )
    paths = write_outputs(plan, out, "tower", args.gif)
    from drystack.plan import load_plan

    report = verify(load_plan(paths["plan"]), seconds=5.0, tolerance_m=0.01, physics=config.physics)
    m = plan.metrics
    table = Table(title=f"tower, method {args.method}, seed {args.seed}")
    for col in (
        "stone",
        "id",
        "trial",
        "|X_F|",
        "chosen from",
        "area (cm^2)",
        "|r| (cm)",
        "|n.v|",
        "top slope (deg)",
        "verify (mm)",
    ):
        table.add_column(col, justify="left" if col == "id" else "right")
    for k, (s, d) in enumerate(zip(plan.steps, report.stones)):
        f = s.features
        table.add_row(
            str(k + 1),
            s.stone,
            str(s.trial),
            str(s.filter_sizes.get("X_F", 0)),
            str(list(s.filter_sizes.values())[-1]),
            f"{f['support_area_m2'] * 1e4:.2f}",
            f"{(f['distance_to_previous_m'] or 0) * 100:.1f}",
            f"{f['thrust_alignment']:.3f}",
            f"{np.degrees(f['top_slope_rad']):.1f}",
            f"{d.displacement_m * 1000:.2f}",
        )
    console.print(table, width=None if console.is_terminal else 150)
    verdict = "[green]stands[/green]" if report.passed else "[red]does not stand[/red]"
    console.print(
        f"{m['stones_placed']} stones, stopped: {m['stop_reason']}; height {m['height_m'] * 100:.1f} cm; "
        f"{m['candidates']} candidates, {m['planning_seconds']:.0f} s; rebuilt from plan.json it {verdict} "
        f"(largest displacement {report.max_displacement_m * 1000:.1f} mm in 5 s)",
        soft_wrap=True,
    )
    for p in paths.values():
        console.print(f"wrote {p}")
    return 0


def register(subparsers) -> None:
    """Add ``drystack tower`` to the parser."""
    from drystack.policies import EXTRA_TOWER_METHODS, TOWER_METHODS

    tw = subparsers.add_parser(
        "tower",
        help="plan one vertical tower with a method of the tower experiment; plan, picture, verify",
        description=(
            "Plan a vertical tower (Section 4.2.1): each stone on top of the previous one, chosen "
            "by METHOD among its feasible poses; write plan.json, tower.png and tower.glb, then "
            "rebuild the plan from its file and check that it stands."
        ),
    )
    add_stone_source(tw)
    tw.add_argument("--method", choices=(*TOWER_METHODS, *EXTRA_TOWER_METHODS), default="proposed")
    tower_options(tw)
    tw.add_argument(
        "--no-local-search",
        action="store_true",
        help="weighted: skip the local pose search around the best candidate",
    )
    tw.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="processes that evaluate each placement's candidates (the same plan, bit for bit)",
    )
    tw.add_argument("--gif", action="store_true", help="also write tower.gif of the build order")
    tw.add_argument("--out", required=True, metavar="DIR")
    tw.set_defaults(func=cmd_tower)
