"""``drystack view PLAN --out wall.html``: the plan as one self-contained web page (see
:mod:`drystack.view`)."""

from __future__ import annotations


def cmd_view(args) -> int:
    from drystack.console import console
    from drystack.plan import load_plan
    from drystack.view import write_page

    plan = load_plan(args.plan)
    path = write_page(plan, args.out, title=args.title or str(args.plan), max_faces=args.max_faces)
    size = path.stat().st_size / 1e6
    console.print(f"wrote {path} ({size:.1f} MB, {len(plan.steps)} placements)", highlight=False)
    return 0


def register(subparsers) -> None:
    """Add ``drystack view`` to the ``drystack`` parser."""
    from drystack.argtypes import positive_int
    from drystack.view import MAX_FACES

    v = subparsers.add_parser(
        "view",
        help="write the plan as one web page: the structure in 3-D, a slider through its placements",
        description="Write PLAN as one self-contained HTML file (three.js inside, no network "
        "needed to open it): the structure in 3-D coloured by course, drag to turn it, and a "
        "slider that steps through the placements showing each stone, its course, role and the "
        "sizes of the sets it was chosen from. The page opens at the step given by its URL's "
        "#step=N (0: the bare ground).",
    )
    v.add_argument("plan", metavar="PLAN", help="plan.json")
    v.add_argument("--out", required=True, metavar="HTML", help="the page to write")
    v.add_argument("--title", help="the page's title (default: the plan's path)")
    v.add_argument(
        "--max-faces",
        type=positive_int,
        default=MAX_FACES,
        metavar="N",
        help=f"decimate each stone's mesh to at most N triangles (default {MAX_FACES})",
    )
    v.set_defaults(func=cmd_view)
