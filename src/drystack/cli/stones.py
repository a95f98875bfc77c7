"""``drystack stones generate`` and ``drystack stones info``."""

from __future__ import annotations

import json

from rich.table import Table

from drystack.argtypes import positive_float, positive_int
from drystack.cli.common import console, out_folder, progress_bar


def cmd_stones_generate(args) -> int:
    from drystack.stonegen import write_stone_set

    out_folder(args.out)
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


def register(subparsers) -> None:
    """Add ``drystack stones generate`` and ``drystack stones info`` to the parser."""
    from drystack.stonegen import KINDS

    stones = subparsers.add_parser("stones", help="generate and inspect stone sets")
    ssub = stones.add_subparsers(dest="stones_command", metavar="ACTION")
    ssub.required = True
    gen = ssub.add_parser("generate", help="write a seeded set of stone meshes and stones.json")
    gen.add_argument("--kind", default="shale", choices=sorted(KINDS))
    gen.add_argument("--count", type=positive_int, default=23)
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--friction", type=positive_float, default=0.7)
    gen.add_argument("--out", required=True, metavar="DIR")
    gen.set_defaults(func=cmd_stones_generate)
    info = ssub.add_parser("info", help="table of a stone set: extents, mass, convex parts")
    info.add_argument("folder", metavar="DIR")
    info.add_argument("--scale", type=positive_float)
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=cmd_stones_info)
