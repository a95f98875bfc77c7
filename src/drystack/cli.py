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
    course_numbers,
    non_negative_float,
    non_negative_int,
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
    from drystack.planner import PlannerConfig, plan_wall
    from drystack.policies import WALL_POLICIES
    from drystack.support import SupportConfig
    from drystack.targets import Wall
    from drystack.variants import WALL_VARIANTS, wall_variant

    if args.list_variants:
        for v in WALL_VARIANTS.values():
            console.print(f"{v.name:8s} {v.line}", highlight=False, soft_wrap=True)
        return 0
    variant = wall_variant(args.variant)
    if args.record:  # before planning: a missing optional package is said at once
        from drystack.record import require_rerun

        require_rerun()
    if not args.out:
        raise DrystackError("drystack wall needs --out DIR (the folder for the plan and pictures)")
    out = out_folder(args.out)
    if variant.planner == "mason":
        _refuse_greedy_options(args)
        return _mason_wall(args, out)
    try:
        wall = Wall(
            length_m=args.length,
            thickness_m=args.thickness,
            courses=args.courses,
            corner_offset_m=args.corner_offset,
            joint_m=args.joint / 1000 if args.joint is not None else None,
            bond_m=args.bond / 1000 if args.bond else None,
            bond_spans_m=args.bond_spans / 1000 if args.bond_spans else None,
            bond_corners_m=args.bond_corners / 1000 if args.bond_corners else None,
        )
    except ValueError as e:
        raise DrystackError(str(e)) from None
    beyond = [c for c in args.header_courses if c > wall.courses]
    if beyond:
        raise DrystackError(f"--header-courses {beyond[0]}: the wall has {wall.courses} courses")
    stones = load_stones(args)
    out.mkdir(parents=True, exist_ok=True)
    stones = stage_stones(stones, out)
    config = PlannerConfig(
        feasible=replace(
            PlannerConfig().feasible,
            sampler=args.sampler,
            orientations_per_position=args.orientations,
            flat_yaw_deg=args.yaw,
            flat_yaw_spread_deg=args.yaw_spread,
            dynamics=args.dynamics,
            reseed=args.reseed,
            screen_factor=args.screen,
            release_heights=args.release_heights,
            hold_steps=args.hold,
            early_exit_factor=args.early_exit,
        ),
        support=SupportConfig(method=args.support),
        max_trials=args.max_trials,
        max_empty_trials=args.give_up_after,
        load_test_weights=args.load_test,
        max_commits=args.max_commits,
        tilt_test_deg=args.tilt_test,
        plan_drift_m=args.plan_drift / 1000 if args.plan_drift > 0 else None,
        bed_probes=args.bed_probes,
        level_courses=args.level == "on",
        fresh_stand_s=args.fresh_stand,
        max_candidates_per_placement=args.budget_candidates,
        max_seconds_per_placement=args.budget_seconds,
        centre_on_bed=args.centre_on_bed,
        min_bed_m2=args.min_bed / 1e4 if args.min_bed > 0 else None,
        rebuilt_stand_s=args.rebuilt_stand,
        shake_commit_m=args.shake_commit / 1000,
        course_retries=args.course_retries,
        max_bed_tilt_deg=args.max_bed_tilt,
        stone_order=args.stone_order,
        reseat=args.reseat,
        header_courses=tuple(c - 1 for c in args.header_courses),
        quoins=args.quoins,
        commit_baseline=args.commit_baseline,
    )
    if variant.name == "paper":
        paper = variant.settings()
        config = replace(
            config,
            feasible=replace(
                config.feasible, sampler=paper.feasible.sampler, dynamics=paper.feasible.dynamics
            ),
            support=paper.support,
        )
    config = config.at_rate(args.physics_hz)  # the same settings at the default rate
    config = replace(config, physics=replace(config.physics, friction_anchor=args.friction_anchor))
    policy = WALL_POLICIES[args.policy]()
    with candidate_pool(args.workers) as pool, progress_bar("planning the wall", 1) as update:
        plan = plan_wall(
            stones,
            wall,
            policy,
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
    for r in m.get("course_retries", []):
        console.print(
            f"went back to plan course {r['course'] + 1} again "
            f"(the courses had {' '.join(map(str, r['stones_per_course']))} stones)"
        )
    for p in paths.values():
        console.print(f"wrote {p}")
    return 0


MASON_WALL_OPTIONS = frozenset(
    {"generate", "stones", "scale", "length", "thickness", "courses", "seed", "workers"}
    | {"physics_hz", "friction_anchor", "gif", "out", "variant", "list_variants", "record"}
)
"""The ``drystack wall`` options the mason planner takes; the others are the greedy planner's."""


def _refuse_greedy_options(args) -> None:
    """A one-line error for an option of the greedy planner given to the mason planner (it would
    be ignored)."""
    defaults = vars(build_parser().parse_args(["wall"]))
    for key, value in vars(args).items():
        if key in MASON_WALL_OPTIONS or key not in defaults or key in ("func", "command"):
            continue
        if value != defaults[key]:
            flag = "--" + key.replace("_", "-")
            raise DrystackError(
                f"{flag} is an option of the greedy planner: add --variant greedy (or paper)"
            )


def _mason_wall(args, out: Path) -> int:
    """``drystack wall`` with the mason planner: plan, write, verify, and say how it came out;
    exit 1 where the plan does not stand rebuilt from its file."""
    from drystack.plan import load_plan, stage_stones
    from drystack.targets import Wall
    from drystack.verify import planned_physics, verify
    from drystack.walls.mason import MasonConfig, plan_mason_wall
    from drystack.walls.quality import quality, tilt_margin_deg

    try:
        wall = Wall(length_m=args.length, thickness_m=args.thickness, courses=args.courses)
    except ValueError as e:
        raise DrystackError(str(e)) from None
    stones = load_stones(args)
    out.mkdir(parents=True, exist_ok=True)
    stones = stage_stones(stones, out)
    config = MasonConfig().at_rate(args.physics_hz) if args.physics_hz != 240 else MasonConfig()
    config = replace(config, physics=replace(config.physics, friction_anchor=args.friction_anchor))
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


def add_physics_rate(p: argparse.ArgumentParser) -> None:
    """``--physics-hz``: the engine's rate for a planning command (see
    :func:`drystack.feasible.at_engine_rate`), and ``--friction-anchor``
    (:attr:`drystack.physics.PhysicsConfig.friction_anchor`)."""
    from drystack.physics import PhysicsConfig

    p.add_argument(
        "--physics-hz",
        type=positive_float,
        default=1.0 / PhysicsConfig().timestep_s,
        help="engine steps a second (default %(default)g); the feasible test's step counts are "
        "scaled with it, so that its durations stay the same, and the plan is verified at it",
    )
    p.add_argument(
        "--friction-anchor",
        action=argparse.BooleanOptionalAction,
        default=PhysicsConfig().friction_anchor,
        help="keep each contact's friction anchor, so that stones held by static friction do not "
        "creep (Bullet's friction anchors; the plan records it and drystack verify rebuilds with "
        "them) "
        f"(default {'on' if PhysicsConfig().friction_anchor else 'off'})",
    )


def build_parser() -> argparse.ArgumentParser:
    from drystack.feasible import DYNAMICS
    from drystack.planner import PlannerConfig
    from drystack.policies import WALL_POLICIES
    from drystack.stones import STONE_ORDERS
    from drystack.targets import Wall
    from drystack.variants import DEFAULT_WALL_VARIANT

    planner = PlannerConfig()  # the wall command's defaults are the planner's
    joint_mm = Wall().joint_m * 1000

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
        "wall", help="plan a dry-stacked wall (Algorithms 2-3) and write plan, picture, 3-D file"
    )
    add_stone_source(wall)
    wall.add_argument(
        "--length", type=positive_float, default=0.32, help="wall length, m (default 0.32)"
    )
    wall.add_argument(
        "--thickness", type=positive_float, default=0.07, help="wall thickness, m (default 0.07)"
    )
    wall.add_argument(
        "--courses", type=positive_int, default=4, help="number of courses (default 4)"
    )
    wall.add_argument(
        "--joint",
        type=non_negative_float,
        default=joint_mm,
        metavar="MM",
        help="lay stones tight: corner stones with their outer end at the wall's end, the others "
        f"released this far from their neighbour (default {joint_mm:g} mm)",
    )
    wall.add_argument(
        "--bond",
        type=non_negative_float,
        default=0.0,
        metavar="MM",
        help="break joint: above the first course, prefer poses whose ends lie at least MM "
        "along the wall from every joint of the course below (default 0: off)",
    )
    wall.add_argument(
        "--bond-spans",
        type=non_negative_float,
        default=0.0,
        metavar="MM",
        help="break joint: above the first course, release a stone laid from a side only turned "
        "so that its far end lies at least MM along the wall from every joint of the course "
        "below (default 0: off)",
    )
    wall.add_argument(
        "--bond-corners",
        type=non_negative_float,
        default=0.0,
        metavar="MM",
        help="break joint at the corners: above the first course, lay a corner stone long or "
        "short enough, and turned so, that its inner end lies at least MM along the wall from "
        "every joint of the course below; the course's other stones follow it (default 0: off)",
    )
    wall.add_argument(
        "--loose-joints",
        dest="joint",
        action="store_const",
        const=None,
        help="release stones by their CoM over a band instead (the paper; corners over the stone below)",
    )
    wall.add_argument(
        "--corner-offset",
        type=float,
        default=None,
        metavar="M",
        help="how far inward of the CoM of the outermost stone below an upper corner stone's "
        "release band is centred, m (default: half the band, so that the band starts over that stone's CoM)",
    )
    wall.add_argument("--seed", type=int, default=0)
    wall.add_argument(
        "--policy",
        choices=tuple(WALL_POLICIES),
        default="hierarchical",
        help="the paper's filter; relaxed: it, falling back to the last non-empty filtered set; random",
    )
    wall.add_argument(
        "--sampler",
        choices=("uniform", "flat", "resting"),
        default=planner.feasible.sampler,
        help=f"orientation sampler (default {planner.feasible.sampler}; the paper: uniform)",
    )
    wall.add_argument(
        "--orientations",
        type=positive_int,
        default=planner.feasible.orientations_per_position,
        help="orientations per release position",
    )
    wall.add_argument(
        "--yaw",
        type=float,
        default=planner.feasible.flat_yaw_deg,
        help="flat and resting samplers: the direction of a stone's longest extent, degrees from "
        "the wall's (0: stretchers, along the wall; 90: headers, across it), within --yaw-spread",
    )
    wall.add_argument(
        "--yaw-spread",
        type=float,
        default=planner.feasible.flat_yaw_spread_deg,
        help="flat and resting samplers: stones within this many degrees of --yaw (180: any yaw)",
    )
    wall.add_argument(
        "--dynamics",
        choices=DYNAMICS,
        default=planner.feasible.dynamics,
        help="placed stones simulated while a candidate settles: all, those near it, or none "
        "(frozen: whether the structure bears the stone is left to the commit checks; default "
        f"{planner.feasible.dynamics}; the paper: full)",
    )
    wall.add_argument(
        "--release-heights",
        choices=("rays", "hulls"),
        default=planner.feasible.release_heights,
        help="read the structure under a release from the engine's rays or, about ten times "
        f"cheaper, the stones' hulls (default {planner.feasible.release_heights})",
    )
    wall.add_argument(
        "--hold",
        type=non_negative_int,
        default=planner.feasible.hold_steps,
        metavar="STEPS",
        help="rest check: steps of 1/240 s a settled candidate must then stay put (default "
        f"{planner.feasible.hold_steps}; 0: none, the paper, leaving the commit's stand test)",
    )
    wall.add_argument(
        "--early-exit",
        type=positive_float,
        default=planner.feasible.early_exit_factor,
        metavar="F",
        help="give a candidate up once it has moved F times the accept distance or angle "
        f"(default {planner.feasible.early_exit_factor:g}; 1: as soon as it has moved past them)",
    )
    wall.add_argument(
        "--screen",
        type=positive_int,
        default=planner.feasible.screen_factor,
        metavar="F",
        help="draw F times the orientations and release those whose CoM lies best over where "
        f"they would first touch the structure (default {planner.feasible.screen_factor}; 1: off, the paper)",
    )
    wall.add_argument(
        "--reseed",
        action=argparse.BooleanOptionalAction,
        default=planner.feasible.reseed,
        help="release a candidate once more where it came to rest too far from its release "
        f"(default {'on' if planner.feasible.reseed else 'off'}; the paper: off)",
    )
    wall.add_argument(
        "--centre-on-bed",
        action=argparse.BooleanOptionalAction,
        default=planner.centre_on_bed,
        help="release stones above the first course over the middle of the bed below instead "
        f"of the wall's axis (default {'on' if planner.centre_on_bed else 'off'})",
    )
    wall.add_argument(
        "--reseat",
        action=argparse.BooleanOptionalAction,
        default=planner.reseat,
        help="after each placement put the placed stones back at their poses in the plan, at "
        "rest, so that the engine's creep does not add up over a long wall "
        f"(default {'on' if planner.reseat else 'off'})",
    )
    wall.add_argument(
        "--quoins",
        action=argparse.BooleanOptionalAction,
        default=planner.quoins,
        help="lay the corner stones across the wall in the first, third, ... course and along "
        "it in the others, as masons lay quoins long and short "
        f"(default {'on' if planner.quoins else 'off'})",
    )
    wall.add_argument(
        "--commit-baseline",
        action=argparse.BooleanOptionalAction,
        default=planner.commit_baseline,
        help="judge a commit by what the new stone changes: the stand, tilt, fresh and drift "
        "checks allow each placed stone the motion the structure shows without it in the stand "
        "and tilt tests "
        f"(default {'on' if planner.commit_baseline else 'off'})",
    )
    wall.add_argument(
        "--min-bed",
        type=non_negative_float,
        default=(planner.min_bed_m2 or 0.0) * 1e4,
        metavar="CM2",
        help="a stone above the first course and below the top one must offer the next a flat "
        "bed of this many cm^2 (checked with Filter 1; default 0: off)",
    )
    wall.add_argument(
        "--rebuilt-stand",
        type=non_negative_float,
        default=planner.rebuilt_stand_s,
        metavar="S",
        help="keep a placement only if the plan so far stands S seconds rebuilt from its "
        "poses in a fresh world, as drystack verify rebuilds it "
        f"(default {planner.rebuilt_stand_s:g}; 0: off)",
    )
    wall.add_argument(
        "--shake-commit",
        type=non_negative_float,
        default=planner.shake_commit_m * 1000,
        metavar="MM",
        help="keep a placement only if the plan so far, rebuilt from its poses, survives the "
        f"shake test (MM across the wall at {planner.shake_commit_hz:g} Hz for "
        f"{planner.shake_commit_s:g} s, as drystack verify --shake-mm shakes it; default 0: off)",
    )
    wall.add_argument(
        "--load-test",
        type=float,
        default=planner.load_test_weights,
        metavar="W",
        help="keep a placement only if the structure holds still while W mean stone weights "
        "press on the new stone's top, at its centre and toward each side (default 0: off)",
    )
    wall.add_argument(
        "--tilt-test",
        type=non_negative_float,
        default=planner.tilt_test_deg,
        metavar="DEG",
        help="commit check: the structure must hold still under a base tilt of DEG toward each "
        f"side (default {planner.tilt_test_deg:g}; 0: off)",
    )
    drift_mm = 0.0 if planner.plan_drift_m is None else 1000 * planner.plan_drift_m
    wall.add_argument(
        "--plan-drift",
        type=non_negative_float,
        default=drift_mm,
        metavar="MM",
        help="commit check: no placed stone may lie more than MM mm from its pose in the plan "
        f"(placed stones creep under new ones; default {drift_mm:g}; 0: off)",
    )
    wall.add_argument(
        "--fresh-stand",
        type=non_negative_float,
        default=planner.fresh_stand_s,
        metavar="S",
        help="commit check: the wall must also stand S seconds in a world rebuilt from the "
        "stones' state, as the next placement's candidates see it "
        f"(default {planner.fresh_stand_s:g}; 0: off)",
    )
    wall.add_argument(
        "--bed-probes",
        type=non_negative_int,
        default=planner.bed_probes,
        metavar="N",
        help="commit check below the top course: a remaining stone released N times over the "
        f"new stone's top must come to rest on it at least once (default {planner.bed_probes}: off)",
    )
    wall.add_argument(
        "--level",
        choices=("on", "off"),
        default="on" if planner.level_courses else "off",
        help="lay each course to a line: try the stones whose thickness fills the bed up to the "
        "course's corner tops first, and take the pose whose top is nearest it (off: random "
        f"stones and poses, the paper; default {'on' if planner.level_courses else 'off'})",
    )
    wall.add_argument(
        "--course-retries",
        type=non_negative_int,
        metavar="N",
        default=planner.course_retries,
        help=f"when a course is left with fewer than {planner.min_course_stones} stones, go back "
        "and plan the course below again, up to N times in all; the best attempt is kept "
        f"(default {planner.course_retries})",
    )
    wall.add_argument(
        "--max-bed-tilt",
        type=non_negative_float,
        metavar="DEG",
        default=planner.max_bed_tilt_deg,
        help="below the top course, keep only poses whose thinnest extent stands within DEG of "
        "vertical (default: any)",
    )
    wall.add_argument(
        "--stone-order",
        choices=STONE_ORDERS,
        default=planner.stone_order,
        help="the stones a placement tries: drawn at random (Algorithm 3) or the broadest "
        f"first, with --level on still sorted by their fit to the course line (default "
        f"{planner.stone_order})",
    )
    wall.add_argument(
        "--max-commits",
        type=positive_int,
        metavar="N",
        default=planner.max_commits,
        help="poses of a stone's filtered set tried, one after another, until the wall stands "
        f"with one (default {planner.max_commits})",
    )
    wall.add_argument(
        "--support",
        choices=("contacts", "geometric"),
        default=planner.support.method,
        help="support polygon from the engine's contact points (the paper) or from geometry: "
        f"the stone's surface within 1 mm of the structure (default {planner.support.method})",
    )
    wall.add_argument(
        "--max-trials",
        type=positive_int,
        default=planner.max_trials,
        help="stones tried per placement (Algorithm 3)",
    )
    wall.add_argument(
        "--header-courses",
        type=course_numbers,
        default=(),
        metavar="LIST",
        help="courses (1 the first, e.g. 1 or 1,3) laid as headers: each stone's longest extent "
        "across the wall, within 15 deg, whatever --yaw says (default: none)",
    )
    wall.add_argument(
        "--give-up-after",
        type=positive_int,
        metavar="K",
        help="stop a placement once K stones in a row found no feasible pose at all "
        "(default: never)",
    )
    wall.add_argument(
        "--budget-candidates",
        type=positive_int,
        default=planner.max_candidates_per_placement,
        metavar="N",
        help="stop a placement's trials after N candidates (default: no budget)",
    )
    wall.add_argument(
        "--budget-seconds",
        type=positive_float,
        default=planner.max_seconds_per_placement,
        metavar="S",
        help="stop a placement's trials after S seconds (plans then depend on the machine's speed)",
    )
    add_physics_rate(wall)
    wall.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="processes that evaluate each placement's candidates and run the commit checks' "
        "fresh stand (and with --commit-baseline the structure's own motion) beside the "
        "planner (the same plan, bit for bit)",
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
        default=DEFAULT_WALL_VARIANT,
        metavar="NAME",
        help=f"how the wall is planned (default {DEFAULT_WALL_VARIANT}; --list-variants lists them); "
        "the options above but --length, --thickness, --courses, --seed, --physics-hz and "
        "--workers are the greedy planner's (variants greedy and paper)",
    )
    wall.add_argument(
        "--list-variants", action="store_true", help="list the named wall variants and exit"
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
