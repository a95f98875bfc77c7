"""The ``drystack`` command: parse, call the library, print tables and progress bars.

Every failure a user can cause ends in a one-line ``error:`` message and exit status 2, never a
traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import warnings
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from drystack import __version__
from drystack.errors import DrystackError, DrystackWarning

console = Console()
err_console = Console(stderr=True)


# ---------------------------------------------------------------------------------------------
# Shared helpers


@contextlib.contextmanager
def progress_bar(description: str, total: int, enabled: bool = True) -> Iterator:
    """A rich progress bar; yields a ``(done, total)`` callback."""
    if not enabled or not err_console.is_terminal:
        yield lambda done, total: None
        return
    with Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err_console,
        transient=True,
    ) as prog:
        task = prog.add_task(description, total=total)

        def update(done: int, total: int) -> None:
            prog.update(task, completed=done, total=total)

        yield update


def parse_generate(spec: str) -> tuple[str, int]:
    """``kind:N`` -> (kind, N)."""
    kind, _, count = spec.partition(":")
    try:
        n = int(count) if count else 23
    except ValueError:
        raise DrystackError(
            f"--generate expects KIND:COUNT (e.g. shale:23), got '{spec}'"
        ) from None
    if n < 1:
        raise DrystackError(f"--generate needs at least one stone, got {n}")
    return kind, n


def load_stones(args, progress: bool = True) -> list:
    """The stones a command works with: ``--stones DIR`` (with ``--scale``) or ``--generate``."""
    from drystack.stonegen import generate_mesh
    from drystack.stones import load_stone_set, stone_from_mesh

    if getattr(args, "stones", None):
        folder = Path(args.stones)
        with progress_bar("loading stones", 1, progress) as update:
            return load_stone_set(folder, scale=getattr(args, "scale", None), progress=update)
    kind, n = parse_generate(getattr(args, "generate", None) or "shale:23")
    stones = []
    with progress_bar(f"generating {n} {kind} stones", n, progress) as update:
        for i in range(n):
            mesh = generate_mesh(kind, args.seed, i)
            stones.append(stone_from_mesh(mesh, f"{kind}-{i:03d}"))
            update(i + 1, n)
    return stones


def _show_warning(message, category, filename, lineno, file=None, line=None):
    if issubclass(category, DrystackWarning):
        err_console.print(f"[yellow]warning:[/yellow] {message}", highlight=False)
    else:  # third-party warnings stay out of the user's way unless asked for
        pass


# ---------------------------------------------------------------------------------------------
# drystack stones ...


def cmd_stones_generate(args) -> int:
    from drystack.stonegen import write_stone_set

    with progress_bar(f"generating {args.count} {args.kind} stones", args.count) as update:
        out = write_stone_set(
            args.out, args.kind, args.count, args.seed, friction=args.friction, progress=update
        )
    console.print(f"wrote {args.count} {args.kind} stones and stones.json to {out}")
    return 0


def cmd_stones_info(args) -> int:
    from drystack.stones import load_stone_set, stone_set_summary

    with progress_bar("loading stones", 1) as update:
        stones = load_stone_set(args.folder, scale=args.scale, progress=update)
    if args.json:
        rows = [
            {
                "id": s.id,
                "extents_m": list(s.extents_m),
                "mass_kg": s.mass_kg,
                "convex_parts": len(s.parts),
                "watertight": s.watertight,
                "friction": s.friction,
            }
            for s in stones
        ]
        print(json.dumps({"stones": rows, "summary": stone_set_summary(stones)}, indent=2))
        return 0
    table = Table(title=f"{len(stones)} stones in {args.folder}")
    for col in ("id", "extents (mm)", "mass (g)", "convex parts", "watertight", "friction"):
        table.add_column(col, justify="right" if col not in ("id",) else "left")
    for s in stones:
        e = " x ".join(f"{v * 1000:.1f}" for v in s.extents_m)
        table.add_row(
            s.id,
            e,
            f"{s.mass_kg * 1000:.0f}",
            str(len(s.parts)),
            "yes" if s.watertight else "no",
            f"{s.friction:g}",
        )
    summ = stone_set_summary(stones)
    table.add_section()
    e = " x ".join(f"{summ[k][0] * 1000:.1f}" for k in ("extent_x_m", "extent_y_m", "extent_z_m"))
    sd = " x ".join(f"{summ[k][1] * 1000:.1f}" for k in ("extent_x_m", "extent_y_m", "extent_z_m"))
    table.add_row("mean", e, f"{summ['mass_kg'][0] * 1000:.0f}", f"{summ['parts'][0]:.1f}", "", "")
    table.add_row("s.d.", sd, f"{summ['mass_kg'][1] * 1000:.0f}", f"{summ['parts'][1]:.1f}", "", "")
    console.print(table)
    return 0


# ---------------------------------------------------------------------------------------------
# drystack feasible


def cmd_feasible(args) -> int:
    from drystack.feasible import FeasibleConfig, Region, feasible_poses
    from drystack.physics import World

    stones = load_stones(args)
    by_id = {s.id: s for s in stones}
    stone = by_id.get(args.stone) if args.stone else stones[0]
    if stone is None:
        raise DrystackError(
            f"no stone with id '{args.stone}' (the set has {', '.join(list(by_id)[:5])}, ...)"
        )
    config = FeasibleConfig(
        grid_step_m=args.grid_step,
        orientations_per_position=args.orientations,
        sampler=args.sampler,
    )
    half = args.size / 2
    region = Region(-half, half, -half, half)
    rng = np.random.default_rng(args.seed)
    with World() as world:
        total = len(region.grid(config.grid_step_m)) * config.orientations_per_position
        with progress_bar(f"feasible poses of {stone.id}", total) as update:
            run = feasible_poses(world, stone, region, config, rng, progress=update)
    result = {
        "stone": stone.id,
        "candidates": run.tried,
        "feasible": len(run.poses),
        "acceptance": run.acceptance,
        "outcomes": dict(run.reasons),
        "steps_per_candidate": run.steps / max(run.tried, 1),
        "candidates_per_s": run.tried / max(run.seconds, 1e-9),
        "poses": [p.pose.to_json() for p in run.poses],
    }
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    table = Table(title=f"Algorithm 1 on flat ground: {stone.id}, {config.sampler} orientations")
    table.add_column("candidates", justify="right")
    table.add_column("feasible", justify="right")
    table.add_column("acceptance", justify="right")
    table.add_column("steps / candidate", justify="right")
    table.add_column("candidates / s", justify="right")
    table.add_column("rejected because", justify="left")
    why = ", ".join(f"{k} {v}" for k, v in sorted(run.reasons.items()) if k != "accepted") or "-"
    table.add_row(
        str(run.tried),
        str(len(run.poses)),
        f"{100 * run.acceptance:.0f} %",
        f"{result['steps_per_candidate']:.0f}",
        f"{result['candidates_per_s']:.0f}",
        why,
    )
    console.print(table)
    return 0


# ---------------------------------------------------------------------------------------------
# The parser


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text}")
    return v


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got '{text}'") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {text}")
    return v


def add_stone_source(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--stones", metavar="DIR", help="folder of stone meshes (and optional stones.json)"
    )
    g.add_argument(
        "--generate",
        metavar="KIND:N",
        help="generate N stones of KIND (shale, cobble, block); default shale:23",
    )
    p.add_argument(
        "--scale",
        type=_positive_float,
        help="multiply mesh coordinates by this to get metres (e.g. 0.001 for mm)",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="drystack", description=__doc__.splitlines()[0] if __doc__ else None
    )
    parser.add_argument("--version", action="version", version=f"drystack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    stones = sub.add_parser("stones", help="generate and inspect stone sets")
    ssub = stones.add_subparsers(dest="stones_command", metavar="ACTION")
    ssub.required = True
    gen = ssub.add_parser("generate", help="write a seeded set of stone meshes and stones.json")
    from drystack.stonegen import KINDS

    gen.add_argument("--kind", default="shale", choices=sorted(KINDS))
    gen.add_argument("--count", type=_positive_int, default=23)
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--friction", type=_positive_float, default=0.7)
    gen.add_argument("--out", required=True, metavar="DIR")
    gen.set_defaults(func=cmd_stones_generate)
    info = ssub.add_parser("info", help="table of a stone set: extents, mass, convex parts")
    info.add_argument("folder", metavar="DIR")
    info.add_argument("--scale", type=_positive_float)
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=cmd_stones_info)

    feas = sub.add_parser(
        "feasible", help="Algorithm 1: feasible poses of one stone on flat ground"
    )
    add_stone_source(feas)
    feas.add_argument("--stone", metavar="ID", help="which stone (default: the first)")
    feas.add_argument("--seed", type=int, default=0)
    feas.add_argument(
        "--size", type=_positive_float, default=0.04, help="side of the square release region, m"
    )
    feas.add_argument("--grid-step", type=_positive_float, default=0.01, help="grid pitch, m")
    feas.add_argument(
        "--orientations", type=_positive_int, default=8, help="orientations per position"
    )
    feas.add_argument("--sampler", choices=("uniform", "flat"), default="uniform")
    feas.add_argument("--json", action="store_true")
    feas.set_defaults(func=cmd_feasible)

    bench = sub.add_parser("bench", help="experiments: write tables, CSV files and plots")
    bench_sub = bench.add_subparsers(dest="bench_command", metavar="EXPERIMENT")
    bench_sub.required = True

    # Commands that live with their subsystem register themselves.
    from drystack.perception.commands import register as register_perception

    register_perception(sub, bench_sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.showwarning = _show_warning
    try:
        return int(args.func(args) or 0)
    except DrystackError as e:
        err_console.print(f"[red]error:[/red] {e}", highlight=False, soft_wrap=True)
        return 2
    except KeyboardInterrupt:
        err_console.print("interrupted")
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
