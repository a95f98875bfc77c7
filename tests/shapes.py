"""Hand-made test shapes with known answers."""

from __future__ import annotations

import numpy as np
import trimesh


def extruded(
    outline: list[tuple[float, float]], triangles: list[tuple[int, int, int]], height: float
) -> trimesh.Trimesh:
    """A prism: a triangulated 2-D outline extruded along z."""
    return trimesh.creation.extrude_triangulation(
        np.array(outline, float), np.array(triangles), height
    )


def u_block(width=0.10, height=0.06, wall=0.02, depth=0.06) -> trimesh.Trimesh:
    """A U channel lying open side up: the outline in the xz plane, extruded along y."""
    w, h, t = width, height, wall
    outline = [(0, 0), (w, 0), (w, h), (w - t, h), (w - t, t), (t, t), (t, h), (0, h)]
    tris = [(0, 1, 4), (0, 4, 5), (1, 2, 3), (1, 3, 4), (0, 5, 6), (0, 6, 7)]
    m = extruded(outline, tris, depth)
    # outline x, y -> world x, z; extrusion z -> world y
    m.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    return m


def l_block(size=0.10, arm=0.04, thickness=0.04) -> trimesh.Trimesh:
    s, a = size, arm
    outline = [(0, 0), (s, 0), (s, a), (a, a), (a, s), (0, s)]
    tris = [(0, 1, 2), (0, 2, 3), (0, 3, 4), (0, 4, 5)]
    return extruded(outline, tris, thickness)
