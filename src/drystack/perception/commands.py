"""Command-line entries of the perception subsystem (``drystack detect``, ``drystack bench perception``)."""

from __future__ import annotations

import argparse
import json

from drystack.argtypes import non_negative_float, positive_float, positive_int

# drystack.cli imports this module while it builds its parser, so everything of drystack's is
# imported inside the command functions. It never imports the CLI: its shared helpers are
# drystack.console's and drystack.commands'.


# ---------------------------------------------------------------------------------------------
# drystack detect


def cmd_detect(args) -> int:
    import numpy as np
    from rich.table import Table

    from drystack.console import console
    from drystack.fileio import atomic_write_json
    from drystack.geometry import Pose
    from drystack.perception.clouds import load_views
    from drystack.perception.pipeline import PerceptionConfig, detect_pose
    from drystack.stones import load_stone

    stone = load_stone(args.stone, scale=args.scale or 1.0)
    views = load_views(args.clouds, args.camera_poses, scale=args.cloud_scale)
    result = detect_pose(views, stone, PerceptionConfig(seed=args.seed))
    # The pose is the stone frame's (centre of mass, principal axes: what the planner uses);
    # the mesh file's own frame, for tools that place the file: p_world = T (scale * p_file).
    file_pose = Pose.from_matrix(result.pose.matrix() @ np.linalg.inv(stone.file_from_stone))
    record = {
        **result.to_json(),
        "mesh_file_pose": {**file_pose.to_json(), "scale": stone.scale},
        "stone": str(args.stone),
        "clouds": [str(c) for c in args.clouds],
        "camera_poses": str(args.camera_poses),
    }
    atomic_write_json(args.out, record)
    if args.json:
        print(json.dumps(record, indent=2))
        return 0 if result.trustworthy else 1
    p, q = result.pose.position, result.pose.quat_xyzw
    table = Table(title=f"pose of {stone.id} from {len(views)} views", show_header=False)
    table.add_column("", style="bold")
    table.add_column("")
    table.add_row("position (m)", "[" + ", ".join(f"{v:.5f}" for v in p) + "]")
    table.add_row("quat_xyzw", "[" + ", ".join(f"{v:.5f}" for v in q) + "]")
    table.add_row("fitness", f"{result.fitness:.3f}")
    table.add_row("RMSE (mm)", f"{1000 * result.rmse_m:.2f}")
    table.add_row(
        "views", f"{len(result.views_used)} merged, {len(result.views_rejected)} rejected"
    )
    table.add_row(
        "trustworthy",
        "yes" if result.trustworthy else "[red]no[/red]: " + "; ".join(result.reasons),
    )
    console.print(table)
    console.print(f"wrote {args.out}")
    return 0 if result.trustworthy else 1


# ---------------------------------------------------------------------------------------------
# drystack bench perception


def _stone_sets(args) -> dict[str, list]:
    """Stones by kind: ``--generate`` may list several kinds (``shale:10,cobble:10``); a
    ``--stones`` folder is one set, named for the folder, or split by the generator's id
    prefixes (``block-003``) when every id has one."""
    from pathlib import Path

    from drystack.commands import load_stones
    from drystack.stonegen import KINDS

    if args.stones:
        stones = load_stones(args)
        prefixes = {s.id.split("-")[0] for s in stones}
        if prefixes <= set(KINDS):
            return {k: [s for s in stones if s.id.split("-")[0] == k] for k in sorted(prefixes)}
        return {Path(args.stones).name or str(args.stones): stones}
    sets = {}
    for spec in (args.generate or "shale:10").split(","):
        sub = argparse.Namespace(**{**vars(args), "generate": spec.strip()})
        stones = load_stones(sub)
        sets[stones[0].id.split("-")[0]] = stones
    return sets


def cmd_bench_perception(args) -> int:
    from dataclasses import replace

    import numpy as np
    from rich.table import Table

    from drystack.console import console, progress_bar
    from drystack.fileio import atomic_write_json
    from drystack.perception.bench import BenchConfig, experiment, table_rows
    from drystack.perception.camera import DepthNoise, PoseError, ViewPlan
    from drystack.perception.pipeline import PerceptionConfig

    sets = _stone_sets(args)
    config = BenchConfig(
        trials=args.trials,
        seed=args.seed,
        view_plan=ViewPlan(views=args.views),
        depth_noise=replace(DepthNoise(), sigma_at_reference_m=args.depth_sigma_mm / 1000),
        pose_error=PoseError(args.pose_error_mm / 1000, float(np.radians(args.pose_error_deg))),
        perception=PerceptionConfig(seed=args.seed),
    )
    total = config.trials * len(sets)
    with progress_bar("perception trials", total) as update:
        offsets = {k: i * config.trials for i, k in enumerate(sets)}
        result = experiment(sets, config, lambda k, d, n: update(offsets[k] + d, total))
    if args.out:
        atomic_write_json(args.out, result)
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    header, rows = table_rows(result["kinds"])
    table = Table(
        title=(
            f"pose detection, {config.view_plan.views} views, depth noise "
            f"{args.depth_sigma_mm:g} mm at 0.4 m, camera pose error {args.pose_error_mm:g} mm / "
            f"{args.pose_error_deg:g} deg"
        )
    )
    for i, h in enumerate(header):
        table.add_column(h, justify="left" if i == 0 else "right")
    for r in rows:
        table.add_row(*r)
    # Piped or redirected, rich would squeeze the table into 80 columns.
    console.print(table, width=None if console.is_terminal else 150)
    if args.out:
        console.print(f"wrote {args.out}")
    return 0


# ---------------------------------------------------------------------------------------------


def register(subparsers, bench_subparsers) -> None:
    """Add this subsystem's commands to the ``drystack`` parser: top-level ones to
    ``subparsers``, experiments to ``bench_subparsers`` (``drystack bench ...``)."""
    det = subparsers.add_parser(
        "detect",
        help="a stone's pose from point clouds of a real RGB-D camera (Section 3.3)",
        description=(
            "Find a stone's pose from point clouds taken around it on a table. Each cloud (PLY or "
            "PCD) holds points in the camera's optical frame (x right, y down, z forward), in "
            "metres; POSES.json gives each camera's pose in the world (world_from_camera: "
            '{"poses": [{"cloud": "view0.ply", "position": [...], "quat_xyzw": [...]}, ...]}). '
            "Prints the stone's pose (its centre of mass and principal axes in the world) and "
            "writes it as JSON. Exit status 0: a trustworthy match; 1: a match that failed the "
            "checks (the reasons are printed); 2: bad input."
        ),
    )
    det.add_argument("--clouds", nargs="+", required=True, metavar="FILE", help="PLY or PCD files")
    det.add_argument(
        "--camera-poses", required=True, metavar="POSES.json", help="camera pose of each cloud"
    )
    det.add_argument("--stone", required=True, metavar="MESH", help="the stone's pre-scanned mesh")
    det.add_argument(
        "--scale", type=positive_float, help="multiply mesh coordinates by this to get metres"
    )
    det.add_argument(
        "--cloud-scale",
        type=positive_float,
        default=1.0,
        help="multiply cloud coordinates by this to get metres (0.001 for mm)",
    )
    det.add_argument(
        "--out", default="detection.json", metavar="FILE", help="JSON result (detection.json)"
    )
    det.add_argument("--seed", type=int, default=0, help="seed of the global registration")
    det.add_argument("--json", action="store_true", help="print the JSON result instead")
    det.set_defaults(func=cmd_detect)

    from drystack.commands import add_stone_source

    bp = bench_subparsers.add_parser(
        "perception",
        help="pose-detection accuracy on simulated wrist views (Section 3.3)",
        description=(
            "Random stone poses on the table, simulated RGB-D views with depth noise and camera "
            "pose error, the detection pipeline: success rate (< 5 deg and < 5 mm), median and "
            "90th-percentile errors, flips and seconds per detection, per stone kind. "
            "--generate takes several kinds: shale:10,cobble:10,block:10 (default shale:10)."
        ),
    )
    add_stone_source(bp)
    bp.add_argument("--trials", type=positive_int, default=40, help="trials per stone kind")
    bp.add_argument("--seed", type=int, default=0)
    bp.add_argument("--views", type=positive_int, default=6, help="camera views per detection")
    bp.add_argument(
        "--depth-sigma-mm",
        type=non_negative_float,
        default=1.0,
        help="depth noise at 0.4 m, mm (grows with depth squared)",
    )
    bp.add_argument("--pose-error-mm", type=non_negative_float, default=2.0)
    bp.add_argument("--pose-error-deg", type=non_negative_float, default=0.5)
    bp.add_argument("--out", metavar="FILE", help="also write the results (with every trial) here")
    bp.add_argument("--json", action="store_true")
    bp.set_defaults(func=cmd_bench_perception)
