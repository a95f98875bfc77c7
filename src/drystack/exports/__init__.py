"""Plans written for other tools: COMPAS data, URDF and SDF worlds, a robot's pick-and-place
sequence (and the glTF file of :mod:`drystack.export`).

One module per format; :func:`export_plan` picks by name. Each writes only what its consumer
reads, in SI units, quaternions ``xyzw``, files written atomically.
"""

from __future__ import annotations

from pathlib import Path

from drystack.errors import DrystackError
from drystack.exports.build_order import Placement, placements
from drystack.plan import Plan

__all__ = ["FORMATS", "Placement", "export_plan", "placements"]


FORMATS = {
    "compas": "COMPAS data (JSON): each stone a compas Mesh in its frame, the pose a Frame",
    "urdf": "a folder: one URDF per stone, meshes, ground.urdf and world.json (the poses)",
    "sdf": "a folder: world.sdf (a world of the placed stones on the ground) and its meshes",
    "sequence": "the robot's program (JSON): pick, grasp, approach, place, retreat per step",
    "glb": "glTF binary of the structure, coloured by course",
}
"""The formats of ``drystack export``, each with what it writes."""


def export_plan(plan: Plan, plan_path: str | Path, fmt: str, out: str | Path) -> Path:
    """Write ``plan`` (read from ``plan_path``) in format ``fmt`` to ``out``; returns what was
    written (a file, or the folder of a URDF or SDF world).

    Raises:
        DrystackError: an unknown format, a plan without steps, or an optional package that
            the format needs is not installed.
    """
    if fmt not in FORMATS:
        raise DrystackError(f"unknown export format '{fmt}' (choose from {', '.join(FORMATS)})")
    if not plan.steps:
        raise DrystackError(f"{plan_path}: the plan has no steps (nothing to export)")
    out = Path(out)
    if fmt == "compas":
        from drystack.exports.compas_data import export_compas

        return export_compas(plan, out)
    if fmt in ("urdf", "sdf"):
        from drystack.exports.worlds import export_sdf, export_urdf

        if out.exists() and not out.is_dir():
            raise DrystackError(f"--out {out}: is a file; a {fmt} world is written to a folder")
        return (export_urdf if fmt == "urdf" else export_sdf)(plan, out)
    if fmt == "sequence":
        from drystack.exports.sequence import export_sequence

        return export_sequence(plan, plan_path, out)
    from drystack.export import export_glb
    from drystack.render import Placed

    return export_glb([Placed(p.stone, p.pose, p.course) for p in placements(plan)], out)
