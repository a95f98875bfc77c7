"""Export of structures as 3-D files: ``.glb`` (glTF binary), viewable in any glTF viewer."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import trimesh

from drystack.fileio import atomic_write_bytes
from drystack.render import COURSE_COLOURS, Placed


def export_glb(items: Sequence[Placed], path: str | Path, ground_margin_m: float = 0.05) -> Path:
    """Write the assembled structure (each stone a named node coloured by course, on a thin
    ground slab) as glTF binary. Units: metres, z up in the data (glTF viewers show y up; the
    scene is rotated so that the structure stands upright in them)."""
    from matplotlib.colors import to_rgba

    scene = trimesh.Scene()
    pts = []
    for k, it in enumerate(items):
        mesh = trimesh.Trimesh(it.pose.apply(it.stone.vertices), it.stone.faces, process=False)
        rgba = (np.array(to_rgba(COURSE_COLOURS[it.course % len(COURSE_COLOURS)])) * 255).astype(
            np.uint8
        )
        mesh.visual = trimesh.visual.ColorVisuals(
            mesh, face_colors=np.tile(rgba, (len(mesh.faces), 1))
        )
        scene.add_geometry(mesh, node_name=f"{k:02d}_{it.stone.id}", geom_name=it.stone.id)
        pts.append(mesh.vertices)
    if pts:
        p = np.vstack(pts)
        lo, hi = p.min(axis=0) - ground_margin_m, p.max(axis=0) + ground_margin_m
        slab = trimesh.creation.box([hi[0] - lo[0], hi[1] - lo[1], 0.004])
        slab.apply_translation([0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), -0.002])
        slab.visual = trimesh.visual.ColorVisuals(
            slab, face_colors=np.tile([200, 200, 196, 255], (len(slab.faces), 1))
        )
        scene.add_geometry(slab, node_name="ground", geom_name="ground")
    # glTF is y-up: turn z-up data so viewers show the structure standing.
    scene.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    data = scene.export(file_type="glb")
    atomic_write_bytes(path, data)
    return Path(path)
