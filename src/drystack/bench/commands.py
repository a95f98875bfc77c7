"""Command-line entries of the tower experiments (``drystack bench towers``, ``drystack bench
ablation``) and the tower planner's options, which ``drystack tower`` (:mod:`drystack.cli.tower`)
shares; the wall ablation's are :mod:`drystack.bench.wall_commands`'."""

from __future__ import annotations

import argparse
from pathlib import Path

from drystack.argtypes import non_negative_float, positive_float, positive_int
from drystack.data import data_file

# drystack.cli imports this module while it builds its parser, so everything of drystack's is
# imported inside the command functions; only the light argtypes and data are not. Like every
# subsystem, it never imports the CLI: its shared helpers are drystack.console's and
# drystack.commands'.

DEFAULT_WEIGHTS = data_file("weighted_weights.json")


def _methods(spec: str) -> list[str]:
    from drystack.errors import DrystackError
    from drystack.policies import EXTRA_TOWER_METHODS, TOWER_METHODS

    if spec == "all":
        return list(TOWER_METHODS)
    known = (*TOWER_METHODS, *EXTRA_TOWER_METHODS)
    methods = [m.strip() for m in spec.split(",") if m.strip()]
    bad = [m for m in methods if m not in known]
    if bad or not methods:
        raise DrystackError(
            f"unknown method '{bad[0] if bad else spec}' (choose from all, {', '.join(known)})"
        )
    return list(dict.fromkeys(methods))


def tower_setup(args):
    from dataclasses import replace

    from drystack.errors import DrystackError
    from drystack.support import SupportConfig
    from drystack.targets import Tower
    from drystack.towers import TowerConfig

    try:
        tower = Tower(footprint_m=args.footprint, max_stones=args.max_stones)
    except ValueError as e:
        raise DrystackError(str(e)) from None
    base = TowerConfig()
    config = replace(
        base,
        feasible=replace(
            base.feasible,
            orientations_per_position=args.orientations,
            dynamics=args.dynamics,
            clearance_m=args.clearance_mm / 1000.0,
        ),
        max_trials=args.max_trials,
        support=SupportConfig(method=args.support),
        fresh_stand_s=args.fresh_stand,
        stone_order=args.stone_order,
        verify_commit_s=args.verify_commit,
    )
    config = config.at_rate(args.physics_hz)  # the same settings at the default rate
    config = replace(config, physics=replace(config.physics, friction_anchor=args.friction_anchor))
    return tower, config


def weights_for(args, needed: bool):
    """The weighted cost's weights: from --weights, else the shipped tuned weights
    (``drystack/data/weighted_weights.json``)."""
    from drystack.bench.towers import load_weights

    if not needed:
        return None
    return load_weights(Path(args.weights) if args.weights else DEFAULT_WEIGHTS)


# ---------------------------------------------------------------------------------------------
# drystack bench towers


def cmd_bench_towers(args) -> int:
    import time

    from rich.table import Table

    from drystack.bench.executor import Executor
    from drystack.bench.towers import (
        LABELS,
        PAPER_TABLE1,
        Experiment,
        load_weights,
        summarise,
        tune_weighted,
        write_reports,
    )
    from drystack.commands import load_stones
    from drystack.console import console, progress_bar
    from drystack.fileio import atomic_write_json

    executor = Executor(args.executor, args.workers, args.address)
    methods = _methods(args.methods)
    tower, config = tower_setup(args)
    stones = load_stones(args)
    out = Path(args.out)
    experiment = Experiment(tuple(stones), seed=args.seed, tower=tower, config=config)
    weights = None
    if "weighted" in methods:
        wpath = Path(args.weights) if args.weights else out / "weighted_weights.json"
        if wpath.exists():
            weights = load_weights(wpath)
            console.print(f"weighted cost: weights from {wpath}")
        else:
            t0 = time.perf_counter()
            with progress_bar("tuning the weighted cost", args.tune_calls) as update:
                tuned = tune_weighted(
                    experiment,
                    towers=args.tune_towers,
                    calls=args.tune_calls,
                    executor=executor,
                    on_call=lambda i, w, y: _tuning_call(update, i, args.tune_calls, w, y),
                )
            tuned["command"] = _command(args)
            tuned["seconds"] = round(time.perf_counter() - t0, 1)
            atomic_write_json(wpath, tuned)
            weights = load_weights(wpath)
            console.print(
                f"weighted cost tuned in {tuned['seconds']:.0f} s: mean {tuned['objective']:.2f} stones on the "
                f"tuning towers (start {tuned['start_objective']:.2f}); wrote {wpath}"
            )
    from dataclasses import replace

    experiment = replace(experiment, weights=weights)
    t0 = time.perf_counter()
    rows = _run_towers(
        experiment,
        methods,
        args.towers,
        out,
        executor,
        lambda r: write_reports(r, out, _note(args, r)),
    )
    seconds = time.perf_counter() - t0
    table_path, fig_path = write_reports(rows, out, _note(args, rows))
    table = Table(title=f"Table 1: average stones per tower ({args.towers} towers per method)")
    for col in ("method", "towers", "mean stones", "95 % CI", "paper"):
        table.add_column(col, justify="left" if col == "method" else "right")
    for s in summarise(rows):
        paper = PAPER_TABLE1.get(s.method)
        table.add_row(
            LABELS.get(s.method, s.method),
            str(s.towers),
            f"{s.mean:.2f}",
            f"{s.low:.2f} - {s.high:.2f}",
            "" if paper is None else f"{paper:.2f}",
        )
    console.print(table)
    console.print(f"{seconds:.0f} s for the towers run now")
    for p in (out / "towers.csv", table_path, fig_path):
        console.print(f"wrote {p}")
    return 0


def cmd_bench_ablation(args) -> int:
    """``drystack bench ablation``: the variants of the paper's tower filter on the same towers."""
    import math
    import time

    from rich.table import Table

    from drystack.bench.ablation import AblationExperiment, paired_difference, variants
    from drystack.bench.ablation import write_ablation_reports as write_reports
    from drystack.bench.executor import Executor
    from drystack.bench.towers import summarise
    from drystack.commands import load_stones
    from drystack.console import console

    executor = Executor(args.executor, args.workers, args.address)
    tower, config = tower_setup(args)
    table = variants(config)
    names = variant_names(args.variants, table)
    experiment = AblationExperiment(tuple(load_stones(args)), args.seed, tower, config)
    out = Path(args.out)
    command = _command(args, "drystack bench ablation", f"--variants {args.variants}")

    def note(rows):
        return (
            f"{len(rows)} towers; tower i of every variant has the same seed. Command: "
            f"`{command}`. CI: mean +- t(0.975, n-1) s.d. / sqrt(n); the paired difference's "
            "CI the same over the towers' differences."
        )

    t0 = time.perf_counter()
    rows = _run_towers(
        experiment,
        names,
        args.towers,
        out,
        executor,
        lambda r: write_reports(r, table, out, note(r)),
    )
    md, png = write_reports(rows, table, out, note(rows))
    shown = Table(title=f"Ablation of the tower filter ({args.towers} towers per variant)")
    for col in ("variant", "towers", "mean stones", "95 % CI", "minus paper (paired)"):
        shown.add_column(col, justify="left" if col == "variant" else "right")
    by = {s.method: s for s in summarise(rows)}
    for s in (by[n] for n in table if n in by):
        _, d, h = paired_difference(rows, s.method, "paper")
        shown.add_row(
            s.method,
            str(s.towers),
            f"{s.mean:.2f}",
            f"{s.low:.2f} - {s.high:.2f}",
            ""
            if s.method == "paper" or math.isnan(d)
            else f"{d:+.2f}"
            if math.isnan(h)
            else f"{d:+.2f} ({d - h:+.2f} to {d + h:+.2f})",
        )
    console.print(shown)
    console.print(f"{time.perf_counter() - t0:.0f} s for the towers run now")
    for p in (out / "towers.csv", md, png):
        console.print(f"wrote {p}")
    return 0


def _run_towers(experiment, methods, towers: int, out: Path, executor, write_reports) -> list:
    """Run (or resume) an experiment's towers with a progress bar (a line per tower when the
    output is not a terminal). The reports are rewritten after every tower, from the towers of
    ``methods`` kept so far, so that a run killed (not only interrupted) leaves them current."""
    from drystack.bench.towers import read_rows, run_experiment
    from drystack.console import err_console, progress_bar

    wanted = set(methods)

    def kept() -> list[dict]:
        rows = read_rows(out / "towers.csv")
        return [r for r in rows if r["method"] in wanted and r["tower"] < towers]

    with progress_bar("towers", len(methods) * towers) as update:

        def progress(done, total, row):
            update(done, total)
            if row is None:
                return
            write_reports(kept())
            if not err_console.is_terminal:
                err_console.print(
                    f"[{done}/{total}] {row['method']} tower {row['tower']}: {row['stones']} stones "
                    f"({row['stop_reason']}, {row['seconds']:.0f} s)",
                    highlight=False,
                    markup=False,
                    soft_wrap=True,
                )

        try:
            return run_experiment(experiment, methods, towers, out, executor, progress)
        except KeyboardInterrupt:
            rows = kept()
            write_reports(rows)
            err_console.print(
                f"interrupted: {len(rows)} towers kept in {out / 'towers.csv'}; run the same command to resume"
            )
            raise


def _tuning_call(update, i: int, calls: int, w, y: float) -> None:
    from drystack.console import err_console

    update(i, calls)
    if not err_console.is_terminal:
        ws = ", ".join(f"{k} {v:.3g}" for k, v in w.to_json().items())
        err_console.print(
            f"[tuning {i}/{calls}] {y:.2f} stones with {ws}",
            highlight=False,
            markup=False,
            soft_wrap=True,
        )


def variant_names(spec: str, table: dict) -> list[str]:
    """The ablation variants ``spec`` names (``all`` or a comma-separated list), each once."""
    from drystack.errors import DrystackError

    names = list(table) if spec == "all" else [v.strip() for v in spec.split(",") if v.strip()]
    bad = [n for n in names if n not in table]
    if bad or not names:
        raise DrystackError(
            f"unknown variant '{bad[0] if bad else spec}' (choose from all, {', '.join(table)})"
        )
    return list(dict.fromkeys(names))


def source_of(args, default: str = "shale:23") -> str:
    """The stone source of a command line: ``--stones DIR [--scale S]`` or ``--generate``."""
    if args.stones:
        return f"--stones {args.stones}" + (f" --scale {args.scale:g}" if args.scale else "")
    return f"--generate {args.generate or default}"


def _command(args, head: str = "drystack bench towers", selection: str | None = None) -> str:
    """The command line (``head``: ``drystack bench towers`` or ``... ablation``, which has
    ``selection`` instead of ``--methods`` and no tuning) of these arguments, every option
    spelt out."""
    source = source_of(args)
    tuning = selection is None
    parts = [
        head,
        f"--methods {args.methods}" if tuning else selection,
        f"--towers {args.towers}",
        source,
        f"--seed {args.seed}",
        f"--max-stones {args.max_stones}",
        f"--footprint {args.footprint:g}",
        f"--orientations {args.orientations}",
        f"--clearance-mm {args.clearance_mm:g}",
        f"--physics-hz {args.physics_hz:g}",
        *(["--friction-anchor"] if args.friction_anchor else []),
        f"--max-trials {args.max_trials}",
        f"--dynamics {args.dynamics}",
        f"--support {args.support}",
        f"--fresh-stand {args.fresh_stand:g}",
        f"--stone-order {args.stone_order}",
        f"--verify-commit {args.verify_commit:g}",
        *(
            [f"--tune-towers {args.tune_towers}", f"--tune-calls {args.tune_calls}"]
            if tuning
            else []
        ),
        f"--workers {args.workers}",
    ]
    if args.executor != "local":
        parts.append(f"--executor {args.executor}")
    if args.address:
        parts.append(f"--address {args.address}")
    if tuning and args.weights:
        parts.append(f"--weights {args.weights}")
    parts.append(f"--out {args.out}")
    return " ".join(parts)


def _note(args, rows) -> str:
    return (
        f"{len(rows)} towers. Command: `{_command(args)}`. The paper: 150 towers per method, "
        "its 23 scanned shale stones. CI: mean +- t(0.975, n-1) s.d. / sqrt(n)."
    )


# ---------------------------------------------------------------------------------------------


def tower_options(p: argparse.ArgumentParser, weights: bool = True) -> None:
    """The tower planner's options; ``weights``: also the weighted cost's (not the
    ablation's, whose variants are all the paper's filter)."""
    from drystack.commands import add_physics_rate
    from drystack.feasible import DYNAMICS, FeasibleConfig
    from drystack.stones import STONE_ORDERS
    from drystack.support import SUPPORT_METHODS, SupportConfig

    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--max-stones", type=positive_int, default=12, help="stop a tower at this height"
    )
    p.add_argument(
        "--footprint",
        type=positive_float,
        default=0.02,
        help="side of the square over which each stone is released, m (default 0.02)",
    )
    p.add_argument(
        "--orientations", type=positive_int, default=6, help="orientations per release position"
    )
    p.add_argument(
        "--clearance-mm",
        type=positive_float,
        default=FeasibleConfig().clearance_m * 1000.0,
        help="height above the structure at which each candidate is released, mm (default "
        f"{FeasibleConfig().clearance_m * 1000.0:g})",
    )
    add_physics_rate(p)
    p.add_argument("--max-trials", type=positive_int, default=5, help="stones tried per placement")
    p.add_argument(
        "--dynamics",
        choices=DYNAMICS,
        default="full",
        help="placed stones simulated while a candidate settles: all (default, the paper), those "
        "near it, or none (frozen: whether the tower bears the stone is left to its commit check)",
    )
    p.add_argument(
        "--support",
        choices=SUPPORT_METHODS,
        default=SupportConfig().method,
        help="support polygon from the engine's contact points (the paper) or from geometry: "
        f"the stone's surface within 1 mm of the structure (default {SupportConfig().method})",
    )
    p.add_argument(
        "--stone-order",
        choices=STONE_ORDERS,
        default="random",
        help="the stones tried per placement: at random (default, the paper) or the broadest "
        "first (largest times middle extent)",
    )
    p.add_argument(
        "--verify-commit",
        type=non_negative_float,
        default=0.0,
        metavar="S",
        help="keep a stone only if the plan so far stands S seconds when rebuilt from its "
        "poses, as the height is measured (default 0: off)",
    )
    p.add_argument(
        "--fresh-stand",
        type=non_negative_float,
        default=0.0,
        metavar="S",
        help="commit check: the tower must also stand S seconds in a world rebuilt from the "
        "stones' state, as the next stone's candidates see it (default 0: off)",
    )
    if weights:
        p.add_argument(
            "--weights",
            metavar="FILE",
            help="tuned weights of the weighted cost (a weighted_weights.json; default: the "
            "shipped ones)",
        )


def register(bench_subparsers) -> None:
    """Add ``drystack bench towers`` and ``drystack bench ablation`` to the ``drystack``
    parser."""
    from drystack.commands import add_stone_source

    bt = bench_subparsers.add_parser(
        "towers",
        help="the tower experiment of Fig. 5 and Table 1: every method, many towers",
        description=(
            "Build TOWERS towers per method (each with its own random draws from the stone set), "
            "record each tower's height (stones that stand when rebuilt) and why it stopped, and "
            "write towers.csv, table1.md and fig5.png to --out. An interrupted run resumes: run "
            "the same command again. The weighted cost's weights come from --weights, else "
            "OUT/weighted_weights.json, else they are tuned first (Bayesian optimisation on "
            "tuning towers) and written there."
        ),
    )
    add_stone_source(bt)
    bt.add_argument(
        "--methods",
        default="all",
        help="all (the paper's eight), or a comma-separated list of methods (lookahead too)",
    )
    bt.add_argument("--towers", type=positive_int, default=150, help="towers per method")
    tower_options(bt)
    bt.add_argument("--workers", type=positive_int, default=1, help="parallel processes")
    bt.add_argument(
        "--executor",
        choices=("local", "ray"),
        default="local",
        help="where towers run: local processes (default) or Ray (pip install 'drystack[ray]')",
    )
    bt.add_argument(
        "--address", metavar="ADDR", help="a running Ray cluster (default: start one here)"
    )
    bt.add_argument(
        "--tune-towers", type=positive_int, default=3, help="towers per tuning evaluation"
    )
    bt.add_argument("--tune-calls", type=positive_int, default=10, help="evaluations of the tuning")
    bt.add_argument("--out", required=True, metavar="DIR")
    bt.set_defaults(func=cmd_bench_towers)

    ab = bench_subparsers.add_parser(
        "ablation",
        help="the paper's tower filter with each filter removed, reordered, other support",
        description=(
            "Plan TOWERS towers per variant of the paper's tower filter (each filter removed, the "
            "filters reversed, no filter, the other support polygon), tower i of every variant "
            "from the same seed, and write towers.csv, ablation.md (mean stones, 95 % CI, paired "
            "difference from the paper's filter) and ablation.png to --out. An interrupted run "
            "resumes: run the same command again."
        ),
    )
    add_stone_source(ab)
    ab.add_argument("--variants", default="all", help="all, or a comma-separated list")
    ab.add_argument("--towers", type=positive_int, default=60, help="towers per variant")
    tower_options(ab, weights=False)
    ab.add_argument("--workers", type=positive_int, default=1, help="parallel processes")
    ab.add_argument("--executor", choices=("local", "ray"), default="local")
    ab.add_argument("--address", metavar="ADDR", help="a running Ray cluster")
    ab.add_argument("--out", required=True, metavar="DIR")
    ab.set_defaults(func=cmd_bench_ablation)
