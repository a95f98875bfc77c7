"""Poses, rigid transforms and the planar geometry the features need.

Conventions: SI units, z up, quaternions stored as ``quat_xyzw`` (PyBullet's and ROS's order);
SciPy's :class:`~scipy.spatial.transform.Rotation` does the rotation maths, but for
:func:`rotation_angle`, which the candidate loop asks for at every check, in plain floats.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError
from scipy.spatial.transform import Rotation

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def _canonical_quat(q: np.ndarray) -> np.ndarray:
    """Unit quaternion with w >= 0 (q and -q are the same rotation)."""
    q = np.asarray(q, dtype=float)
    q = q / math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])  # not BLAS's dot
    return -q if q[3] < 0 else q


def exact_matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` for a small inner dimension (3 or so), the same bits on every CPU.

    NumPy hands ``@`` to OpenBLAS, whose kernel (and so whether it fuses multiply and add, and
    in which order it sums) depends on the processor: the same stone then differs in its last
    bits from one machine to the next, and so does its content hash, which the resumable
    benchmarks check. Here each term is one multiply and one add, in the order of ``k``.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if b.ndim != 2 or a.shape[-1] != b.shape[0]:
        raise ValueError(f"exact_matmul: shapes {a.shape} and {b.shape} do not multiply")
    out = a[..., 0:1] * b[0]
    for k in range(1, a.shape[-1]):
        out += a[..., k : k + 1] * b[k]
    return out


def symmetric_eigh3(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(eigenvalues ascending, eigenvectors as columns) of a symmetric 3x3 matrix, the same bits
    on every CPU (cyclic Jacobi rotations in plain floats: only +, -, *, / and sqrt, which IEEE
    rounds exactly; LAPACK's ``eigh`` differs in the last bits with the BLAS kernel)."""
    a = [[float(matrix[i][j]) for j in range(3)] for i in range(3)]
    v = [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]
    for _ in range(64):
        off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2]
        diag = a[0][0] * a[0][0] + a[1][1] * a[1][1] + a[2][2] * a[2][2]
        if off == 0.0 or off <= 1e-36 * diag:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            if a[p][q] == 0.0:
                continue
            theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q])
            t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
            t = t if theta >= 0 else -t
            c = 1.0 / math.sqrt(t * t + 1.0)
            s = t * c
            for k in range(3):  # a <- a J (columns p, q)
                akp, akq = a[k][p], a[k][q]
                a[k][p], a[k][q] = c * akp - s * akq, s * akp + c * akq
            for k in range(3):  # a <- J^T a (rows p, q)
                apk, aqk = a[p][k], a[q][k]
                a[p][k], a[q][k] = c * apk - s * aqk, s * apk + c * aqk
            for k in range(3):
                vkp, vkq = v[k][p], v[k][q]
                v[k][p], v[k][q] = c * vkp - s * vkq, s * vkp + c * vkq
            a[p][q] = a[q][p] = 0.0  # what the rotation was for; rounding would leave a trace
    order = sorted(range(3), key=lambda i: a[i][i])
    values = np.array([a[i][i] for i in order])
    vectors = np.array([[v[k][i] for i in order] for k in range(3)])
    return values, vectors


@dataclass(frozen=True)
class Pose:
    """A rigid pose: ``position`` (3,) in m and orientation ``quat_xyzw`` (4,), unit, w >= 0."""

    position: Vec3 = (0.0, 0.0, 0.0)
    quat_xyzw: Quat = (0.0, 0.0, 0.0, 1.0)

    @staticmethod
    def from_arrays(position, quat_xyzw) -> Pose:
        p = np.asarray(position, dtype=float).reshape(3)
        q = _canonical_quat(np.asarray(quat_xyzw, dtype=float).reshape(4))
        return Pose(tuple(float(v) for v in p), tuple(float(v) for v in q))

    @staticmethod
    def from_matrix(m: np.ndarray) -> Pose:
        """From a (4, 4) homogeneous transform."""
        m = np.asarray(m, dtype=float)
        return Pose.from_arrays(m[:3, 3], Rotation.from_matrix(m[:3, :3]).as_quat())

    @staticmethod
    def from_rotation(position, rotation: Rotation) -> Pose:
        return Pose.from_arrays(position, rotation.as_quat())

    @property
    def rotation(self) -> Rotation:
        return Rotation.from_quat(self.quat_xyzw)

    @property
    def p(self) -> np.ndarray:
        """Position as a (3,) array."""
        return np.array(self.position)

    def matrix(self) -> np.ndarray:
        """The (4, 4) homogeneous transform."""
        m = np.eye(4)
        m[:3, :3] = self.rotation.as_matrix()
        m[:3, 3] = self.position
        return m

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Map (n, 3) points from this pose's local frame to the parent frame."""
        return self.rotation.apply(np.asarray(points, dtype=float)) + self.p

    def multiply(self, other: Pose) -> Pose:
        """``self * other``: ``other`` expressed in the frame this pose maps from."""
        return Pose.from_arrays(
            self.apply(other.p[None])[0], (self.rotation * other.rotation).as_quat()
        )

    def inverse(self) -> Pose:
        inv = self.rotation.inv()
        return Pose.from_arrays(-inv.apply(self.p), inv.as_quat())

    def to_json(self) -> dict:
        return {"position": list(self.position), "quat_xyzw": list(self.quat_xyzw)}

    @staticmethod
    def from_json(d: dict) -> Pose:
        return Pose.from_arrays(d["position"], d["quat_xyzw"])


def translation_distance(a: Pose, b: Pose) -> float:
    """Distance between the positions of two poses, m."""
    return math.dist(a.position, b.position)


def rotation_angle(a: Pose, b: Pose) -> float:
    """Angle of the rotation between two orientations, rad, in [0, pi].

    The relative rotation conj(a) * b in plain floats, as SciPy's ``magnitude`` reads it
    (2 atan2(|xyz|, |w|)): the planner asks this of every settling candidate, and two
    :class:`~scipy.spatial.transform.Rotation` objects cost some 20 times as much."""
    ax, ay, az, aw = a.quat_xyzw
    bx, by, bz, bw = b.quat_xyzw
    w = aw * bw + ax * bx + ay * by + az * bz
    x = aw * bx - ax * bw - ay * bz + az * by
    y = aw * by - ay * bw - az * bx + ax * bz
    z = aw * bz - az * bw - ax * by + ay * bx
    return 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), abs(w))


@dataclass(frozen=True)
class Polygon:
    """A planar point set's convex hull, found by PCA.

    ``centroid`` (3,) m, ``normal`` (3,) unit (the direction of least variance, oriented +z where it
    has a z component), ``area`` m^2 of the 2-D hull, ``hull`` (k, 3) hull vertices in 3-D.
    """

    centroid: np.ndarray
    normal: np.ndarray
    area: float
    hull: np.ndarray


def support_polygon(points: np.ndarray) -> Polygon | None:
    """The support polygon of contact points (Section 3.2.2): PCA to 2-D, then the convex hull.

    Args:
        points: (n, 3) contact points in m.
    Returns:
        The polygon, or None when there are no points. Fewer than three distinct points, or points
        on a line, give a polygon of zero area (its normal is then the best one available: +z for a
        point, the vertical-most normal of a line).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(pts) == 0:
        return None
    centroid = pts.mean(axis=0)
    centred = pts - centroid
    if len(pts) < 3:
        normal = np.array([0.0, 0.0, 1.0])
        if len(pts) == 2:
            d = centred[1] - centred[0]
            d = d / (np.linalg.norm(d) + 1e-15)
            normal = normal - d * (normal @ d)
            normal = normal / (np.linalg.norm(normal) + 1e-15)
        return Polygon(centroid, normal, 0.0, pts.copy())
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    normal = vt[2]
    if normal[2] < 0:
        normal = -normal
    if s[1] < 1e-9:  # collinear
        return Polygon(centroid, normal, 0.0, pts.copy())
    uv = centred @ vt[:2].T
    try:
        hull = ConvexHull(uv)
    except QhullError:
        return Polygon(centroid, normal, 0.0, pts.copy())
    # In 2-D, ConvexHull.volume is the area.
    return Polygon(centroid, normal, float(hull.volume), pts[hull.vertices])


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares plane through (n, 3) points: (centroid, unit normal with normal[2] >= 0)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    c = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - c, full_matrices=False)
    n = vt[2]
    return c, (-n if n[2] < 0 else n)


def slope_of_normal(normal: np.ndarray) -> float:
    """Angle between a surface normal and +z, rad."""
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    return float(np.arccos(np.clip(n[2], -1.0, 1.0)))


def random_rotations(rng: np.random.Generator, n: int) -> Rotation:
    """``n`` rotations uniform on SO(3), drawn from ``rng`` (Shoemake's method, so seeded)."""
    u1, u2, u3 = rng.random((3, n))
    a, b = np.sqrt(1.0 - u1), np.sqrt(u1)
    q = np.stack(
        [
            a * np.sin(2 * np.pi * u2),
            a * np.cos(2 * np.pi * u2),
            b * np.sin(2 * np.pi * u3),
            b * np.cos(2 * np.pi * u3),
        ],
        axis=1,
    )
    return Rotation.from_quat(q)


def _icosphere_directions(subdivisions: int) -> np.ndarray:
    import trimesh

    return np.asarray(trimesh.creation.icosphere(subdivisions=subdivisions).vertices)


def reduce_hull(points: np.ndarray, tolerance_m: float = 0.0005, batch: int = 8) -> np.ndarray:
    """A subset of ``points`` whose convex hull stays within ``tolerance_m`` of theirs.

    Contact work in the physics engine grows with the number of hull vertices (a 576-vertex hull
    stepped ~3x slower than a 100-vertex one here), while rough scans and generated stones have
    hundreds. Starts from the support points of 162 directions, then adds the points farthest
    outside, ``batch`` at a time, until none is more than ``tolerance_m`` outside.

    Args:
        points: (n, 3) points, m.
    Returns:
        (k, 3) the hull vertices of the kept subset.
    """
    pts = np.asarray(points, dtype=float)
    hull = ConvexHull(pts)
    pts = pts[hull.vertices]
    dirs = _icosphere_directions(2)
    keep = np.zeros(len(pts), dtype=bool)
    keep[np.argmax(exact_matmul(pts, dirs.T), axis=0)] = True
    while True:
        sub = ConvexHull(pts[keep])
        outside = (exact_matmul(pts, sub.equations[:, :3].T) + sub.equations[:, 3]).max(axis=1)
        outside[keep] = -np.inf
        worst = np.argsort(outside, kind="stable")[::-1][:batch]
        worst = worst[outside[worst] > tolerance_m]
        if len(worst) == 0:
            return pts[keep][sub.vertices]
        keep[worst] = True
