"""COMPAS data: the placed stones as ``compas.datastructures.Mesh`` objects with their poses as
``compas.geometry.Frame`` objects, in one JSON file that ``compas.json_load`` reads back.

Each stone's mesh is in its own frame (origin at the centre of mass, principal axes); its
``frame`` is that frame in the world, so ``mesh.transformed(Transformation.from_frame(frame))``
is the stone where the plan puts it. Mass, friction, inertia, course, role and the build order
are attributes of the mesh (``mesh.attributes``) and fields of the stone's record; ``sequence``
lists the stone ids in build order. Lengths in m, masses in kg.
"""

from __future__ import annotations

from pathlib import Path

from drystack import __version__
from drystack.errors import DrystackError
from drystack.fileio import atomic_write_text, json_ready
from drystack.plan import Plan

COMPAS_FORMAT = "drystack.compas/1"
INSTALL_HINT = "pip install 'drystack[compas]' (the compas package)"


def _compas():
    try:
        import compas
        from compas.datastructures import Mesh
        from compas.geometry import Frame
    except ImportError:
        raise DrystackError(f"--format compas needs COMPAS: {INSTALL_HINT}") from None
    return compas, Mesh, Frame


def compas_data(plan: Plan) -> dict:
    """The plan as a dict of COMPAS objects and plain values (see the module's docstring)."""
    from drystack.exports.build_order import placements

    _, Mesh, Frame = _compas()
    stones = []
    for p in placements(plan):
        s = p.stone
        attributes = json_ready(
            {
                "stone": s.id,
                "order": p.order,
                "course": p.course,
                "role": p.role,
                "mass_kg": float(s.mass_kg),
                "friction": float(s.friction),
                "inertia_kg_m2": [float(v) for v in s.inertia_kg_m2],
            }
        )
        mesh = Mesh.from_vertices_and_faces(s.vertices.tolist(), s.faces.tolist())
        mesh.name = s.id
        mesh.attributes.update(attributes)
        axes = p.pose.rotation.as_matrix()
        frame = Frame(list(p.pose.position), axes[:, 0].tolist(), axes[:, 1].tolist())
        stones.append(attributes | {"frame": frame, "mesh": mesh})
    return {
        "format": COMPAS_FORMAT,
        "drystack": __version__,
        "units": {"length": "m", "mass": "kg"},
        "frame": "z up; each mesh is in its stone's centre-of-mass frame, 'frame' is that frame "
        "in the world",
        "target": json_ready(plan.target),
        "sequence": [s.stone for s in plan.steps],
        "stones": stones,
    }


def export_compas(plan: Plan, path: str | Path) -> Path:
    """Write :func:`compas_data` of ``plan`` to ``path`` (JSON, COMPAS's encoding).

    Raises:
        DrystackError: COMPAS is not installed.
    """
    compas, _, _ = _compas()
    # compact: COMPAS's pretty printing sorts the keys, which reorders every mesh's vertices
    return atomic_write_text(path, compas.json_dumps(compas_data(plan)) + "\n")
