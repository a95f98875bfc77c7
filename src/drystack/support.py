"""The geometric support patch of a pose: where a stone's surface meets the structure below it.

Bullet keeps at most four contact points per body pair, so a support polygon built from the
engine's contact manifold is tiny and noisy (median 0.8-3 cm^2, DESIGN.md "Towers"). The patch
here is measured from geometry instead: the points of the stone's surface (its mesh vertices and
a fixed, seeded set of area-weighted face samples, cached per stone) within ``gap_m`` of the
structure (the other stones' meshes at their poses; the ground plane z = 0, below which every
point counts). :func:`drystack.geometry.support_polygon` then reduces them to 2-D by PCA and
takes the area of their convex hull, as for contact points.

Distances are exact point-to-triangle distances (:func:`trimesh.triangles.closest_point`) to the
triangles whose centroids are nearest the point (a :class:`scipy.spatial.cKDTree` per stone,
cached), and only for points inside the other stone's bounding box grown by ``gap_m``. They are
unsigned, so a stone's point inside a neighbour deeper than ``gap_m`` is not in the patch; the
engine lets bodies interpenetrate by a fraction of a millimetre, and a stone collides as its
hull, which lies outside its mesh.
"""

from __future__ import annotations

import weakref
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from drystack.geometry import Polygon, Pose, exact_matmul, support_polygon
from drystack.stones import Stone

SUPPORT_METHODS = ("contacts", "geometric")
SUPPORT_SURFACES = ("collision", "mesh")
SAMPLE_SEED = 20240508  # fixed: the same stone always gets the same samples
BRUTE_FORCE_FACES = 64  # meshes this small (boxes, wedges) test every triangle


@dataclass(frozen=True)
class SupportConfig:
    """How the support polygon of a pose is measured (Section 3.2.2); the mesh surface's
    asperities: ``docs/walls-greedy.md``, "Settings and what they were measured to do
    (SupportConfig)"."""

    method: str = "contacts"
    """``contacts`` (engine contact points, the paper) or ``geometric`` (:func:`support_patch`)."""
    gap_m: float = 0.001
    """``geometric``: surface points within this of the structure are the patch, m."""
    face_samples: int = 4000
    """Area-weighted surface samples added to a mesh's vertices (cached per stone)."""
    candidate_faces: int = 8
    """Nearest triangles (by centroid) each point is measured against."""
    surface: str = "collision"
    """Geometry measured: ``collision`` (convex parts) or ``mesh`` (the stone's own mesh)."""

    LIMITS = {
        "positive": ("gap_m", "candidate_faces"),
        "non_negative": ("face_samples",),
        "choices": {"method": SUPPORT_METHODS, "surface": SUPPORT_SURFACES},
    }
    """The limits of recorded support settings (:func:`~drystack.records.from_json`)."""

    def __post_init__(self):
        if self.method not in SUPPORT_METHODS:
            raise ValueError(
                f"unknown support method '{self.method}' (choose from {', '.join(SUPPORT_METHODS)})"
            )
        if self.surface not in SUPPORT_SURFACES:
            raise ValueError(
                f"unknown support surface '{self.surface}' "
                f"(choose from {', '.join(SUPPORT_SURFACES)})"
            )
        if not self.gap_m > 0:
            raise ValueError(f"support gap_m must be positive, got {self.gap_m}")
        if self.face_samples < 0 or self.candidate_faces < 1:
            raise ValueError("support face_samples must be >= 0 and candidate_faces >= 1")


@dataclass(frozen=True)
class SupportPatch:
    """A measured support patch.

    ``points`` (n, 3) m: the stone's surface points in the patch, world frame; ``bodies`` the
    structure bodies they are near (the ground as ``ground``'s id); ``polygon`` their PCA hull
    (None when no point is near the structure).
    """

    points: np.ndarray
    bodies: frozenset[int]
    polygon: Polygon | None

    @property
    def area_m2(self) -> float:
        return 0.0 if self.polygon is None else self.polygon.area


# ---------------------------------------------------------------------------------------------
# Per-stone caches (stones are immutable and hashed by identity)

_SAMPLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_DISTANCE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_SURFACE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def surface_samples(mesh: trimesh.Trimesh, count: int, seed: int = SAMPLE_SEED) -> np.ndarray:
    """(v + count, 3) points of a mesh's surface: its vertices, then ``count`` area-weighted
    uniform face samples drawn from ``seed`` (so the same mesh always gets the same points)."""
    if count < 0:
        raise ValueError(f"sample count must be >= 0, got {count}")
    rng = np.random.default_rng(seed)
    tris = np.asarray(mesh.triangles)
    area = np.asarray(mesh.area_faces)
    face = rng.choice(len(tris), size=count, p=area / area.sum())
    u, v = rng.random((2, count))
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = tris[face]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    return np.vstack([np.asarray(mesh.vertices, dtype=float), pts])


def surface_mesh(stone: Stone, surface: str) -> trimesh.Trimesh:
    """The stone's ``mesh`` or its ``collision`` surface (its convex parts' hulls), own frame."""
    if surface == "mesh":
        return stone.mesh
    per = _SURFACE.setdefault(stone, {})
    if surface not in per:
        per[surface] = trimesh.util.concatenate(
            [trimesh.convex.convex_hull(np.asarray(part)) for part in stone.parts]
        )
    return per[surface]


def stone_samples(stone: Stone, count: int, surface: str = "collision") -> np.ndarray:
    """The cached :func:`surface_samples` of the stone's ``surface``, own frame, (n, 3) m."""
    per = _SAMPLES.setdefault(stone, {})
    if (count, surface) not in per:
        per[count, surface] = surface_samples(surface_mesh(stone, surface), count)
        per[count, surface].setflags(write=False)
    return per[count, surface]


class MeshDistance:
    """Signed point-to-surface distances for one closed triangle mesh (its own frame)."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.triangles = np.asarray(mesh.triangles, dtype=float)
        centres = self.triangles.mean(axis=1)
        self.tree = cKDTree(centres)
        # the farthest any point of a triangle lies from its centroid
        self.reach_m = float(np.linalg.norm(self.triangles - centres[:, None], axis=2).max())
        self.radius_m = float(np.linalg.norm(mesh.vertices, axis=1).max())
        self.bounds = np.asarray(mesh.bounds, dtype=float)

    def distance(self, points: np.ndarray, within_m: float, k: int) -> np.ndarray:
        """Unsigned distance, m, of (n, 3) points to the surface; ``inf`` for a point farther
        than ``within_m`` plus a triangle's reach from every triangle centroid.

        Unsigned on purpose: a sign from the closest triangle's normal is wrong wherever the
        closest point is an edge or a vertex of a rough surface (measured: 22 of 8000 points of a
        shale slab called 3-8 mm inside a convex neighbour it rested on)."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        out = np.full(len(pts), np.inf)
        f = len(self.triangles)
        if len(pts) == 0:
            return out
        if f <= BRUTE_FORCE_FACES:
            near = np.arange(len(pts))
            idx = np.broadcast_to(np.arange(f), (len(pts), f))
        else:
            k = min(k, f)
            bound = within_m + self.reach_m
            first, _ = self.tree.query(pts, k=1, distance_upper_bound=bound)
            near = np.flatnonzero(np.isfinite(first))
            if len(near) == 0:
                return out
            _, idx = self.tree.query(pts[near], k=k, distance_upper_bound=bound)
            idx = idx.reshape(len(near), k)
            idx = np.where(idx >= f, idx[:, :1], idx)  # pad missing neighbours with the nearest
        kk = idx.shape[1]
        p = np.repeat(pts[near], kk, axis=0)
        closest = trimesh.triangles.closest_point(self.triangles[idx.reshape(-1)], p)
        out[near] = np.linalg.norm(p - closest, axis=1).reshape(len(near), kk).min(axis=1)
        return out


def mesh_distance(stone: Stone, surface: str = "collision") -> MeshDistance:
    """The cached :class:`MeshDistance` of the stone's ``surface``."""
    per = _DISTANCE.setdefault(stone, {})
    if surface not in per:
        per[surface] = MeshDistance(surface_mesh(stone, surface))
    return per[surface]


# ---------------------------------------------------------------------------------------------


def support_patch(
    stone: Stone,
    pose: Pose,
    structure: Iterable[tuple[int, Stone, Pose]],
    *,
    ground: int | None = None,
    config: SupportConfig = SupportConfig(),
) -> SupportPatch:
    """The geometric support patch of ``stone`` at ``pose`` on ``structure``.

    Args:
        structure: (body id, stone, pose) of each other stone in the scene.
        ground: the ground plane's body id, or None for no ground.
        config: the gap and the sampling.
    Returns:
        The patch: the stone's surface points within ``config.gap_m`` of the structure (or below
        the ground plane), and their polygon.
    """
    local = stone_samples(stone, config.face_samples, config.surface)
    m = pose.matrix()
    pts = exact_matmul(local, m[:3, :3].T) + m[:3, 3]
    inside = np.zeros(len(pts), dtype=bool)
    bodies: set[int] = set()
    gap = config.gap_m
    if ground is not None:
        on = pts[:, 2] <= gap
        if on.any():
            bodies.add(ground)
            inside |= on
    stone_radius = float(np.linalg.norm(local, axis=1).max())
    for body, other, other_pose in structure:
        md = mesh_distance(other, config.surface)
        if np.linalg.norm(pose.p - other_pose.p) > stone_radius + md.radius_m + gap:
            continue
        om = other_pose.matrix()
        q = exact_matmul(pts - om[:3, 3], om[:3, :3])  # into the other stone's frame
        near = np.flatnonzero(np.all((q >= md.bounds[0] - gap) & (q <= md.bounds[1] + gap), axis=1))
        if len(near) == 0:
            continue
        on = md.distance(q[near], gap, config.candidate_faces) <= gap
        if on.any():
            bodies.add(body)
            inside[near[on]] = True
    chosen = pts[inside]
    return SupportPatch(chosen, frozenset(bodies), support_polygon(chosen))


def world_structure(world, body: int | None) -> list[tuple[int, Stone, Pose]]:
    """(body, stone, pose) of every stone in ``world``'s scene except ``body``."""
    return [(b, world.stone_of(b), world.pose(b)) for b in world.placed() if b != body]
