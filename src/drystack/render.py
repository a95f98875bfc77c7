"""Pictures of structures: a PNG of the finished wall or tower and a GIF of its build order.

Matplotlib draws each stone's mesh (decimated for drawing) shaded by a fixed light and coloured
by course, on a grey ground, with metric axes for scale: a 3/4 view and a front elevation.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drystack.fileio import atomic_write_bytes
from drystack.geometry import Pose
from drystack.stones import Stone

# Earthy but distinct course colours (course 1 at the bottom).
COURSE_COLOURS = [
    "#b5651d",
    "#6b8e23",
    "#4682b4",
    "#c0a060",
    "#8b5a8b",
    "#5f9ea0",
    "#cd853f",
    "#708090",
]
LIGHT = np.array([0.4, -0.7, 0.6]) / np.linalg.norm([0.4, -0.7, 0.6])


@dataclass(frozen=True)
class Placed:
    """A stone at a pose, in a course (0-based), for drawing."""

    stone: Stone
    pose: Pose
    course: int = 0


def _drawing_mesh(stone: Stone, faces: int):
    mesh = stone.mesh
    if len(mesh.faces) > faces:
        try:
            mesh = mesh.simplify_quadric_decimation(face_count=faces)
        except Exception:  # decimation is cosmetic; draw the full mesh if it fails
            pass
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def _shade(colour: str, normals: np.ndarray) -> np.ndarray:
    from matplotlib.colors import to_rgb

    base = np.array(to_rgb(colour))
    lum = 0.35 + 0.65 * np.clip(normals @ LIGHT, 0.0, 1.0)
    return np.clip(base[None, :] * lum[:, None], 0, 1)


def _triangles(items: Sequence[Placed], faces: int):
    tris, cols = [], []
    cache: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for it in items:
        if it.stone.id not in cache:
            cache[it.stone.id] = _drawing_mesh(it.stone, faces)
        v, f = cache[it.stone.id]
        w = it.pose.apply(v)
        t = w[f]
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        n /= np.linalg.norm(n, axis=1, keepdims=True) + 1e-15
        tris.append(t)
        cols.append(_shade(COURSE_COLOURS[it.course % len(COURSE_COLOURS)], n))
    if not tris:
        return np.zeros((0, 3, 3)), np.zeros((0, 3))
    return np.concatenate(tris), np.concatenate(cols)


def _bounds(
    items: Sequence[Placed], extra: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    pts = [it.pose.apply(it.stone.vertices) for it in items]
    if extra is not None:
        pts.append(extra)
    if not pts:
        return np.array([-0.1, -0.1, 0.0]), np.array([0.1, 0.1, 0.1])
    p = np.vstack(pts)
    lo, hi = p.min(axis=0), p.max(axis=0)
    lo[2] = 0.0
    return lo, hi


def _draw(ax, items, lo, hi, faces: int, elev: float, azim: float, title: str) -> None:
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    pad = 0.02
    gx = [lo[0] - pad, hi[0] + pad]
    gy = [
        min(lo[1], -0.5 * (hi[0] - lo[0]) * 0.25) - pad,
        max(hi[1], 0.5 * (hi[0] - lo[0]) * 0.25) + pad,
    ]
    top = hi[2] + pad
    # Matplotlib sorts polygons by depth within one collection only: draw the ground first,
    # under the stones, and keep its order fixed.
    ax.computed_zorder = False
    ground = np.array(
        [[[gx[0], gy[0], 0], [gx[1], gy[0], 0], [gx[1], gy[1], 0], [gx[0], gy[1], 0]]]
    )
    ax.add_collection3d(
        Poly3DCollection(ground, facecolors=[(0.82, 0.82, 0.80)], edgecolors="none", zorder=1)
    )
    tris, cols = _triangles(items, faces)
    if len(tris):
        ax.add_collection3d(
            Poly3DCollection(tris, facecolors=cols, edgecolors="none", linewidths=0, zorder=2)
        )
    ax.set_xlim(gx)
    ax.set_ylim(gy)
    ax.set_zlim(0, top)
    ax.set_box_aspect((gx[1] - gx[0], gy[1] - gy[0], top))  # true proportions

    ax.view_init(elev=elev, azim=azim)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.tick_params(labelsize=7)
    ax.set_title(title, fontsize=10)


def render_png(
    items: Sequence[Placed],
    path: str | Path | None = None,
    title: str = "",
    faces_per_stone: int = 1200,
    size_in: tuple[float, float] = (13.0, 6.0),
    dpi: int = 110,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> bytes:
    """Draw the stones (3/4 view and front elevation) and write a PNG to ``path`` if given.

    Returns the PNG bytes.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    lo, hi = bounds if bounds is not None else _bounds(items)
    fig = plt.figure(figsize=size_in, dpi=dpi)
    ax1 = fig.add_subplot(1, 2, 1, projection="3d")
    _draw(ax1, items, lo, hi, faces_per_stone, elev=22, azim=-60, title="3/4 view")
    ax2 = fig.add_subplot(1, 2, 2, projection="3d")
    _draw(ax2, items, lo, hi, faces_per_stone, elev=4, azim=-90, title="front elevation")
    courses = sorted({it.course for it in items})
    if courses:
        handles = [
            Patch(color=COURSE_COLOURS[c % len(COURSE_COLOURS)], label=f"course {c + 1}")
            for c in courses
        ]
        fig.legend(
            handles=handles, loc="lower center", ncol=len(handles), fontsize=9, frameon=False
        )
    if title:
        fig.suptitle(title, fontsize=12)
    fig.subplots_adjust(left=0.0, right=1.0, top=0.9, bottom=0.08, wspace=0.0)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    data = buf.getvalue()
    if path is not None:
        atomic_write_bytes(path, data)
    return data


def render_gif(
    items: Sequence[Placed],
    path: str | Path,
    title: str = "",
    faces_per_stone: int = 300,
    seconds_per_frame: float = 0.6,
) -> Path:
    """A GIF of the build order: one frame per placed stone, the final frame held longer."""
    from PIL import Image

    lo, hi = _bounds(items)
    frames = []
    for k in range(1, len(items) + 1):
        png = render_png(
            items[:k],
            None,
            f"{title} - stone {k} of {len(items)}",
            faces_per_stone,
            (9.0, 4.5),
            80,
            (lo, hi),
        )
        frames.append(Image.open(io.BytesIO(png)).convert("P", palette=Image.Palette.ADAPTIVE))
    if not frames:
        raise ValueError("nothing to draw")
    buf = io.BytesIO()
    durations = [int(1000 * seconds_per_frame)] * (len(frames) - 1) + [2500]
    frames[0].save(
        buf, format="GIF", save_all=True, append_images=frames[1:], duration=durations, loop=0
    )
    atomic_write_bytes(path, buf.getvalue())
    return Path(path)
