"""A seeded stone generator: shale slabs like the paper's, rounded cobbles, angular blocks.

``shale`` follows Section 4.1 of the paper (23 shale stones: bounding boxes 0.0791 +- 0.0144 x
0.0585 +- 0.0086 x 0.04 +- 0.0088 m, mass 193 +- 90 g) and what a calibration here found makes
slabs behave like scanned ones (DESIGN.md): an irregular 7-12-sided outline, two non-parallel
bedding faces, bevelled edges, a few fracture cuts and ~0.7 mm surface roughness.

Stone ``i`` of seed ``s`` depends only on (s, i), so a larger set extends a smaller one, and
the same seed gives the same files, byte for byte.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import ConvexHull, HalfspaceIntersection

from drystack import __version__
from drystack.errors import DrystackError
from drystack.fileio import atomic_write_json, atomic_write_text
from drystack.geometry import exact_matmul
from drystack.stones import MANIFEST_FORMAT, MANIFEST_NAME, SHALE_DENSITY_KG_M3, obj_text

# The paper's stone statistics (Section 4.1): mean and standard deviation.
PAPER_EXTENTS_M = ((0.0791, 0.0144), (0.0585, 0.0086), (0.0400, 0.0088))
PAPER_MASS_KG = (0.193, 0.090)


@dataclass(frozen=True)
class Roughness:
    """Surface roughness: RMS displacement along the normal (m) and wavelengths (m)."""

    rms_m: float = 0.0007
    wavelength_min_m: float = 0.004
    wavelength_max_m: float = 0.02
    waves: int = 16
    resolution_m: float = 0.004


def _clipped_normal(
    rng: np.random.Generator, mean: float, sd: float, lo: float, hi: float
) -> float:
    return float(np.clip(rng.normal(mean, sd), lo, hi))


def _polytope(halfspaces: np.ndarray, interior: np.ndarray) -> trimesh.Trimesh:
    """Convex polytope {x : A x + b <= 0} as a triangle mesh; rows of ``halfspaces`` are [A | b]."""
    hs = HalfspaceIntersection(halfspaces, interior)
    return trimesh.convex.convex_hull(hs.intersections)


def _plane_rows(normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Rows [n | -d] for the half-spaces n . x <= d."""
    return np.hstack([normals, -offsets[:, None]])


def _bevel_cuts(
    rng, vertices: np.ndarray, normals: np.ndarray, depth_m: tuple[float, float]
) -> np.ndarray:
    """Half-spaces that shave ``depth_m`` off the polytope's support in each direction."""
    support = exact_matmul(vertices, normals.T).max(axis=0)
    depth = rng.uniform(*depth_m, size=len(normals))
    return _plane_rows(normals, support - depth)


def _unit_rows(x: np.ndarray) -> np.ndarray:
    """Each row scaled to unit length, in elementwise operations only (``np.linalg.norm`` of a
    vector is a BLAS dot, whose rounding varies with the processor)."""
    x = np.asarray(x, dtype=float)
    squares = x[:, 0] * x[:, 0]
    for k in range(1, x.shape[1]):
        squares = squares + x[:, k] * x[:, k]
    return x / np.sqrt(squares)[:, None]


def _vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit vertex normals, the sum of the adjacent faces' area-weighted normals (trimesh's
    weighs by corner angles through NumPy's arccos, whose rounding varies with the processor)."""
    tri = np.asarray(vertices, dtype=float)[np.asarray(faces)]
    face = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # twice the area, outward
    out = np.zeros((len(vertices), 3))
    for corner in range(3):
        np.add.at(out, faces[:, corner], face)
    return _unit_rows(out)


def _roughen(mesh: trimesh.Trimesh, rng: np.random.Generator, r: Roughness) -> trimesh.Trimesh:
    """Subdivide to ``r.resolution_m`` and displace vertices along their normals by a smooth
    random field (a sum of plane waves) scaled to ``r.rms_m``."""
    v, f = trimesh.remesh.subdivide_to_size(
        mesh.vertices, mesh.faces, max_edge=r.resolution_m, max_iter=12
    )
    m = trimesh.Trimesh(v, f, process=True)
    k_dir = _unit_rows(rng.normal(size=(r.waves, 3)))
    # math's exp and log: NumPy's own vary with the processor's SIMD (AVX-512 or not)
    logs = rng.uniform(math.log(r.wavelength_min_m), math.log(r.wavelength_max_m), r.waves)
    wavelength = np.array([math.exp(x) for x in logs])
    k = k_dir * (2 * np.pi / wavelength)[:, None]
    phase = rng.uniform(0, 2 * np.pi, r.waves)
    amp = wavelength / wavelength.sum()  # longer waves carry more of the relief
    field = (np.sin(exact_matmul(m.vertices, k.T) + phase) * amp).sum(axis=1)
    field *= r.rms_m / (field.std() + 1e-12)
    normals = _vertex_normals(m.vertices, m.faces)
    out = trimesh.Trimesh(m.vertices + normals * field[:, None], m.faces, process=True)
    trimesh.repair.fix_normals(out)
    return out


def shale(rng: np.random.Generator, roughness: Roughness | None = Roughness()) -> trimesh.Trimesh:
    """A flat-bedded shale slab, in metres, centred near the origin."""
    length = _clipped_normal(rng, 0.0860, 0.0170, 0.050, 0.130)
    width = _clipped_normal(rng, 0.0630, 0.0095, 0.038, min(length, 0.090))
    thick = _clipped_normal(rng, 0.0395, 0.0095, 0.022, min(width, 0.065))
    # Outline: 7-12 vertices on a jittered ellipse, convex.
    n = int(rng.integers(7, 13))
    ang = (np.arange(n) + rng.uniform(-0.3, 0.3, n)) * 2 * np.pi / n + rng.uniform(0, 2 * np.pi)
    rad = rng.uniform(0.68, 1.0, n)
    outline = np.stack([0.5 * length * rad * np.cos(ang), 0.5 * width * rad * np.sin(ang)], axis=1)
    hull2 = ConvexHull(outline)
    eq = hull2.equations  # rows [nx, ny, c] with n . p + c <= 0 inside
    side = np.hstack([eq[:, :2], np.zeros((len(eq), 1)), eq[:, 2:]])
    # Two non-parallel bedding faces, a wedge angle of |N(0, 9 deg)| (at most 20 deg) apart.
    u = rng.normal(size=2)
    u = _unit_rows(u[None, :])[0]
    proj = exact_matmul(outline, u[:, None])[:, 0]
    wedge = min(abs(rng.normal(0.0, np.radians(9.0))), np.radians(20.0))
    t_min = max(thick - np.tan(wedge) * (proj.max() - proj.min()), 0.4 * thick)
    g = u * (thick - t_min) / (proj.max() - proj.min())
    tilt = rng.normal(scale=0.06, size=2)  # the bottom face's own gentle tilt
    z_bottom0 = -0.5 * thick
    z_top0 = z_bottom0 + thick - exact_matmul(outline, g[:, None]).max()
    # bottom: z >= z_b0 + tilt . p   <=>  tilt . p - z + z_b0 <= 0
    bottom = np.array([[tilt[0], tilt[1], -1.0, z_bottom0]])
    top_grad = tilt + g
    top = np.array([[-top_grad[0], -top_grad[1], 1.0, -z_top0]])
    rows = np.vstack([side, bottom, top])
    interior = np.array([0.0, 0.0, z_bottom0 + 0.25 * t_min])
    slab = _polytope(rows, interior)
    # Bevels along the bedding edges and a few fracture cuts.
    ne = _unit_rows(eq[:, :2])
    keep = rng.random(len(ne)) < 0.75
    normals = []
    for up in (1.0, -1.0):
        k = rng.uniform(0.5, 1.4, len(ne))
        nrm = np.hstack([ne, (up * k)[:, None]])
        normals.append(nrm[keep])
    fract = rng.normal(size=(int(rng.integers(2, 5)), 3))
    normals.append(fract)
    normals = np.vstack(normals)
    normals = _unit_rows(normals)
    cuts = _bevel_cuts(rng, slab.vertices, normals, (0.002, 0.010))
    interior = slab.vertices.mean(axis=0)
    slab = _polytope(np.vstack([rows, cuts]), interior)
    return _roughen(slab, rng, roughness) if roughness is not None else slab


def cobble(
    rng: np.random.Generator, roughness: Roughness = Roughness(rms_m=0.0004)
) -> trimesh.Trimesh:
    """A rounded river cobble: a lumpy ellipsoid, in metres."""
    a = _clipped_normal(rng, 0.075, 0.012, 0.045, 0.11)
    b = a * rng.uniform(0.65, 0.9)
    c = b * rng.uniform(0.5, 0.8)
    sphere = trimesh.creation.icosphere(subdivisions=3)
    v = sphere.vertices.copy()
    k = rng.normal(size=(6, 3)) * 1.5
    phase = rng.uniform(0, 2 * np.pi, 6)
    lump = 1.0 + 0.04 * np.sin(exact_matmul(v, k.T) + phase).sum(axis=1) / np.sqrt(6)
    v = v * lump[:, None] * (0.5 * np.array([a, b, c]))
    return _roughen(trimesh.Trimesh(v, sphere.faces, process=True).convex_hull, rng, roughness)


def block(
    rng: np.random.Generator, roughness: Roughness = Roughness(rms_m=0.0003)
) -> trimesh.Trimesh:
    """An angular quarried block: a box with chipped corners and edges, in metres."""
    dims = np.array(
        [
            _clipped_normal(rng, 0.08, 0.012, 0.05, 0.11),
            _clipped_normal(rng, 0.055, 0.008, 0.035, 0.075),
            _clipped_normal(rng, 0.035, 0.006, 0.02, 0.05),
        ]
    )
    box_rows = _plane_rows(np.vstack([np.eye(3), -np.eye(3)]), np.concatenate([dims, dims]) / 2)
    corners = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T.astype(float)
    chosen = corners[rng.random(8) < 0.6] + rng.normal(scale=0.25, size=(1, 3))
    if len(chosen) == 0:
        chosen = corners[:1]
    normals = _unit_rows(chosen)
    verts = np.asarray(_polytope(box_rows, np.zeros(3)).vertices)
    cuts = _bevel_cuts(rng, verts, normals, (0.002, 0.008))
    return _roughen(_polytope(np.vstack([box_rows, cuts]), np.zeros(3)), rng, roughness)


KINDS: dict[str, Callable[[np.random.Generator], trimesh.Trimesh]] = {
    "shale": shale,
    "cobble": cobble,
    "block": block,
}


def generate_mesh(kind: str, seed: int, index: int) -> trimesh.Trimesh:
    """Stone ``index`` of kind ``kind`` for ``seed``, in metres."""
    if kind not in KINDS:
        raise DrystackError(f"unknown stone kind '{kind}' (choose from {', '.join(KINDS)})")
    rng = np.random.default_rng([int(seed), int(index), sum(map(ord, kind))])
    return KINDS[kind](rng)


def write_stone_set(
    out: str | Path,
    kind: str,
    count: int,
    seed: int,
    *,
    friction: float = 0.7,
    density_kg_m3: float = SHALE_DENSITY_KG_M3,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write ``count`` generated meshes and a ``stones.json`` manifest into ``out``."""
    if count < 1:
        raise DrystackError(f"--count must be at least 1, got {count}")
    if kind not in KINDS:
        raise DrystackError(f"unknown stone kind '{kind}' (choose from {', '.join(KINDS)})")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    for i in range(count):
        sid = f"{kind}-{i:03d}"
        mesh = generate_mesh(kind, seed, i)
        atomic_write_text(
            out / f"{sid}.obj",
            obj_text(mesh.vertices, mesh.faces, f"drystack {__version__} generated stone"),
        )
        entries.append(
            {"id": sid, "mesh": f"{sid}.obj", "density": density_kg_m3, "friction": friction}
        )
        if progress is not None:
            progress(i + 1, count)
    manifest = {
        "format": MANIFEST_FORMAT,
        "generator": {"kind": kind, "count": count, "seed": seed, "drystack": __version__},
        "stones": entries,
    }
    atomic_write_json(out / MANIFEST_NAME, manifest)
    return out
