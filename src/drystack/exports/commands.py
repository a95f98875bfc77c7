"""``drystack export PLAN --format FMT --out PATH``: a plan for other tools (see
:mod:`drystack.exports`)."""

from __future__ import annotations


def cmd_export(args) -> int:
    from drystack.console import console
    from drystack.exports import export_plan
    from drystack.plan import load_plan

    plan = load_plan(args.plan)
    written = export_plan(plan, args.plan, args.format, args.out)
    console.print(f"wrote {written} ({args.format}, {len(plan.steps)} stones)", highlight=False)
    return 0


def register(subparsers) -> None:
    """Add ``drystack export`` to the ``drystack`` parser."""
    from drystack.exports import FORMATS

    ex = subparsers.add_parser(
        "export",
        help="write a plan for other tools: COMPAS, URDF, SDF, a robot's sequence, glTF",
        description="Write PLAN's placed stones for another tool. Formats: "
        + "; ".join(f"{k}: {v}" for k, v in FORMATS.items())
        + ". compas needs the optional package (pip install 'drystack[compas]').",
    )
    ex.add_argument("plan", metavar="PLAN", help="plan.json")
    ex.add_argument(
        "--format",
        required=True,
        choices=tuple(FORMATS),
        metavar="FMT",
        help=f"one of {', '.join(FORMATS)}",
    )
    ex.add_argument(
        "--out", required=True, metavar="PATH", help="the file to write (a folder for urdf and sdf)"
    )
    ex.set_defaults(func=cmd_export)
