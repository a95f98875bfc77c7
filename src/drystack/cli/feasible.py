"""``drystack feasible``: Algorithm 1, the feasible poses of one stone on flat ground."""

from __future__ import annotations

import json

import numpy as np
from rich.table import Table

from drystack.argtypes import positive_float, positive_int
from drystack.cli.common import add_stone_source, console, load_stones, progress_bar
from drystack.errors import DrystackError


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


def register(subparsers) -> None:
    """Add ``drystack feasible`` to the parser."""
    feas = subparsers.add_parser(
        "feasible", help="Algorithm 1: feasible poses of one stone on flat ground"
    )
    add_stone_source(feas)
    feas.add_argument("--stone", metavar="ID", help="which stone (default: the first)")
    feas.add_argument("--seed", type=int, default=0)
    feas.add_argument(
        "--size", type=positive_float, default=0.04, help="side of the square release region, m"
    )
    feas.add_argument("--grid-step", type=positive_float, default=0.01, help="grid pitch, m")
    feas.add_argument(
        "--orientations", type=positive_int, default=8, help="orientations per position"
    )
    feas.add_argument("--sampler", choices=("uniform", "flat"), default="uniform")
    feas.add_argument("--json", action="store_true")
    feas.set_defaults(func=cmd_feasible)
