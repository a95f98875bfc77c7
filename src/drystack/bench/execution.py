"""Execution in simulation on the command line: ``drystack execute`` and ``drystack bench execution``.

``drystack bench execution`` runs open loop and closed loop on the same plans with the same
error draws (trial k of a plan draws its errors from (seed, k) in both modes), pools the wall
plans per course (Table 3's layout) and the tower plans per stone (Table 2's), and compares the
two modes trial by trial: the difference of their collapse and poor-placement rates with a
paired bootstrap 95 % interval over trials.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from drystack.argtypes import non_negative_float, positive_float, positive_int

# drystack.cli imports this module while it builds its parser, so everything heavy of
# drystack's is imported inside the command functions. It never imports the CLI: its shared
# helpers are drystack.console's and drystack.commands'.


# ---------------------------------------------------------------------------------------------
# Shared options


def add_error_options(p: argparse.ArgumentParser) -> None:
    """The error models' options (see drystack.execute.ErrorModel); defaults are ErrorModel's."""
    from drystack.execute import ErrorModel

    d = ErrorModel()
    g = p.add_argument_group("error models")
    g.add_argument(
        "--zero-error", action="store_true", help="no error at all (the plan executed exactly)"
    )
    g.add_argument(
        "--detection",
        choices=("gaussian", "empirical", "none"),
        default=d.detection,
        help="pose detection error: a Gaussian fitted to the perception benchmark (default), the "
        "benchmark's own detection errors drawn at random (empirical), or none",
    )
    g.add_argument(
        "--detection-mm",
        type=non_negative_float,
        default=d.detection_translation_sd_m * 1000,
        help=f"gaussian detection: s.d. per axis, mm (default {d.detection_translation_sd_m * 1000:g})",
    )
    g.add_argument(
        "--detection-deg",
        type=non_negative_float,
        default=d.detection_rotation_sd_deg,
        help=f"gaussian detection: rotation s.d. per axis, deg (default {d.detection_rotation_sd_deg:g})",
    )
    g.add_argument(
        "--perception-results",
        metavar="FILE",
        default=None,
        help="empirical detection: a perception benchmark's results (default: the shipped "
        "drystack/data/perception.json)",
    )
    g.add_argument(
        "--placement-mm",
        type=non_negative_float,
        default=d.placement_translation_sd_m * 1000,
        help=f"grasp/placement error s.d. per axis, mm (default {d.placement_translation_sd_m * 1000:g})",
    )
    g.add_argument(
        "--placement-deg",
        type=non_negative_float,
        default=d.placement_rotation_sd_deg,
        help=f"grasp/placement rotation s.d. per axis, deg (default {d.placement_rotation_sd_deg:g})",
    )
    g.add_argument(
        "--release-mm",
        type=non_negative_float,
        default=d.release_height_m * 1000,
        help=f"release height above the pose, mm (default {d.release_height_m * 1000:g})",
    )
    g.add_argument(
        "--friction-sd",
        type=non_negative_float,
        default=d.friction_sd,
        help=f"reality gap: relative s.d. of friction (default {d.friction_sd:g})",
    )
    g.add_argument(
        "--mass-sd",
        type=non_negative_float,
        default=d.mass_sd,
        help=f"reality gap: relative s.d. of mass (default {d.mass_sd:g})",
    )
    g.add_argument(
        "--mesh-noise-mm",
        type=non_negative_float,
        default=d.mesh_noise_m * 1000,
        help=f"reality gap: r.m.s. surface displacement of the executed stone, mm (default {d.mesh_noise_m * 1000:g})",
    )
    j = p.add_argument_group("judging a placement")
    j.add_argument(
        "--tolerance-mm",
        type=positive_float,
        default=10.0,
        help="a stone farther than this from its pose is a poor placement; stones of the "
        "structure moved farther than this count toward a collapse (default 10)",
    )
    j.add_argument(
        "--tolerance-deg",
        type=positive_float,
        default=20.0,
        help="a stone turned more than this from its pose is a poor placement (default 20)",
    )


def add_replan_options(p: argparse.ArgumentParser) -> None:
    """The closed loop's choices (see drystack.execute.ReplanConfig)."""
    g = p.add_argument_group("closed loop")
    g.add_argument(
        "--replan-always",
        action="store_true",
        help="re-plan every placement, even where the planned pose is a success on the "
        "observed structure (default: keep it)",
    )
    g.add_argument(
        "--place-anyway",
        action="store_true",
        help="where neither the planned pose is a success nor a re-planned one stands on the "
        "observed structure, place the stone as planned (default: set it aside)",
    )


def replan_from(args):
    """The ReplanConfig of the parsed options."""
    from drystack.execute import ReplanConfig

    return ReplanConfig(keep_planned=not args.replan_always, set_aside=not args.place_anyway)


def _replan_flags(args) -> list[str]:
    return [
        *(["--replan-always"] if args.replan_always else []),
        *(["--place-anyway"] if args.place_anyway else []),
    ]


def errors_from(args):
    """The ErrorModel of the parsed options."""
    from drystack.errors import DrystackError
    from drystack.execute import ErrorModel, perception_errors

    if args.zero_error:
        return ErrorModel.zero()
    samples = ()
    if args.detection == "empirical":
        samples = (
            perception_errors(args.perception_results)
            if args.perception_results
            else perception_errors()
        )
    try:
        return ErrorModel(
            detection=args.detection,
            detection_translation_sd_m=args.detection_mm / 1000,
            detection_rotation_sd_deg=args.detection_deg,
            detection_samples=samples,
            placement_translation_sd_m=args.placement_mm / 1000,
            placement_rotation_sd_deg=args.placement_deg,
            release_height_m=args.release_mm / 1000,
            friction_sd=args.friction_sd,
            mass_sd=args.mass_sd,
            mesh_noise_m=args.mesh_noise_mm / 1000,
        )
    except ValueError as e:
        raise DrystackError(str(e)) from None


def config_from(args):
    from drystack.execute import ExecutionConfig

    return ExecutionConfig(tolerance_m=args.tolerance_mm / 1000, tolerance_deg=args.tolerance_deg)


def _error_flags(args) -> list[str]:
    if args.zero_error:
        return ["--zero-error"]
    flags = [f"--detection {args.detection}"]
    if args.detection == "gaussian":
        flags += [
            f"--detection-mm {args.detection_mm:g}",
            f"--detection-deg {args.detection_deg:g}",
        ]
    elif args.detection == "empirical" and args.perception_results:
        flags.append(f"--perception-results {args.perception_results}")
    flags += [
        f"--placement-mm {args.placement_mm:g}",
        f"--placement-deg {args.placement_deg:g}",
        f"--release-mm {args.release_mm:g}",
        f"--friction-sd {args.friction_sd:g}",
        f"--mass-sd {args.mass_sd:g}",
        f"--mesh-noise-mm {args.mesh_noise_mm:g}",
        f"--tolerance-mm {args.tolerance_mm:g}",
        f"--tolerance-deg {args.tolerance_deg:g}",
    ]
    return flags


# ---------------------------------------------------------------------------------------------
# drystack execute


def cmd_execute(args) -> int:
    import json

    from drystack.console import console, progress_bar
    from drystack.execute import execute, markdown
    from drystack.fileio import atomic_write_json, atomic_write_text, json_ready
    from drystack.plan import load_plan

    errors = errors_from(args)
    config = config_from(args)
    sequence = replay_sequence(args)
    plan = sequence.plan if sequence else load_plan(args.plan)
    if sequence:  # the program is the robot's whole knowledge: no pose errors are drawn
        errors = replace(
            errors,
            detection="none",
            placement_translation_sd_m=0.0,
            placement_rotation_sd_deg=0.0,
            release_height_m=sequence.release_height_m,
        )
    mode = "closed loop" if args.closed_loop else "open loop"
    total = args.trials * max(1, len(plan.steps))
    arm = None
    if args.arm:
        from drystack.arm import ArmConfig

        arm = sequence.arm if sequence else ArmConfig()
    with progress_bar(f"executing ({mode})", total) as update:
        report = execute(
            plan,
            errors,
            config,
            trials=args.trials,
            seed=args.seed,
            closed_loop=args.closed_loop,
            replan=replan_from(args),
            plan_name=str(args.plan),
            progress=update,
            arm=arm,
            programs=sequence.programs if sequence else None,
        )
    command = " ".join(
        [
            f"drystack execute {args.plan}",
            f"--trials {args.trials}",
            f"--seed {args.seed}",
            *(["--closed-loop", *_replan_flags(args)] if args.closed_loop else []),
            *(["--arm"] if args.arm else []),
            *_error_flags(args),
        ]
    )
    out = Path(args.out) if args.out else Path(args.plan).parent / "execution"
    data = report.to_json() | {"command": command}
    paths = [
        atomic_write_json(out / "execution.json", json_ready(data)),
        atomic_write_text(out / "execution.md", markdown(report, command)),
    ]
    if args.gif:
        frames: list = []
        with progress_bar("drawing execution.gif", 1) as update:
            if arm is not None:
                paths.append(arm_gif(plan, errors, config, args, out / "execution.gif"))
            else:
                first_trial(plan, errors, config, args, frames=frames)
                paths.append(
                    execution_gif(
                        frames, out / "execution.gif", f"{Path(args.plan).parent.name} trial 1"
                    )
                )
            update(1, 1)
    if args.json:
        print(json.dumps(json_ready(data), indent=2))
        return 0
    console.print(markdown(report, command), markup=False, highlight=False, soft_wrap=True)
    for p in paths:
        console.print(f"wrote {p}")
    return 0


def replay_sequence(args):
    """The sequence file ``drystack execute SEQUENCE --arm`` replays
    (:mod:`drystack.exports.sequence`), or None for a plan file."""
    from drystack.errors import DrystackError
    from drystack.exports.sequence import is_sequence_file, load_sequence

    if not is_sequence_file(args.plan):
        return None
    if not args.arm:
        raise DrystackError(f"{args.plan}: a sequence file is replayed by the arm: add --arm")
    if args.closed_loop:
        raise DrystackError(
            f"{args.plan}: a sequence is replayed as it is; --closed-loop re-plans (give it the plan)"
        )
    if args.gif:
        raise DrystackError(f"{args.plan}: --gif draws a plan's execution (give it the plan)")
    return load_sequence(args.plan)


def first_trial(plan, errors, config, args, **drawing):
    """Trial 1 of ``drystack execute``'s options, for drawing (``drawing``: execute_trial's
    ``frames``, ``arm`` and ``on_frame``)."""
    from drystack.execute import execute_trial

    return execute_trial(
        plan, errors, config, args.seed, 0, args.closed_loop, replan_from(args), **drawing
    )


def save_gif(images: list, path: Path, frame_ms: int, last_ms: int) -> Path:
    """``images`` (PIL) as a looping GIF at ``path``, each shown ``frame_ms``, the last
    ``last_ms``; written atomically."""
    import io

    from PIL import Image

    from drystack.fileio import atomic_write_bytes

    images = [im.convert("P", palette=Image.Palette.ADAPTIVE) for im in images]
    buf = io.BytesIO()
    durations = [frame_ms] * (len(images) - 1) + [last_ms]
    images[0].save(
        buf, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0
    )
    return atomic_write_bytes(path, buf.getvalue())


def execution_gif(frames: list, path: Path, title: str) -> Path:
    """A GIF with one frame per placement of an execution: the stones where they really are."""
    import io

    import numpy as np
    from PIL import Image

    from drystack.render import Placed, render_png

    pts = [pose.apply(stone.vertices) for stone, pose, _ in frames[-1]] if frames else []
    lo = np.vstack(pts).min(axis=0) if pts else np.array([-0.1, -0.1, 0.0])
    hi = np.vstack(pts).max(axis=0) if pts else np.array([0.1, 0.1, 0.1])
    lo[2] = 0.0
    images = []
    for k, frame in enumerate(frames, start=1):
        items = [Placed(stone, pose, course) for stone, pose, course in frame]
        png = render_png(
            items, None, f"{title} - placement {k} of {len(frames)}", 300, (9.0, 4.5), 80, (lo, hi)
        )
        images.append(Image.open(io.BytesIO(png)))
    return save_gif(images, path, 600, 2500)


def arm_gif(plan, errors, config, args, path: Path, every_steps: int = 80) -> Path:
    """Trial 1 executed by the arm, drawn by PyBullet's renderer every ``every_steps`` steps."""
    import numpy as np
    from PIL import Image

    from drystack.arm import ArmConfig, render_frame

    centre = np.mean([s.pose.p[:2] for s in plan.steps], axis=0)
    eye = (centre[0] + 0.55, centre[1] + 0.75, 0.55)
    look = (centre[0] + 0.05, centre[1] - 0.2, 0.05)
    images = []
    first_trial(
        plan,
        errors,
        config,
        args,
        arm=ArmConfig(frame_every_steps=every_steps),
        on_frame=lambda w: images.append(Image.fromarray(render_frame(w, eye, look))),
    )
    return save_gif(images, path, 80, 2000)


# ---------------------------------------------------------------------------------------------
# drystack bench execution


def run_bench(
    plans: list, errors, config, trials: int, seed: int, progress=None, replan=None
) -> dict:
    """Open and closed loop (re-planning with ``replan``, a ReplanConfig; None: the default) on
    each (name, plan); {name: {"open-loop": report, "closed-loop": report}}.
    ``progress(done, total)`` counts placements."""
    from drystack.execute import ReplanConfig, execute

    replan = replan or ReplanConfig()

    total = sum(2 * trials * len(p.steps) for _, p in plans)
    done = 0
    out = {}
    for name, plan in plans:
        out[name] = {}
        for closed in (False, True):
            base = done
            rep = execute(
                plan,
                errors,
                config,
                trials=trials,
                seed=seed,
                closed_loop=closed,
                replan=replan,
                plan_name=name,
                progress=None
                if progress is None
                else (lambda d, n, b=base: progress(b + d, total)),
            )
            done += trials * len(plan.steps)
            out[name][rep.mode] = rep
    return out


def bench_report(results: dict, command: str, seconds: float) -> tuple[dict, str]:
    """The JSON record and the Markdown tables of a bench run."""
    from drystack.execute import (
        PAPER_TABLE3,
        course_table,
        describe_errors,
        group_rates,
        paired_difference,
        paired_mean_difference,
        stone_table,
        trial_grid,
    )

    data = {
        "format": "drystack.bench-execution/1",
        "command": command,
        "seconds": seconds,
        "targets": {},
    }
    lines = []
    first = next(iter(next(iter(results.values())).values()))
    for kind, by in (("wall", "course"), ("tower", "stone")):
        names = [n for n, r in results.items() if r["open-loop"].target == kind]
        if not names:
            continue
        entry = {"plans": names}
        title = "Walls" if kind == "wall" else "Towers"
        lines += [
            f"### {title}: {len(names)} plan(s), {len(results[names[0]]['open-loop'].trials)} trials each, open vs closed loop",
            "",
        ]
        for mode in ("open-loop", "closed-loop"):
            reps = [results[n][mode] for n in names]
            groups = group_rates(reps, by)
            trials = [t for r in reps for t in r.trials]
            entry[mode] = {
                "groups": groups,
                "trials": len(trials),
                "without_collapse": sum(not t.collapsed for t in trials),
                "placements": sum(len(t.steps) for t in trials),
                "replanned": sum(s.replan == "replanned" for t in trials for s in t.steps),
                "kept": sum(s.replan == "kept" for t in trials for s in t.steps),
                "set_aside": sum(s.replan == "set_aside" for t in trials for s in t.steps),
                "fallback": sum(s.replan == "fallback" for t in trials for s in t.steps),
                "seconds": sum(t.seconds for t in trials),
            }
            lines.append(f"**{mode}**")
            lines.append("")
            if by == "course":
                lines += course_table(groups, paper=(mode == "open-loop"), label=mode)
            else:
                lines += stone_table(groups, label=mode)
            lines.append("")
        open_t = [t for n in names for t in results[n]["open-loop"].trials]
        closed_t = [t for n in names for t in results[n]["closed-loop"].trials]
        cmp = {o: paired_difference(open_t, closed_t, o) for o in ("collapse", "poor_placement")}
        entry["open_minus_closed"] = cmp
        in_place = paired_mean_difference(
            [t.in_place for t in open_t], [t.in_place for t in closed_t]
        )
        entry["in_place_open_minus_closed"] = in_place
        collapsed = paired_mean_difference(
            [float(t.collapsed) for t in open_t], [float(t.collapsed) for t in closed_t]
        )
        entry["collapsed_executions_open_minus_closed"] = collapsed
        eo, ec = entry["open-loop"], entry["closed-loop"]
        paper = (
            f" (the paper, open loop: {PAPER_TABLE3['walls_without_collapse'][0]} of {PAPER_TABLE3['walls_without_collapse'][1]} walls)"
            if kind == "wall"
            else ""
        )
        lines += [
            f"Executions without collapse: open loop {eo['without_collapse']} of {eo['trials']}, "
            f"closed loop {ec['without_collapse']} of {ec['trials']}{paper}.",
            "",
            "| open loop minus closed loop (paired trials) | open | closed | difference | 95 % CI |",
            "|---|---|---|---|---|",
        ]
        for o, c in cmp.items():
            lines.append(
                f"| {o.replace('_', ' ')} rate | {c['rate_a']:.3f} | {c['rate_b']:.3f} | "
                f"{c['difference']:+.3f} | {c['ci95'][0]:+.3f} to {c['ci95'][1]:+.3f} |"
            )
        lines.append(
            f"| executions with a collapse | {collapsed['mean_a']:.3f} | "
            f"{collapsed['mean_b']:.3f} | {collapsed['difference']:+.3f} | "
            f"{collapsed['ci95'][0]:+.3f} to {collapsed['ci95'][1]:+.3f} |"
        )
        lines.append(
            f"| stones in place at the end (mean per execution) | {in_place['mean_a']:.2f} | "
            f"{in_place['mean_b']:.2f} | {in_place['difference']:+.2f} | "
            f"{in_place['ci95'][0]:+.2f} to {in_place['ci95'][1]:+.2f} |"
        )
        lines += [
            "",
            f"Closed loop kept the planned pose of {ec['kept']} of {ec['placements']} placements "
            f"(it stood on the observed structure) and re-planned {ec['replanned']}; for "
            f"{ec['set_aside'] + ec['fallback']} no pose stood ({ec['set_aside']} stones set "
            f"aside, {ec['fallback']} placed as planned); "
            f"{eo['seconds']:.0f} s open loop, {ec['seconds']:.0f} s closed loop.",
            "",
        ]
        if kind == "tower":
            for n in names:
                lines += [
                    f"Table 2 layout, open loop, {n}:",
                    "",
                    *trial_grid(results[n]["open-loop"]),
                    "",
                ]
        data["targets"][kind] = entry
    data["errors"] = first.errors.to_json()
    data["config"] = first.config.to_json()
    data["plans"] = {n: {m: r.to_json() for m, r in modes.items()} for n, modes in results.items()}
    lines += [
        "Errors: "
        + describe_errors(first.errors)
        + f". Tolerance {first.config.tolerance_m * 1000:g} mm / "
        f"{first.config.tolerance_deg:g} deg; a collapse: {first.config.collapse_min_moved} or more placed stones moved "
        "beyond the tolerance in one placement. Rates with Wilson 95 % intervals; differences with a paired "
        "bootstrap (4000 resamples of trials). Same trial index, same error draws in both modes.",
        "",
        f"Command: `{command}` ({seconds:.0f} s).",
    ]
    return data, "\n".join(lines) + "\n"


def cmd_bench_execution(args) -> int:
    import time

    from drystack.console import console, err_console, progress_bar
    from drystack.errors import DrystackError
    from drystack.fileio import atomic_write_json, atomic_write_text, json_ready
    from drystack.plan import load_plan

    plans = []
    for p in args.plans:
        plan = load_plan(p)
        if not plan.steps:
            raise DrystackError(f"{p}: the plan has no steps")
        plans.append((str(p), plan))
    errors = errors_from(args)
    config = config_from(args)
    command = " ".join(
        [
            "drystack bench execution",
            *[str(p) for p in args.plans],
            f"--trials {args.trials}",
            f"--seed {args.seed}",
            *_error_flags(args),
            *_replan_flags(args),
            f"--out {args.out}",
        ]
    )
    t0 = time.perf_counter()
    total = sum(2 * args.trials * len(p.steps) for _, p in plans)
    last = [0.0]

    def progress(done, n):
        update(done, n)
        if not err_console.is_terminal and time.perf_counter() - last[0] > 60:
            last[0] = time.perf_counter()
            print(
                f"[{done}/{n}] placements, {time.perf_counter() - t0:.0f} s",
                file=sys.stderr,
                flush=True,
            )

    with progress_bar("executing open and closed loop", total) as update:
        results = run_bench(
            plans, errors, config, args.trials, args.seed, progress, replan_from(args)
        )
    seconds = time.perf_counter() - t0
    data, md = bench_report(results, command, seconds)
    out = Path(args.out)
    paths = [
        atomic_write_json(out / "execution.json", json_ready(data)),
        atomic_write_text(out / "execution.md", md),
    ]
    console.print(md, markup=False, highlight=False, soft_wrap=True)
    for p in paths:
        console.print(f"wrote {p}")
    return 0


# ---------------------------------------------------------------------------------------------


def register(subparsers, bench_subparsers) -> None:
    """Add ``drystack execute`` and ``drystack bench execution`` to the ``drystack`` parser."""
    ex = subparsers.add_parser(
        "execute",
        help="execute a plan in simulation with a robot's errors; failure rates (Tables 2-3)",
        description=(
            "Place the plan's stones in order in a fresh world, each at its planned pose disturbed "
            "by the error models (pose detection, grasp/placement, release height, a reality gap "
            "in friction, mass and shape), let each settle, and classify the placement: success, "
            "poor placement (the stone ends off its pose or moves one other stone), structure "
            "collapse (two or more placed stones move). Over TRIALS executions, report the rates "
            "per course (walls, Table 3) or per stone (towers, Table 2) and write execution.json "
            "and execution.md to --out (default: execution/ beside the plan). --closed-loop "
            "checks each placement on the observed structure and re-plans it where it would fail."
        ),
    )
    ex.add_argument(
        "plan",
        metavar="PLAN",
        help="plan.json, or with --arm a sequence file (drystack export --format sequence), "
        "whose pick, grasp and place poses the arm then replays as they are",
    )
    ex.add_argument("--trials", type=positive_int, default=10)
    ex.add_argument("--seed", type=int, default=0)
    ex.add_argument(
        "--closed-loop",
        action="store_true",
        help="observe the structure after each placement; re-plan the next one against it where "
        "its planned pose would not be a success there, and set aside a stone no pose stands for",
    )
    add_error_options(ex)
    add_replan_options(ex)
    ex.add_argument(
        "--arm",
        action="store_true",
        help="a simulated Franka Panda picks each stone from a pick-up area and places it",
    )
    ex.add_argument("--gif", action="store_true", help="also draw trial 1 as execution.gif")
    ex.add_argument("--json", action="store_true", help="print the JSON result")
    ex.add_argument("--out", metavar="DIR", help="where to write execution.json and execution.md")
    ex.set_defaults(func=cmd_execute)

    be = bench_subparsers.add_parser(
        "execution",
        help="open vs closed loop on the same plans and error draws (Tables 2 and 3)",
        description=(
            "Execute each PLAN open loop and closed loop, TRIALS times each, with the same error "
            "draws in both modes; pool walls per course and towers per stone; compare the modes' "
            "collapse and poor-placement rates with paired bootstrap intervals; write "
            "execution.json and execution.md to --out."
        ),
    )
    be.add_argument("plans", nargs="+", metavar="PLAN", help="plan.json files (walls and towers)")
    be.add_argument("--trials", type=positive_int, default=20, help="executions per plan and mode")
    be.add_argument("--seed", type=int, default=0)
    add_error_options(be)
    add_replan_options(be)
    be.add_argument("--out", required=True, metavar="DIR")
    be.set_defaults(func=cmd_bench_execution)
