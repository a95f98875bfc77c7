"""``drystack wall``: plan a wall with a named variant's settings (``--variant``, ``--config``),
write it, and say how it came out."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
from rich.table import Table

from drystack.argtypes import positive_float, positive_int
from drystack.cli.common import (
    add_physics_rate,
    add_stone_source,
    candidate_pool,
    console,
    err_console,
    load_stones,
    out_folder,
    progress_bar,
    write_outputs,
)
from drystack.errors import DrystackError


def cmd_wall(args) -> int:
    from drystack.plan import stage_stones
    from drystack.planner import plan_wall
    from drystack.policies import WALL_POLICIES
    from drystack.variants import WALL_VARIANTS

    if args.list_variants:
        for v in WALL_VARIANTS.values():
            console.print(f"{v.name:8s} {v.line}", highlight=False, soft_wrap=True)
        return 0
    variant, config, wall, policy = wall_settings(args)
    if args.record:  # before planning: a missing optional package is said at once
        from drystack.record import require_rerun

        require_rerun()
    if not args.out:
        raise DrystackError("drystack wall needs --out DIR (the folder for the plan and pictures)")
    out = out_folder(args.out)
    if variant.planner == "mason":
        return _mason_wall(args, out, config, wall)
    stones = load_stones(args)
    out.mkdir(parents=True, exist_ok=True)
    stones = stage_stones(stones, out)
    with candidate_pool(args.workers) as pool, progress_bar("planning the wall", 1) as update:
        plan = plan_wall(
            stones,
            wall,
            WALL_POLICIES[policy](),
            config,
            seed=args.seed,
            progress=lambda d, t, w: update(d, t),
            pool=pool,
        )
    paths = write_outputs(plan, out, "wall", args.gif, args.record)
    m = plan.metrics
    table = Table(
        title=f"wall {wall.length_m:g} m x {wall.thickness_m:g} m, {wall.courses} courses, seed {args.seed}"
    )
    for col in ("course", "stones", "corners", "mean |X_F|", "mean |X_F5|", "trials"):
        table.add_column(col, justify="right")
    for c, steps in enumerate(plan.courses):
        sizes = [s.filter_sizes for s in steps]
        table.add_row(
            str(c + 1),
            str(len(steps)),
            str(sum(s.role == "corner" for s in steps)),
            f"{np.mean([z.get('X_F', 0) for z in sizes]):.0f}" if sizes else "-",
            f"{np.mean([z.get('X_F5', z.get('X_F', 0)) for z in sizes]):.1f}" if sizes else "-",
            str(sum(s.trial for s in steps)),
        )
    console.print(table)
    console.print(
        f"{m['stones_placed']} stones placed, height {m['height_m'] * 100:.1f} cm, "
        f"{m['candidates']} candidates ({100 * m['feasible'] / max(1, m['candidates']):.0f} % feasible), "
        f"{m['planning_seconds']:.0f} s planning ({m['seconds_per_stone']:.1f} s per stone)"
    )
    for p in paths.values():
        console.print(f"wrote {p}")
    return 0


def wall_settings(args):
    """``drystack wall``'s variant, planner settings, wall and (greedy planner) policy name:
    the variant's settings (``--variant``), those ``--config`` sets over them, then the wall's
    size and the engine's rate and anchors where their options are given.

    Raises:
        DrystackError: an unknown variant, or a ``--config`` file that is missing, not JSON, or
            holds an unknown or ill-typed field (one line, naming the field).
    """
    from drystack.policies import WALL_POLICIES
    from drystack.records import check_format, from_json, shown
    from drystack.targets import Wall
    from drystack.variants import DEFAULT_WALL_VARIANT, wall_variant

    record, where = ({}, "--config") if args.config is None else read_config(args.config)
    settings, wall_record, policy = dict(record), {}, "hierarchical"
    check_format(settings.pop("format", None), f"{where}.format")
    planner = settings.pop("planner", None)
    if planner not in (None, "mason", "greedy"):
        raise DrystackError(f"{where}.planner: {shown(planner)} is not one of mason, greedy")
    if args.variant is not None:
        variant = wall_variant(args.variant)
        if planner is not None and planner != variant.planner:
            raise DrystackError(
                f"{where}: settings of the {planner} planner, but --variant {variant.name} "
                f"plans with the {variant.planner} planner"
            )
    else:
        variant = wall_variant(planner or DEFAULT_WALL_VARIANT)
    if "wall" in settings:
        wall_record = settings.pop("wall")
        if isinstance(wall_record, dict) and wall_record.get("type", "wall") == "wall":
            wall_record = {k: v for k, v in wall_record.items() if k != "type"}
    if variant.planner == "greedy" and "policy" in settings:
        policy = settings.pop("policy")
        if policy not in WALL_POLICIES:
            raise DrystackError(
                f"{where}.policy: {shown(policy)} is not one of {', '.join(WALL_POLICIES)}"
            )
    base = variant.settings()
    try:
        config = from_json(base, settings, where)
    except DrystackError as e:
        top_level = str(e).startswith(f"{where}: unknown field")
        if variant.planner == "mason" and args.variant is None and top_level:
            raise DrystackError(
                f'{e} (the mason planner\'s settings; add --variant greedy, or "planner": '
                '"greedy", for the greedy planner\'s)'
            ) from None
        raise
    wall = from_json(Wall, wall_record, f"{where}.wall")
    size = {"length_m": args.length, "thickness_m": args.thickness, "courses": args.courses}
    try:
        wall = replace(wall, **{k: v for k, v in size.items() if v is not None})
    except ValueError as e:
        raise DrystackError(str(e)) from None
    beyond = [c for c in getattr(config, "header_courses", ()) if c >= wall.courses]
    if beyond:
        raise DrystackError(
            f"{where}.header_courses: course {beyond[0]} (0 the first) is beyond the wall's "
            f"{wall.courses} courses"
        )
    if args.physics_hz is not None:  # the same settings at that rate
        config = config.at_rate(args.physics_hz)
    if args.friction_anchor is not None:
        physics = replace(config.physics, friction_anchor=args.friction_anchor)
        config = replace(config, physics=physics)
    return variant, config, wall, policy


def read_config(path: str) -> tuple[dict, str]:
    """The settings of a ``--config`` file and the name its errors give them: a JSON object of
    settings, or a plan file (its ``parameters.planner``, with its ``target`` as the wall and,
    for the greedy planner, its ``parameters.policy``)."""
    file = Path(path)
    if not file.is_file():
        raise DrystackError(f"--config {file}: no such file")
    try:
        data = json.loads(file.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DrystackError(f"--config {file}: not valid JSON ({e})") from None
    if not isinstance(data, dict):
        raise DrystackError(f"--config {file}: not a JSON object of settings")
    if not str(data.get("format", "")).startswith("drystack.plan/"):
        return data, str(file)
    parameters = data.get("parameters") if isinstance(data.get("parameters"), dict) else {}
    settings = parameters.get("planner")
    if not isinstance(settings, dict):
        raise DrystackError(f"--config {file}: the plan records no settings (parameters.planner)")
    settings = dict(settings)
    if isinstance(data.get("target"), dict):
        settings["wall"] = data["target"]
    if settings.get("planner") != "mason" and "policy" in parameters:
        settings["policy"] = parameters["policy"]
    return settings, f"{file}: parameters.planner"


def _mason_wall(args, out: Path, config, wall) -> int:
    """``drystack wall`` with the mason planner (``config``, a
    :class:`~drystack.walls.mason.MasonConfig`): plan, write, verify, and say how it came out;
    exit 1 where the plan does not stand rebuilt from its file."""
    from drystack.plan import load_plan, stage_stones
    from drystack.verify import planned_physics, verify
    from drystack.walls.mason import plan_mason_wall
    from drystack.walls.quality import quality, tilt_margin_deg

    stones = load_stones(args)
    out.mkdir(parents=True, exist_ok=True)
    stones = stage_stones(stones, out)
    with candidate_pool(args.workers) as pool, progress_bar("planning the wall", 1) as update:
        plan = plan_mason_wall(
            stones, wall, config, seed=args.seed, progress=lambda d, t, w: update(d, t), pool=pool
        )
    report = verify(plan, config.verify_s, config.verify_tolerance_m, config.physics)
    plan.metrics["quality"] = quality(plan, wall) | {
        "tilt_margin_deg": tilt_margin_deg(plan, config.physics)
    }
    plan.metrics["verify"] = {
        "passed": report.passed,
        "max_displacement_m": report.max_displacement_m,
    }
    plan.metrics["height_m"] = plan.metrics["quality"]["height_m"]
    paths = write_outputs(plan, out, "wall", args.gif, args.record)
    m, q = plan.metrics, plan.metrics["quality"]
    table = Table(
        title=f"wall {wall.length_m:g} m x {wall.thickness_m:g} m, {wall.courses} courses, seed {args.seed}"
    )
    for col in ("course", "stones", "widest opening (mm)"):
        table.add_column(col, justify="right")
    from drystack.walls.quality import openings, placed_stones

    placed = placed_stones(plan)
    for c in range(wall.courses):
        course = [p for p in placed if p.course == c]
        table.add_row(str(c + 1), str(len(course)), f"{max(openings(wall, course)) * 1000:.0f}")
    console.print(table)
    console.print(
        f"{m['stones_placed']} stones placed, {'complete' if q['complete'] else 'not complete'}, "
        f"{q['joints_broken']} of {q['joints']} upper joints broken by 2 cm, filling "
        f"{q['filling_ratio']:.2f}, height {q['height_m'] * 100:.1f} cm, tilt margin "
        f"{q['tilt_margin_deg']:.1f} deg; "
        f"{m['planning_seconds']:.0f} s planning ({m['seconds_per_stone']:.1f} s per stone)",
        soft_wrap=True,
    )
    for note in m["shortfalls"]:
        console.print(f"[yellow]short:[/yellow] {note}", highlight=False, soft_wrap=True)
    for p in paths.values():
        console.print(f"wrote {p}")
    written = load_plan(paths["plan"])  # as drystack verify reads it: from the file alone
    report = verify(written, config.verify_s, config.verify_tolerance_m, planned_physics(written))
    if not report.passed:
        err_console.print(
            f"[red]the plan does not stand:[/red] rebuilt from {paths['plan']}, a stone moves "
            f"{report.max_displacement_m * 1000:.1f} mm in {config.verify_s:g} s "
            f"(tolerance {config.verify_tolerance_m * 1000:g} mm)",
            soft_wrap=True,
        )
        return 1
    console.print(
        f"verified: rebuilt from its file it moves at most {report.max_displacement_m * 1000:.1f} mm "
        f"in {config.verify_s:g} s",
        soft_wrap=True,
    )
    return 0


def register(subparsers) -> None:
    """Add ``drystack wall`` to the parser."""
    from drystack.targets import Wall
    from drystack.variants import DEFAULT_WALL_VARIANT

    default_wall = Wall()
    wall = subparsers.add_parser(
        "wall",
        help="plan a dry-stacked wall and write plan, picture, 3-D file",
        description="Plan a dry-stacked wall (Algorithms 2-3 of the paper, or the mason planner) "
        "and write plan.json, wall.png and wall.glb. Settings beyond these options come from "
        "--variant and --config.",
    )
    add_stone_source(wall)
    wall.add_argument(
        "--length", type=positive_float, help=f"wall length, m (default {default_wall.length_m:g})"
    )
    wall.add_argument(
        "--thickness",
        type=positive_float,
        help=f"wall thickness, m (default {default_wall.thickness_m:g})",
    )
    wall.add_argument(
        "--courses",
        type=positive_int,
        help=f"number of courses (default {default_wall.courses})",
    )
    wall.add_argument("--seed", type=int, default=0)
    add_physics_rate(wall, keep=True)
    wall.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="processes that evaluate each placement's candidates and run commit checks "
        "beside the planner (the same plan, bit for bit)",
    )
    wall.add_argument("--gif", action="store_true", help="also write wall.gif of the build order")
    wall.add_argument(
        "--record",
        metavar="RRD",
        help="also write the planning run as a Rerun recording (the structure after each "
        "placement, the chosen pose, the filter's set sizes); needs pip install 'drystack[rerun]'",
    )
    wall.add_argument(
        "--variant",
        metavar="NAME",
        help=f"how the wall is planned (default {DEFAULT_WALL_VARIANT}; --list-variants lists them)",
    )
    wall.add_argument(
        "--list-variants", action="store_true", help="list the named wall variants and exit"
    )
    wall.add_argument(
        "--config",
        metavar="FILE.json",
        help="settings over the variant's: a JSON object of the planner's settings as a plan "
        "records them (parameters.planner; fields left out keep the variant's), with 'wall' "
        "(the target's fields) and, for the greedy planner, 'policy' (hierarchical, relaxed, "
        "random); or a plan file, whose settings are read so",
    )
    wall.add_argument("--out", metavar="DIR", help="folder for plan.json, wall.png, wall.glb")
    wall.set_defaults(func=cmd_wall)
