"""Features of a feasible pose against the current structure (Section 3.2.2 of the paper).

Definitions the paper leaves open, closed here (DESIGN.md):

- *Support polygon*: with ``support.method = "contacts"``, the contact points gathered over the
  feasible test's last steps (Bullet keeps at most four per body pair, so ten steps are pooled,
  as in the paper); with ``"geometric"``, the stone's surface points within a gap of the
  structure (:mod:`drystack.support`). Either set is reduced to 2-D by PCA; its area is the
  area of their convex hull, its normal ``n`` the direction of least variance (pointing up).
- *Thrust line* ``v``: the unit vector from the support polygon's centroid to the stone's centre
  of mass. ``|n . v|`` is 1 when the weight acts straight through the support.
- *Top surface*: the stone's upward-facing faces (normal within 70 deg of +z) above its centre
  of mass; its normal is their area-weighted mean normal, its slope that normal's angle to +z.
  The normal's horizontal part points downhill.
- *Inward sloping*: the top surface is flat within a tolerance, or slopes down toward the
  structure's interior (see :func:`slopes_inward`).
- *Interlocking*: the number of placed stones the stone touches (the ground not counted).
- *Bed* (beyond the paper): the area a flat stone laid on this one would rest on: over the
  near-level planes of the stone's convex hull (see :func:`bed_area`), the largest area of the
  hull's points within a small gap of the plane. A ridge or a peak whose faces slope more than
  20 deg offers none, however level its faces average out to (the top surface above reads such
  a ridge as flat); on a shallower ridge it is the larger face.
- *Support margin* (beyond the paper): how far the CoM's plumb line lies inside the support
  points' convex hull seen from above (the least distance to its edge; negative outside, None
  with fewer than three points spanning an area): a load put on the stone off its CoM tips it
  once the centre of the weights leaves that hull, so a stone resting on a ridge along the
  wall has area but no margin across it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from drystack.feasible import FeasiblePose
from drystack.geometry import support_polygon
from drystack.stones import Stone
from drystack.support import SupportConfig, support_patch, world_structure

TOP_FACE_MAX_TILT_DEG = 70.0
BED_MAX_TILT_DEG = 20.0
BED_GAP_M = 0.002


@dataclass(frozen=True)
class Features:
    """Per-pose features. Units: m, m^2, rad, J.

    ``top_normal`` (3,) and ``support_normal`` (3,) are unit vectors in the world frame;
    ``left_height_m``/``right_height_m`` are this stone's CoM height minus its left/right
    course neighbour's (None without a neighbour); ``touching`` the placed bodies it touches;
    ``bed_area_m2`` the bed it offers the next course (:func:`bed_area`; None where not asked).
    """

    com: tuple[float, float, float]
    support_area_m2: float
    support_normal: tuple[float, float, float]
    support_centroid: tuple[float, float, float]
    thrust_alignment: float
    top_normal: tuple[float, float, float]
    top_slope_rad: float
    top_height_m: float
    bottom_height_m: float
    interlocking: int
    touches_ground: bool
    kinetic_energy_j: float
    distance_to_previous_m: float | None
    left_height_m: float | None
    right_height_m: float | None
    bed_area_m2: float | None = None
    support_margin_m: float | None = None

    def to_json(self) -> dict:
        d = asdict(self)
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}


def top_surface(stone: Stone, pose) -> tuple[np.ndarray, float]:
    """(normal (3,), slope rad) of the stone's top surface at ``pose``."""
    rot = pose.rotation
    normals = rot.apply(np.array(stone.mesh.face_normals))
    centres = rot.apply(np.array(stone.mesh.triangles_center))
    areas = stone.mesh.area_faces
    up = (normals[:, 2] > np.cos(np.radians(TOP_FACE_MAX_TILT_DEG))) & (centres[:, 2] > 0)
    if not np.any(up):
        return np.array([0.0, 0.0, 1.0]), 0.0
    n = (normals[up] * areas[up, None]).sum(axis=0)
    n /= np.linalg.norm(n)
    return n, float(np.arccos(np.clip(n[2], -1.0, 1.0)))


def bed_area(
    stone: Stone, pose, max_tilt_deg: float = BED_MAX_TILT_DEG, gap_m: float = BED_GAP_M
) -> float:
    """The bed (m^2) the stone offers at ``pose`` to a flat stone laid on it: for each face of
    its convex hull tilted less than ``max_tilt_deg`` from level, the area (in that face's plane)
    of the convex hull of the hull's vertices within ``gap_m`` below the face's plane; the largest.
    0 when no hull face is that level or the points span no area."""
    hull = stone.mesh.convex_hull
    rot = pose.rotation
    v = rot.apply(np.array(hull.vertices))
    n = rot.apply(np.array(hull.face_normals))
    up = np.flatnonzero(n[:, 2] > np.cos(np.radians(max_tilt_deg)))
    if len(up) == 0:
        return 0.0
    origin = v[np.array(hull.faces)[up, 0]]
    # height of every vertex over each level face's plane (<= 0: the hull is convex)
    depth = n[up] @ v.T - np.sum(n[up] * origin, axis=1)[:, None]
    best = 0.0
    for k, row in enumerate(depth):
        near = v[row > -gap_m]  # the face's own vertices at least
        try:
            area = ConvexHull(near[:, :2]).volume / n[up[k], 2]
        except QhullError:  # a degenerate sliver
            continue
        best = max(best, float(area))
    return best


def support_margin(points, com) -> float | None:
    """The support margin (m) of a stone with centre of mass ``com`` resting on ``points``
    (n, 3): the distance from the CoM's plumb line to the edge of the points' convex hull seen
    from above, positive inside, negative outside; None when the points span no area."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)[:, :2]
    if len(pts) < 3:
        return None
    try:
        hull = ConvexHull(pts)
    except QhullError:  # collinear or coincident points
        return None
    # rows [nx, ny, c] with unit n and n . p + c <= 0 inside: -(n . p + c) is the distance in
    return float(
        -(hull.equations[:, :2] @ np.asarray(com, dtype=float)[:2] + hull.equations[:, 2]).max()
    )


def slopes_inward(
    top_normal,
    slope_rad: float,
    inward,
    flat_tolerance_rad: float,
    max_slope_rad: float = np.pi / 2,
) -> bool:
    """Whether a top surface is flat (slope within the tolerance) or its downhill direction (the
    normal's horizontal part) points within 90 deg of the ``inward`` direction (2,), and it is no
    steeper than ``max_slope_rad`` (a mason's inward slope is gentle: a steep one only moves the
    problem to the next course, whose stones slide on it).

    ``inward`` of zero length means no side is outward: only a flat top passes.
    """
    if slope_rad <= flat_tolerance_rad:
        return True
    if slope_rad > max_slope_rad:
        return False

    d = np.asarray(inward, dtype=float)
    if np.linalg.norm(d) < 1e-12:
        return False
    return bool(np.asarray(top_normal)[:2] @ d > 0.0)


def pose_features(
    stone: Stone,
    fp: FeasiblePose,
    *,
    ground: int | None,
    placed_com: dict[int, np.ndarray] | None = None,
    previous_com: np.ndarray | None = None,
    left_com: np.ndarray | None = None,
    right_com: np.ndarray | None = None,
    support: SupportConfig = SupportConfig(),
    world=None,
    bed: bool = False,
) -> Features:
    """The features of a feasible pose.

    Args:
        ground: the ground's body id (its contacts count for the support, not for interlocking).
        placed_com: CoM positions of the placed stones, by body (for interlocking).
        previous_com, left_com, right_com: CoMs of the previously placed stone and of the
            course neighbours, when there are any.
        support: how the support polygon is measured (contact points or geometry).
        world: the :class:`~drystack.physics.World` whose placed stones are the structure;
            needed for ``support.method == "geometric"``.
        bed: also measure the bed the pose offers (:func:`bed_area`, a few ms a pose).
    """
    com = fp.pose.p
    if support.method == "geometric":
        if world is None:
            raise ValueError("geometric support features need the world (pass world=)")
        structure = world_structure(world, world.body_of(stone.id))
        patch = support_patch(stone, fp.pose, structure, ground=ground, config=support)
        poly, pts = patch.polygon, patch.points
    else:
        pts = np.array([c.point for c in fp.contacts]) if fp.contacts else np.zeros((0, 3))
        poly = support_polygon(pts)
    if poly is None:
        area, normal, centroid = 0.0, np.array([0.0, 0.0, 1.0]), com.copy()
    else:
        area, centroid = poly.area, poly.centroid
        normal = poly.normal
        if (
            poly.area == 0.0 and fp.contacts and support.method == "contacts"
        ):  # too few points for a plane: use the contact normals
            normal = np.mean([c.normal for c in fp.contacts], axis=0)
            normal = normal / (np.linalg.norm(normal) + 1e-15)
    v = com - centroid
    v = v / np.linalg.norm(v) if np.linalg.norm(v) > 1e-12 else np.array([0.0, 0.0, 1.0])
    top_n, slope = top_surface(stone, fp.pose)
    world_vertices = fp.pose.apply(np.vstack(stone.parts))
    others = {b for b in fp.touching if b != ground}
    if placed_com is not None:
        others &= set(placed_com)
    return Features(
        com=tuple(float(x) for x in com),
        support_area_m2=float(area),
        support_normal=tuple(float(x) for x in normal),
        support_centroid=tuple(float(x) for x in centroid),
        thrust_alignment=float(abs(normal @ v)),
        top_normal=tuple(float(x) for x in top_n),
        top_slope_rad=slope,
        top_height_m=float(world_vertices[:, 2].max()),
        bottom_height_m=float(world_vertices[:, 2].min()),
        interlocking=len(others),
        touches_ground=ground is not None and ground in fp.touching,
        kinetic_energy_j=float(fp.kinetic_energy_j),
        distance_to_previous_m=None
        if previous_com is None
        else float(np.linalg.norm(com - previous_com)),
        left_height_m=None if left_com is None else float(com[2] - left_com[2]),
        right_height_m=None if right_com is None else float(com[2] - right_com[2]),
        bed_area_m2=bed_area(stone, fp.pose) if bed else None,
        support_margin_m=support_margin(pts, com),
    )
