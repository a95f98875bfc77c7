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
from dataclasses import replace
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
from drystack.argtypes import (
    positive_float,
    positive_int,
)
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


def out_folder(value: str) -> Path:
    """``--out``'s folder (made later, where the command writes); a one-line error where a file
    stands at that path."""
    out = Path(value)
    if out.exists() and not out.is_dir():
        raise DrystackError(f"--out {out}: is a file, not a folder")
    return out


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
# drystack wall / verify


def _plan_items(plan):
    from drystack.render import Placed

    return [Placed(plan.stones[s.stone], s.pose, s.course) for s in plan.steps]


def write_outputs(
    plan, out: Path, name: str, gif: bool, record: str | None = None
) -> dict[str, Path]:
    """plan.json, <name>.png, <name>.glb (and <name>.gif) in ``out``; with ``record``, the
    plan's placements as a Rerun recording at that path (:mod:`drystack.record`)."""
    from drystack.export import export_glb
    from drystack.plan import save_plan
    from drystack.render import render_gif, render_png

    items = _plan_items(plan)
    paths = {"plan": save_plan(plan, out / "plan.json")}
    m = plan.metrics
    title = f"{name}: {len(plan.steps)} stones, courses {m.get('stones_per_course', '')}, height {m.get('height_m', 0) * 100:.1f} cm"
    with progress_bar(f"drawing {name}.png", 1) as update:
        render_png(items, out / f"{name}.png", title)
        update(1, 1)
    paths["png"] = out / f"{name}.png"
    paths["glb"] = export_glb(items, out / f"{name}.glb")
    if gif:
        with progress_bar(f"drawing {name}.gif", 1) as update:
            paths["gif"] = render_gif(items, out / f"{name}.gif", name)
            update(1, 1)
    if record:
        from drystack.record import record_plan

        paths["record"] = record_plan(plan, record)
    return paths


def candidate_pool(workers: int):
    """A :class:`~drystack.parallel.CandidatePool` of ``workers`` processes, or none for 1."""
    from contextlib import nullcontext

    from drystack.parallel import CandidatePool

    return CandidatePool(workers) if workers > 1 else nullcontext()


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
    from drystack.physics import PhysicsConfig
    from drystack.policies import WALL_POLICIES
    from drystack.records import settings_from_json, shown
    from drystack.support import SUPPORT_METHODS, SUPPORT_SURFACES, SupportConfig
    from drystack.targets import Wall
    from drystack.variants import DEFAULT_WALL_VARIANT, wall_variant
    from drystack.verify import PHYSICS_CHECKS

    checks = {
        PhysicsConfig: PHYSICS_CHECKS,
        SupportConfig: {
            "positive": ("gap_m", "candidate_faces"),
            "non_negative": ("face_samples",),
            "choices": {"method": SUPPORT_METHODS, "surface": SUPPORT_SURFACES},
        },
    }
    record, where = ({}, "--config") if args.config is None else read_config(args.config)
    settings, wall_record, policy = dict(record), {}, "hierarchical"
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
        config = settings_from_json(base, settings, where, checks)
    except DrystackError as e:
        top_level = str(e).startswith(f"{where}: unknown field")
        if variant.planner == "mason" and args.variant is None and top_level:
            raise DrystackError(
                f'{e} (the mason planner\'s settings; add --variant greedy, or "planner": '
                '"greedy", for the greedy planner\'s)'
            ) from None
        raise
    wall = settings_from_json(Wall(), wall_record, f"{where}.wall")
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


def cmd_verify(args) -> int:
    from drystack.plan import load_plan
    from drystack.verify import planned_physics, shake, verify

    plan = load_plan(args.plan)
    if not plan.steps:
        raise DrystackError(f"{args.plan}: the plan has no steps")
    physics = planned_physics(plan)
    report = verify(
        plan, seconds=args.seconds, tolerance_m=args.tolerance_mm / 1000, physics=physics
    )
    shaken = None
    if args.shake_mm is not None:
        shaken = shake(
            plan,
            amplitude_m=args.shake_mm / 1000,
            frequency_hz=args.shake_hz,
            seconds=args.shake_seconds,
            direction=args.shake_direction,
            tolerance_m=args.tolerance_mm / 1000,
            physics=physics,
        )
    if args.json:
        figures = None
        if plan.target.get("type") == "wall":
            from drystack.walls.quality import quality, tilt_margin_deg

            figures = quality(plan) | {"tilt_margin_deg": tilt_margin_deg(plan, physics)}
        print(
            json.dumps(
                {
                    "verify": report.to_json(),
                    "shake": shaken.to_json() if shaken else None,
                    "quality": figures,
                },
                indent=2,
            )
        )
    else:
        table = Table(
            title=f"verify {args.plan}: {len(plan.steps)} stones, {args.seconds:g} s standing"
        )
        for col in ("stone", "course", "displacement (mm)", "rotation (deg)", "ok"):
            table.add_column(col, justify="right" if col != "stone" else "left")
        for s in report.stones:
            ok = s.displacement_m <= report.tolerance_m
            table.add_row(
                s.stone,
                str(s.course + 1),
                f"{s.displacement_m * 1000:.2f}",
                f"{np.degrees(s.rotation_rad):.2f}",
                "yes" if ok else "[red]NO[/red]",
            )
        console.print(table)
        verdict = "[green]PASSED[/green]" if report.passed else "[red]FAILED[/red]"
        console.print(
            f"{verdict}: largest displacement {report.max_displacement_m * 1000:.2f} mm (tolerance {args.tolerance_mm:g} mm)",
            soft_wrap=True,
        )

        if shaken:
            what = (
                f"failed after {shaken.failure_time_s:.2f} s ({shaken.first_stone} moved > {args.tolerance_mm:g} mm)"
                if shaken.failed
                else f"survived {shaken.seconds:g} s (largest displacement {shaken.max_displacement_m * 1000:.1f} mm)"
            )
            console.print(
                f"shake {shaken.direction} {shaken.amplitude_m * 1000:g} mm at {shaken.frequency_hz:g} Hz "
                f"(peak {shaken.peak_acceleration_m_s2:.2f} m/s^2): {what}",
                soft_wrap=True,
            )

    ok = report.passed and (shaken is None or not shaken.failed)
    return 0 if ok else 1


# ---------------------------------------------------------------------------------------------
# The parser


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
        type=positive_float,
        help="multiply mesh coordinates by this to get metres (e.g. 0.001 for mm)",
    )


def add_physics_rate(p: argparse.ArgumentParser, keep: bool = False) -> None:
    """``--physics-hz``: the engine's rate for a planning command (see
    :func:`drystack.feasible.at_engine_rate`), and ``--friction-anchor``
    (:attr:`drystack.physics.PhysicsConfig.friction_anchor`). With ``keep`` both default to
    None: the settings keep their own (``drystack wall``'s variant or ``--config``)."""
    from drystack.physics import PhysicsConfig

    hz = 1.0 / PhysicsConfig().timestep_s
    anchor = "on" if PhysicsConfig().friction_anchor else "off"
    own = "the settings' own, " if keep else ""
    p.add_argument(
        "--physics-hz",
        type=positive_float,
        default=None if keep else hz,
        help=f"engine steps a second (default {own}{hz:g}); the feasible test's step counts are "
        "scaled with it, so that its durations stay the same, and the plan is verified at it",
    )
    p.add_argument(
        "--friction-anchor",
        action=argparse.BooleanOptionalAction,
        default=None if keep else PhysicsConfig().friction_anchor,
        help="keep each contact's friction anchor, so that stones held by static friction do not "
        "creep (Bullet's friction anchors; the plan records it and drystack verify rebuilds with "
        f"them) (default {own}{anchor})",
    )


def build_parser() -> argparse.ArgumentParser:
    from drystack.targets import Wall
    from drystack.variants import DEFAULT_WALL_VARIANT

    default_wall = Wall()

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

    feas = sub.add_parser(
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

    wall = sub.add_parser(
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

    ver = sub.add_parser("verify", help="rebuild a plan in a fresh world and check that it stands")
    ver.add_argument("plan", metavar="PLAN")
    ver.add_argument("--seconds", type=positive_float, default=5.0, help="standing time, s")
    ver.add_argument("--tolerance-mm", type=positive_float, default=10.0)
    ver.add_argument("--shake-mm", type=positive_float, help="also shake the base: amplitude, mm")
    ver.add_argument("--shake-hz", type=positive_float, default=2.0)
    ver.add_argument("--shake-seconds", type=positive_float, default=5.0)
    ver.add_argument("--shake-direction", choices=("across", "along"), default="across")
    ver.add_argument("--json", action="store_true")
    ver.set_defaults(func=cmd_verify)

    bench = sub.add_parser("bench", help="experiments: write tables, CSV files and plots")
    bench_sub = bench.add_subparsers(dest="bench_command", metavar="EXPERIMENT")
    bench_sub.required = True

    # Commands that live with their subsystem register themselves.
    from drystack.perception.commands import register as register_perception

    register_perception(sub, bench_sub)
    from drystack.bench.commands import register as register_towers

    register_towers(sub, bench_sub)
    from drystack.bench.execution import register as register_execution

    register_execution(sub, bench_sub)
    from drystack.exports.commands import register as register_export

    register_export(sub)
    from drystack.view.commands import register as register_view

    register_view(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.showwarning = _show_warning
    try:
        return int(args.func(args) or 0)
    except DrystackError as e:
        from rich.markup import escape  # a message may hold brackets: pip install 'drystack[x]'

        err_console.print(f"[red]error:[/red] {escape(str(e))}", highlight=False, soft_wrap=True)
        return 2
    except KeyboardInterrupt:
        err_console.print("interrupted")
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
