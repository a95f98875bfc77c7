"""Command-line entry of the wall experiment (``drystack bench wall-ablation``)."""

from __future__ import annotations

from pathlib import Path

from drystack.argtypes import positive_float, positive_int
from drystack.bench.commands import source_of, variant_names

# drystack.cli imports this module while it builds its parser, so everything of drystack's is
# imported inside the command functions; only the light argtypes and the tower commands' helpers
# are not. Like every subsystem, it never imports the CLI.


def cmd_bench_wall_ablation(args) -> int:
    """``drystack bench wall-ablation``: the variants of the paper's wall filter on the same
    walls, each verified and shaken."""
    import math
    import time
    from dataclasses import replace

    from rich.table import Table

    from drystack.bench.executor import Executor
    from drystack.bench.wall_ablation import (
        MIN_COURSE_STONES,
        WallAblation,
        paired_wall_difference,
        read_wall_rows,
        run_wall_ablation,
        summarise_walls,
        wanted_rows,
        write_wall_ablation_reports,
    )
    from drystack.commands import load_stones
    from drystack.console import console, err_console, progress_bar
    from drystack.errors import DrystackError
    from drystack.planner import PlannerConfig
    from drystack.support import SupportConfig
    from drystack.targets import Wall

    executor = Executor(args.executor, args.workers, args.address)
    try:
        wall = Wall(length_m=args.length, thickness_m=args.thickness, courses=args.courses)
    except ValueError as e:
        raise DrystackError(str(e)) from None
    base = PlannerConfig()
    config = replace(
        base,
        support=SupportConfig(method=args.support or base.support.method),
        max_trials=args.max_trials or base.max_trials,
    )
    if not args.stones and not args.generate:
        args.generate = "shale:24"  # the demo's stone set
    experiment = WallAblation(
        tuple(load_stones(args)),
        args.seed,
        wall,
        config,
        shake_amplitude_m=args.shake_mm / 1000,
        shake_frequency_hz=args.shake_hz,
    )
    table = experiment.variants()
    names = variant_names(args.variants, table)
    out = Path(args.out)
    address = f" --address {args.address}" if args.address else ""
    command = (
        f"drystack bench wall-ablation --variants {args.variants} --walls {args.walls} "
        f"{source_of(args)} --seed {args.seed} --length {args.length:g} --thickness "
        f"{args.thickness:g} --courses {args.courses} --support {config.support.method} "
        f"--max-trials {config.max_trials} --shake-mm {args.shake_mm:g} --shake-hz "
        f"{args.shake_hz:g} --executor {args.executor}{address} --workers {args.workers} "
        f"--out {args.out}"
    )
    e = experiment

    def note(rows):
        return (
            f"{len(rows)} walls; wall i of every variant has the same seed. Stones: those that "
            f"stood, within {1000 * e.verify_tolerance_m:g} mm of their planned poses after "
            f"{e.verify_seconds:g} s rebuilt from the plan (planned: all the plan placed). "
            f"Complete: every course with at least {MIN_COURSE_STONES} stones. Verified: every "
            f"stone stood. Shake: {args.shake_mm:g} mm at {args.shake_hz:g} Hz across the wall "
            f"for {e.shake_seconds:g} s. Command: `{command}`."
        )

    def write(rows):
        return write_wall_ablation_reports(rows, table, out, note(rows))

    t0 = time.perf_counter()
    with progress_bar("walls", len(names) * args.walls) as update:

        def progress(done, total, row):
            update(done, total)
            if row is not None:
                write(wanted_rows(read_wall_rows(out / "walls.csv"), names, args.walls))
                if not err_console.is_terminal:
                    err_console.print(
                        f"[{done}/{total}] {row['variant']} wall {row['wall']}: {row['per_course']} "
                        f"(verify {'pass' if row['verified'] else 'FAIL'}, shake "
                        f"{'survived' if row['shake_survived'] else 'failed'}, {row['seconds']:.0f} s)",
                        highlight=False,
                        markup=False,
                        soft_wrap=True,
                    )

        try:
            rows = run_wall_ablation(experiment, names, args.walls, out, executor, progress)
        except KeyboardInterrupt:
            kept = wanted_rows(read_wall_rows(out / "walls.csv"), names, args.walls)
            write(kept)
            err_console.print(
                f"interrupted: {len(kept)} walls kept in {out / 'walls.csv'}; run the same command to resume"
            )
            raise
    md, png = write(rows)
    shown = Table(title=f"Ablation of the wall filter ({args.walls} walls per variant)")
    for col in (
        "variant",
        "walls",
        "mean stones",
        "minus paper (paired)",
        "complete",
        "verified",
        "shake",
    ):
        shown.add_column(col, justify="left" if col == "variant" else "right")
    for s in summarise_walls(rows, list(table)):
        _, d, h = paired_wall_difference(rows, s.variant, "paper")
        shown.add_row(
            s.variant,
            str(s.walls),
            f"{s.mean_stones:.2f}",
            ""
            if s.variant == "paper" or math.isnan(d)
            else f"{d:+.2f}"
            if math.isnan(h)
            else f"{d:+.2f} ({d - h:+.2f} to {d + h:+.2f})",
            f"{s.complete}/{s.walls}",
            f"{s.verified}/{s.walls}",
            f"{s.shake_survived}/{s.walls}",
        )
    console.print(shown)
    console.print(f"{time.perf_counter() - t0:.0f} s for the walls run now")
    for p in (out / "walls.csv", md, png):
        console.print(f"wrote {p}")
    return 0


def register(bench_subparsers) -> None:
    """Add ``drystack bench wall-ablation`` to the ``drystack`` parser."""
    from drystack.commands import add_stone_source
    from drystack.planner import PlannerConfig
    from drystack.support import SUPPORT_METHODS
    from drystack.targets import Wall

    planner, w = PlannerConfig(), Wall()
    wa = bench_subparsers.add_parser(
        "wall-ablation",
        help="the paper's wall filter with each filter removed, reordered, other support",
        description=(
            "Plan WALLS walls per variant of the paper's wall filter (each of Filters 1-5 "
            "removed, the five reversed, no filter, the other support polygon, the broadest stones "
            "tried first), wall i of every "
            "variant from the same seed; verify and shake each, and write walls.csv, "
            "wall-ablation.md and wall-ablation.png to --out. An interrupted run resumes: run "
            "the same command again. Default stones: --generate shale:24 (the demo's)."
        ),
    )
    add_stone_source(wa)
    wa.add_argument("--variants", default="all", help="all, or a comma-separated list")
    wa.add_argument("--walls", type=positive_int, default=6, help="walls per variant")
    wa.add_argument("--seed", type=int, default=0)
    wa.add_argument("--length", type=positive_float, default=w.length_m, help="wall length, m")
    wa.add_argument("--thickness", type=positive_float, default=w.thickness_m, help="m")
    wa.add_argument("--courses", type=positive_int, default=w.courses)
    wa.add_argument(
        "--support",
        choices=SUPPORT_METHODS,
        default=None,
        help=f"the planner's support polygon (default {planner.support.method}; the variant "
        "support-... uses the other)",
    )
    wa.add_argument(
        "--max-trials",
        type=positive_int,
        default=None,
        help=f"stones tried per placement (default {planner.max_trials})",
    )
    wa.add_argument("--shake-mm", type=positive_float, default=2.0, help="shake amplitude, mm")
    wa.add_argument("--shake-hz", type=positive_float, default=2.0, help="shake frequency, Hz")
    wa.add_argument("--workers", type=positive_int, default=1, help="parallel processes")
    wa.add_argument("--executor", choices=("local", "ray"), default="local")
    wa.add_argument("--address", metavar="ADDR", help="a running Ray cluster")
    wa.add_argument("--out", required=True, metavar="DIR")
    wa.set_defaults(func=cmd_bench_wall_ablation)
