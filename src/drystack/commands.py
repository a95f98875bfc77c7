"""What the commands share, wherever they live: the stone-source options and the stones they
name, the engine-rate options, ``--out``'s folder, ``--workers``' candidate pool and a plan's
written outputs (plan.json, picture, 3-D file).

Used by :mod:`drystack.cli` and by the commands that live with their subsystem
(``drystack.bench.commands``, ``drystack.perception.commands``, ...), so that no subsystem
imports the CLI. Light to import: what a command needs is imported inside the function.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from drystack.argtypes import positive_float
from drystack.console import progress_bar
from drystack.errors import DrystackError

# ---------------------------------------------------------------------------------------------
# The stones: --stones DIR [--scale S] or --generate KIND:N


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


# ---------------------------------------------------------------------------------------------
# The engine: --physics-hz, --friction-anchor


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


def candidate_pool(workers: int):
    """A :class:`~drystack.parallel.CandidatePool` of ``workers`` processes, or none for 1."""
    from contextlib import nullcontext

    from drystack.parallel import CandidatePool

    return CandidatePool(workers) if workers > 1 else nullcontext()


# ---------------------------------------------------------------------------------------------
# The outputs: --out DIR, plan.json and pictures


def out_folder(value: str) -> Path:
    """``--out``'s folder (made later, where the command writes); a one-line error where a file
    stands at that path."""
    out = Path(value)
    if out.exists() and not out.is_dir():
        raise DrystackError(f"--out {out}: is a file, not a folder")
    return out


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
