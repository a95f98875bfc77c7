"""The pose-detection pipeline of Section 3.3: a stone's pose from RGB-D views and its mesh.

1. Per view: remove the table plane (RANSAC) and keep the stone's cluster (DBSCAN).
2. Merge the views through their camera poses and refine the merge with ICP; a correction larger
   than the camera-pose error allows is rejected (the view is left out). The corrections are
   then re-centred on their mean, so the merged cloud sits where the views agree on average
   rather than where the first view happened to be.
3. Register the pre-scanned mesh to the merged cloud: FPFH features + RANSAC, then ICP.
4. Flip guard: near-symmetric stones match almost as well turned 180 degrees about a principal
   axis (DESIGN.md), so the three principal-axis half turns of the match (and, for a stone of
   near-square section, the quarter turns about its long axis) are refined by ICP too, and all
   are rescored by a tight fitness.

The registration runs scene -> model, so its fitness is the share of *observed* points that lie
on the mesh (near 1 for a right match, whatever the unseen share of the stone).

Open3D is imported inside the functions. DESIGN.md found its RANSAC not repeatable across
threads even when seeded, so the pipeline seeds every random step and runs Open3D on one thread
(:attr:`PerceptionConfig.threads`): repeated detections are then bit-identical. Two threads on
this 2-vCPU machine were no faster and moved the final poses by ~1e-16 (ICP's parallel sums).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from types import ModuleType

import numpy as np
from scipy.spatial.transform import Rotation

from drystack.errors import DrystackError
from drystack.geometry import Pose
from drystack.perception.camera import View
from drystack.stones import Stone


def open3d() -> ModuleType:
    """The open3d module, quiet, or a :class:`DrystackError` that says how to install it."""
    try:
        import open3d as o3d
    except ImportError as e:
        raise DrystackError(
            f"perception needs Open3D ({e}); install it with: pip install 'drystack[perception]'"
        ) from None
    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    return o3d


@contextlib.contextmanager
def open3d_threads(threads: int | None) -> Iterator[None]:
    """Run Open3D on ``threads`` threads (None: leave it alone), restoring the count after."""
    o3d = open3d()
    if threads is None:
        yield
        return
    before = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(int(threads))
    try:
        yield
    finally:
        o3d.utility.set_max_threads(before)


@dataclass(frozen=True)
class PerceptionConfig:
    """Parameters of the pipeline (lengths in m, angles in rad).

    Table removal: a plane is the table when it holds at least ``min_table_fraction`` of a
    view's points (``plane_sample_points`` of them, evenly spread) within ``plane_distance_m``
    and spans at least ``min_table_span_m`` both ways (wider than a stone's face). Points
    between ``above_table_m`` and ``max_height_m`` above it are objects: downsampled to
    ``view_voxel_m``, clustered by DBSCAN with ``cluster_eps_m``; the largest cluster is the
    stone if it has ``min_stone_points``; its normals are estimated over ``normal_radius_m``.

    Merging: view-to-merged symmetric ICP with correspondences up to each of
    ``merge_distances_m`` in turn; a correction with a fitness under ``merge_min_fitness``, or
    moving the stone's centroid more than ``merge_max_shift_m``, or turning more than
    ``merge_max_turn_rad``, is rejected (the camera pose error is ~2 mm and 0.5 deg, which
    moves a stone 0.4 m away by ~3.5 mm).

    Registration: the mesh sampled every ``model_spacing_m``; FPFH on a ``feature_voxel_m``
    grid over ``feature_radius_voxels`` voxels; RANSAC with ``ransac_iterations`` and
    ``ransac_confidence``, restarted (new seed) up to ``ransac_tries`` times while no candidate
    reaches ``min_fitness``; then point-to-plane ICP at each of ``icp_distances_m``, at most
    ``icp_iterations`` each. The symmetry turns (``square_tolerance``: see
    :func:`symmetry_turns`) are refined the same way. The tight fitness (share of observed
    points within ``score_distance_m`` of the mesh) ranks the candidates.

    Trust: the match is trustworthy when its fitness is at least ``min_fitness``, its RMSE at
    most ``max_rmse_m``, and no candidate more than ``flip_separation_rad`` away scores within
    ``flip_margin`` of it. ``threads``: Open3D's thread count (None: its default); ``seed``
    seeds its random steps.
    """

    view_voxel_m: float = 0.002
    plane_distance_m: float = 0.004
    plane_iterations: int = 500
    plane_sample_points: int = 30_000
    min_table_fraction: float = 0.2
    min_table_span_m: float = 0.1
    above_table_m: float = 0.004
    max_height_m: float = 0.3
    cluster_eps_m: float = 0.006
    min_stone_points: int = 150
    normal_radius_m: float = 0.005
    merge_distances_m: tuple[float, ...] = (0.008, 0.004, 0.002)
    merge_min_fitness: float = 0.3
    merge_max_shift_m: float = 0.012
    merge_max_turn_rad: float = float(np.radians(3.0))
    model_spacing_m: float = 0.001
    feature_voxel_m: float = 0.004
    feature_radius_voxels: float = 6.0
    ransac_iterations: int = 200_000
    ransac_confidence: float = 0.999
    ransac_tries: int = 3
    icp_distances_m: tuple[float, ...] = (0.006, 0.003, 0.0015)
    icp_iterations: int = 30
    score_distance_m: float = 0.0015
    min_fitness: float = 0.8
    max_rmse_m: float = 0.0012
    square_tolerance: float = 0.12
    flip_margin: float = 0.01
    flip_separation_rad: float = float(np.radians(20.0))
    threads: int | None = 1
    seed: int = 0


@dataclass(frozen=True)
class TablePlane:
    """A plane ``normal . x + offset_m = 0`` in the world frame, ``normal`` (3,) unit and
    pointing toward the camera; ``inlier_fraction`` of the view's points lie on it."""

    normal: np.ndarray
    offset_m: float
    inlier_fraction: float

    def height(self, points: np.ndarray) -> np.ndarray:
        """Signed distance of (n, 3) points above the plane, m."""
        return np.asarray(points) @ self.normal + self.offset_m


@dataclass(frozen=True)
class ViewCluster:
    """A view's stone points after table removal: ``points`` (n, 3) and ``normals`` (n, 3) in
    the world frame (through the reported camera pose), normals toward the camera."""

    name: str
    points: np.ndarray
    normals: np.ndarray
    table: TablePlane
    camera_position: np.ndarray


@dataclass(frozen=True)
class Candidate:
    """One refined registration: the stone's pose, its tight fitness and RMSE, and what it
    started from: ``ransac`` (``ransac-1``... for restarts), ``start`` (a given initial pose),
    or one of :func:`symmetry_turns` of that (``flip-x``, ``quarter-x+``, ...)."""

    pose: Pose
    fitness: float
    rmse_m: float
    origin: str


@dataclass(frozen=True)
class DetectionResult:
    """The outcome of :func:`detect_pose`.

    Attributes:
        pose: the stone's frame (CoM, principal axes) in the world.
        fitness: share of the merged cloud's points within ``score_distance_m`` of the mesh.
        rmse_m: RMS distance of those points to the mesh.
        trustworthy: whether the match passed the checks; ``reasons`` says why not.
        candidates: every refined candidate, best first (the chosen one).
        alternative: the best candidate more than ``flip_separation_rad`` from the chosen one
            (typically a flip), or None.
        views_used / views_rejected: names of the views merged, and of those whose merge
            correction was too large.
        points: size of the merged cloud (after downsampling).
        seconds: wall time of the detection.
    """

    pose: Pose
    fitness: float
    rmse_m: float
    trustworthy: bool
    reasons: tuple[str, ...]
    candidates: tuple[Candidate, ...]
    alternative: Candidate | None
    views_used: tuple[str, ...]
    views_rejected: tuple[str, ...]
    points: int
    seconds: float
    merged_points: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((0, 3)))

    def to_json(self) -> dict:
        return {
            "format": "drystack.detection/1",
            **self.pose.to_json(),
            "fitness": self.fitness,
            "rmse_m": self.rmse_m,
            "trustworthy": self.trustworthy,
            "reasons": list(self.reasons),
            "candidates": [
                {"origin": c.origin, "fitness": c.fitness, "rmse_m": c.rmse_m, **c.pose.to_json()}
                for c in self.candidates
            ],
            "alternative": (
                {"origin": self.alternative.origin, "fitness": self.alternative.fitness}
                if self.alternative is not None
                else None
            ),
            "views_used": list(self.views_used),
            "views_rejected": list(self.views_rejected),
            "points": self.points,
            "seconds": self.seconds,
        }


# ---------------------------------------------------------------------------------------------
# Open3D helpers


def _cloud(points: np.ndarray, normals: np.ndarray | None = None):
    o3d = open3d()
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, dtype=np.float64)))
    if normals is not None:
        pc.normals = o3d.utility.Vector3dVector(np.asarray(normals, dtype=np.float64))
    return pc


def _hybrid(radius_m: float, max_nn: int):
    return open3d().geometry.KDTreeSearchParamHybrid(radius=radius_m, max_nn=max_nn)


def _icp(
    source,
    target,
    init: np.ndarray,
    distances_m: tuple[float, ...],
    iterations: int,
    symmetric: bool,
):
    """ICP at each correspondence distance in turn, coarse to fine.

    Symmetric ICP (both clouds' normals) for view-to-view merging: on partly overlapping views
    of a slab, point-to-plane slid several degrees off perfectly aligned noise-free views at
    8 mm and point-to-point worse, while symmetric ICP stayed within ~0.2 deg. Against the mesh
    (full overlap) point-to-plane with a Tukey kernel, which discounts table remnants.
    """
    reg = open3d().pipelines.registration
    m = np.asarray(init, dtype=np.float64)
    res = None
    for d in distances_m:
        est = (
            reg.TransformationEstimationSymmetric()
            if symmetric
            else reg.TransformationEstimationPointToPlane(reg.TukeyLoss(k=d))
        )
        crit = reg.ICPConvergenceCriteria(
            relative_fitness=1e-6, relative_rmse=1e-6, max_iteration=iterations
        )
        res = reg.registration_icp(source, target, d, m, est, crit)
        m = np.asarray(res.transformation)
    return res


# ---------------------------------------------------------------------------------------------
# 1. Table removal


def find_table(
    points: np.ndarray, camera_position: np.ndarray, config: PerceptionConfig, name: str = "view"
) -> TablePlane:
    """The dominant plane of a view's (n, 3) world points, oriented toward the camera.

    The RANSAC plane is refitted by least squares to its inliers, which takes out most of the
    run-to-run scatter of the random samples.

    Raises:
        DrystackError: fewer than ``min_table_fraction`` of the points lie on one plane, or
            the plane is narrower than ``min_table_span_m``.
    """
    o3d = open3d()
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) < 3:
        raise DrystackError(f"{name}: the point cloud is empty")
    pc = _cloud(pts)
    o3d.utility.random.seed(config.seed)
    model, inliers = pc.segment_plane(config.plane_distance_m, 3, config.plane_iterations)
    frac = len(inliers) / len(pts)
    if frac < config.min_table_fraction:
        raise DrystackError(
            f"{name}: no table plane found (the largest plane holds {100 * frac:.0f} % of the "
            f"points, fewer than {100 * config.min_table_fraction:.0f} %); the views must show "
            "the table around the stone"
        )
    n = np.asarray(model[:3], dtype=float)
    d = float(model[3]) / np.linalg.norm(n)
    n = n / np.linalg.norm(n)
    on = pts[np.abs(pts @ n + d) < config.plane_distance_m]
    c = on.mean(axis=0)
    _, _, vt = np.linalg.svd(on - c, full_matrices=False)
    n = vt[2] * np.sign(vt[2] @ n)
    d = -float(n @ c)
    # A stone's flat face can hold most of a cloud cropped to the stone; the table is wider.
    span = np.percentile(on @ vt[:2].T, 98, axis=0) - np.percentile(on @ vt[:2].T, 2, axis=0)
    if span.min() < config.min_table_span_m:
        raise DrystackError(
            f"{name}: no table plane found (the largest plane spans only "
            f"{100 * span.max():.0f} x {100 * span.min():.0f} cm, less than "
            f"{100 * config.min_table_span_m:.0f} cm across); the views must show the table "
            "around the stone"
        )
    if n @ np.asarray(camera_position) + d < 0:
        n, d = -n, -d
    return TablePlane(n, d, frac)


def stone_cluster(view: View, config: PerceptionConfig) -> ViewCluster:
    """Remove the table from one view and keep the largest object above it.

    The plane is found on an even subsample of at most ``plane_sample_points`` points (a full
    640x480 view has ~300k; voxel-downsampling all of it cost ~70 ms a view), then only the
    points above it are downsampled and clustered.

    Raises:
        DrystackError: an empty cloud, no table plane, or nothing of stone size above the table.
    """
    if len(view.points) == 0:
        raise DrystackError(f"{view.name}: the point cloud is empty")
    world = view.world_points()
    world = world[np.all(np.isfinite(world), axis=1)]
    if len(world) == 0:
        raise DrystackError(f"{view.name}: the point cloud has no finite points")
    cam = view.camera_pose.p
    stride = max(1, len(world) // config.plane_sample_points)
    table = find_table(world[::stride], cam, config, view.name)
    h = table.height(world)
    band = world[(h > config.above_table_m) & (h < config.max_height_m)]
    above = np.asarray(_cloud(band).voxel_down_sample(config.view_voxel_m).points)
    if len(above) < config.min_stone_points:
        raise DrystackError(
            f"{view.name}: nothing stands on the table ({len(above)} points above it, need "
            f"{config.min_stone_points}); is the stone in view?"
        )
    labels = np.asarray(_cloud(above).cluster_dbscan(config.cluster_eps_m, 10))
    good = labels[labels >= 0]
    counts = np.bincount(good) if len(good) else np.zeros(1, dtype=int)
    best = int(np.argmax(counts))
    if counts[best] < config.min_stone_points:
        raise DrystackError(
            f"{view.name}: the largest object above the table has {counts[best]} points, need "
            f"{config.min_stone_points}; is the stone in view?"
        )
    stone = _cloud(above[labels == best])
    stone.estimate_normals(_hybrid(config.normal_radius_m, 30))
    stone.orient_normals_towards_camera_location(cam)
    return ViewCluster(
        view.name, np.asarray(stone.points).copy(), np.asarray(stone.normals).copy(), table, cam
    )


# ---------------------------------------------------------------------------------------------
# 2. Merging


def _about(m: np.ndarray, centre: np.ndarray) -> tuple[Rotation, np.ndarray]:
    """A (4, 4) transform as (rotation, shift of ``centre``)."""
    r = m[:3, :3]
    return Rotation.from_matrix(r), r @ centre + m[:3, 3] - centre


def _transform(points: np.ndarray, m: np.ndarray) -> np.ndarray:
    return points @ m[:3, :3].T + m[:3, 3]


def merge_views(
    clusters: list[ViewCluster], config: PerceptionConfig
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...], tuple[str, ...]]:
    """Merge per-view stone clouds: each later view is aligned by ICP to the union of the ones
    before it, large corrections rejected, and the accepted corrections re-centred on their mean.

    Returns:
        (points (n, 3), normals (n, 3), names used, names rejected).
    """
    ref = clusters[0]
    centre = ref.points.mean(axis=0)
    parts = [(ref.points, ref.normals)]
    corrections = [np.eye(4)]
    used, rejected = [ref.name], []
    for cl in clusters[1:]:
        target = _cloud(np.vstack([p for p, _ in parts]), np.vstack([n for _, n in parts]))
        source = _cloud(cl.points, cl.normals)
        res = _icp(source, target, np.eye(4), config.merge_distances_m, config.icp_iterations, True)
        m = np.asarray(res.transformation)
        rot, shift = _about(m, centre)
        if (
            res.fitness < config.merge_min_fitness
            or np.linalg.norm(shift) > config.merge_max_shift_m
            or rot.magnitude() > config.merge_max_turn_rad
        ):
            rejected.append(cl.name)
            continue
        parts.append((_transform(cl.points, m), cl.normals @ m[:3, :3].T))
        corrections.append(m)
        used.append(cl.name)
    # The errors of the camera poses average out; the first view's error alone does not.
    rots, shifts = zip(*(_about(m, centre) for m in corrections))
    mean_rot = Rotation.concatenate(rots).mean()
    mean_shift = np.mean(shifts, axis=0)
    inv = mean_rot.inv().as_matrix()
    fix = np.eye(4)
    fix[:3, :3] = inv
    fix[:3, 3] = centre - inv @ (centre + mean_shift)
    points = _transform(np.vstack([p for p, _ in parts]), fix)
    normals = np.vstack([n for _, n in parts]) @ inv.T
    return points, normals, tuple(used), tuple(rejected)


# ---------------------------------------------------------------------------------------------
# 3. The stone's model


@dataclass(frozen=True, eq=False)
class StoneModel:
    """What registration needs of a stone: dense surface samples with outward normals (the ICP
    target) and FPFH features on a coarser grid, all in the stone frame."""

    stone: Stone
    points: np.ndarray
    normals: np.ndarray
    feature_points: np.ndarray
    feature_normals: np.ndarray
    features: np.ndarray  # (33, k) FPFH


def stone_model(stone: Stone, config: PerceptionConfig = PerceptionConfig()) -> StoneModel:
    """Sample ``stone``'s mesh every ~``model_spacing_m`` and compute its FPFH features."""
    import trimesh

    mesh = stone.mesh
    count = int(np.clip(mesh.area / config.model_spacing_m**2, 2000, 200_000))
    pts, face = trimesh.sample.sample_surface_even(mesh, count, seed=config.seed)
    normals = np.asarray(mesh.face_normals)[face]
    dense = _cloud(pts, normals)
    coarse = dense.voxel_down_sample(config.feature_voxel_m)
    coarse.normalize_normals()
    feat = _fpfh(coarse, config)
    return StoneModel(
        stone,
        np.asarray(pts),
        np.asarray(normals),
        np.asarray(coarse.points).copy(),
        np.asarray(coarse.normals).copy(),
        feat,
    )


def _fpfh(cloud, config: PerceptionConfig) -> np.ndarray:
    reg = open3d().pipelines.registration
    f = reg.compute_fpfh_feature(
        cloud, _hybrid(config.feature_radius_voxels * config.feature_voxel_m, 100)
    )
    return np.asarray(f.data).copy()


def _feature(data: np.ndarray):
    f = open3d().pipelines.registration.Feature()
    f.data = data
    return f


# ---------------------------------------------------------------------------------------------
# 4. Registration, flip guard, score


class SurfaceDistance:
    """Exact distances from points to a stone's mesh (Open3D's raycasting scene, float32)."""

    def __init__(self, stone: Stone):
        o3d = open3d()
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(np.asarray(stone.vertices, dtype=np.float32)),
            o3d.core.Tensor(np.asarray(stone.faces, dtype=np.uint32)),
        )

    def __call__(self, points_stone_frame: np.ndarray) -> np.ndarray:
        """(n,) distances, m, of (n, 3) points given in the stone frame."""
        o3d = open3d()
        pts = np.ascontiguousarray(points_stone_frame, dtype=np.float32).reshape(-1, 3)
        return self._scene.compute_distance(o3d.core.Tensor(pts)).numpy().astype(np.float64)


def score(
    points: np.ndarray, pose: Pose, distance_m: float, surface: SurfaceDistance
) -> tuple[float, float]:
    """(fitness, rmse_m) of observed (n, 3) world points against the mesh placed at ``pose``:
    the share of points within ``distance_m`` of the surface and their RMS distance."""
    d = surface(pose.inverse().apply(points))
    inl = d < distance_m
    fitness = float(inl.mean()) if len(d) else 0.0
    rmse = float(np.sqrt(np.mean(d[inl] ** 2))) if inl.any() else float("inf")
    return fitness, rmse


_FLIPS = {
    "flip-x": np.diag([1.0, -1.0, -1.0]),
    "flip-y": np.diag([-1.0, 1.0, -1.0]),
    "flip-z": np.diag([-1.0, -1.0, 1.0]),
}


def symmetry_turns(stone: Stone, square_tolerance: float = 0.12) -> dict[str, np.ndarray]:
    """The turns (3, 3 rotations in the stone frame) under which a near-symmetric stone looks
    almost the same: the half turns about its three principal axes and, when two of its
    extents along the principal axes are within ``square_tolerance`` (relative) of each other,
    the quarter turns about the third axis (a block of square section: 94 x 48 x 46 mm matched
    best a quarter turn off here).
    """
    turns = dict(_FLIPS)
    ext = np.asarray(stone.vertices).max(axis=0) - np.asarray(stone.vertices).min(axis=0)
    for k, axis in enumerate("xyz"):
        a, b = (ext[j] for j in range(3) if j != k)
        if abs(a - b) <= square_tolerance * max(a, b):
            quarter = Rotation.from_rotvec(0.5 * np.pi * np.eye(3)[k]).as_matrix()
            for name, flip in {"": np.eye(3), **_FLIPS}.items():
                if name == f"flip-{axis}":  # a quarter turn the other way
                    turns[f"quarter-{axis}-"] = flip @ quarter
                elif name == "":
                    turns[f"quarter-{axis}+"] = quarter
                else:  # the quarter turn about one axis composed with a half turn about another
                    turns[f"quarter-{axis}+{name}"] = flip @ quarter
    return turns


def _pose_of(scene_to_model: np.ndarray) -> Pose:
    return Pose.from_matrix(np.linalg.inv(scene_to_model))


def _global(scene, scene_feat, model_cloud, model_feat, config: PerceptionConfig, seed: int):
    o3d = open3d()
    reg = o3d.pipelines.registration
    dist = 1.5 * config.feature_voxel_m
    o3d.utility.random.seed(seed)
    return reg.registration_ransac_based_on_feature_matching(
        scene,
        model_cloud,
        scene_feat,
        model_feat,
        True,
        dist,
        reg.TransformationEstimationPointToPoint(False),
        3,
        [
            reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
            reg.CorrespondenceCheckerBasedOnDistance(dist),
        ],
        reg.RANSACConvergenceCriteria(config.ransac_iterations, config.ransac_confidence),
    )


def register_model(
    points: np.ndarray,
    normals: np.ndarray,
    model: StoneModel,
    config: PerceptionConfig,
    initial_pose: Pose | None = None,
) -> list[Candidate]:
    """Candidates for the stone's pose from a merged cloud (n, 3) with normals (n, 3): global
    registration + ICP, then the stone's :func:`symmetry_turns` of that pose refined by ICP;
    best (highest tight fitness) first.

    ``initial_pose`` (the stone frame in the world), when given, replaces the global
    registration as the start (origin ``start``); the symmetry turns are still tried."""
    o3d = open3d()
    scene = _cloud(points, normals).voxel_down_sample(config.feature_voxel_m)
    scene.normalize_normals()
    scene_feat = _feature(_fpfh(scene, config))
    model_coarse = _cloud(model.feature_points, model.feature_normals)
    model_feat = _feature(model.features)
    dense = _cloud(model.points, model.normals)
    fine_scene = _cloud(points, normals).voxel_down_sample(0.5 * config.feature_voxel_m)
    surface = SurfaceDistance(model.stone)
    turns = symmetry_turns(model.stone, config.square_tolerance)
    del o3d

    def refine(init: np.ndarray) -> np.ndarray:
        res = _icp(fine_scene, dense, init, config.icp_distances_m, config.icp_iterations, False)
        return np.asarray(res.transformation)

    def candidate(init: np.ndarray, origin: str) -> tuple[Candidate, np.ndarray]:
        m = refine(init)
        pose = _pose_of(m)
        f, r = score(points, pose, config.score_distance_m, surface)
        return Candidate(pose, f, r, origin), m

    candidates: list[Candidate] = []
    for k in range(1 if initial_pose is not None else config.ransac_tries):
        tag = "" if k == 0 else f"-{k}"
        if initial_pose is not None:
            found, m = candidate(initial_pose.inverse().matrix(), "start")
        else:
            g = _global(scene, scene_feat, model_coarse, model_feat, config, config.seed + k)
            found, m = candidate(np.asarray(g.transformation), "ransac" + tag)
        candidates.append(found)
        for origin, turn in turns.items():
            s4 = np.eye(4)
            s4[:3, :3] = turn.T
            # The stone turned about its own axes: pose P @ S, so scene->model is S^-1 @ m.
            candidates.append(candidate(s4 @ m, origin + tag)[0])
        # A retry only when no candidate fits: RANSAC found a wrong match (~1 in 40 on shale).
        if max(c.fitness for c in candidates) >= config.min_fitness:
            break
    candidates.sort(key=lambda c: (-c.fitness, c.rmse_m))
    return candidates


def detect_pose(
    views: list[View],
    stone: Stone | StoneModel,
    config: PerceptionConfig = PerceptionConfig(),
    initial_pose: Pose | None = None,
) -> DetectionResult:
    """The stone's pose from RGB-D views (Section 3.3).

    Args:
        views: point clouds in their camera frames with the camera poses the robot reports.
        stone: the pre-scanned stone (or its :func:`stone_model`, to reuse across detections).
        initial_pose: a guess of the pose (e.g. where the stone was put down) to start from
            instead of the global registration.
    Raises:
        DrystackError: no views, or no view with a table and a stone in it (the message names
            the view). Views without the stone are skipped when others have it.
    """
    t0 = time.perf_counter()
    if not views:
        raise DrystackError("no views to detect the stone in")
    model = stone if isinstance(stone, StoneModel) else stone_model(stone, config)
    with open3d_threads(config.threads):
        clusters, problems = [], []
        for v in views:
            try:
                clusters.append(stone_cluster(v, config))
            except DrystackError as e:
                if len(views) == 1:
                    raise
                problems.append(str(e))
        if not clusters:
            raise DrystackError(
                f"{problems[0]} (none of the {len(views)} views shows the stone on a table)"
            )
        points, normals, used, rejected = merge_views(clusters, config)
        candidates = register_model(points, normals, model, config, initial_pose)
    best = candidates[0]
    reasons = [f"view skipped: {p}" for p in problems]
    if best.fitness < config.min_fitness:
        reasons.append(f"fitness {best.fitness:.2f} < {config.min_fitness:.2f}")
    if best.rmse_m > config.max_rmse_m:
        reasons.append(f"RMSE {1000 * best.rmse_m:.2f} mm > {1000 * config.max_rmse_m:.2f} mm")
    far = [
        c
        for c in candidates[1:]
        if (best.pose.rotation.inv() * c.pose.rotation).magnitude() > config.flip_separation_rad
    ]
    if far and far[0].fitness > best.fitness - config.flip_margin:
        turn = np.degrees((best.pose.rotation.inv() * far[0].pose.rotation).magnitude())
        reasons.append(
            f"ambiguous: a pose {turn:.0f} deg away fits almost as well "
            f"(fitness {far[0].fitness:.3f} vs {best.fitness:.3f})"
        )
    trustworthy = not [r for r in reasons if not r.startswith("view skipped")]
    return DetectionResult(
        pose=best.pose,
        fitness=best.fitness,
        rmse_m=best.rmse_m,
        trustworthy=trustworthy,
        reasons=tuple(reasons),
        candidates=tuple(candidates),
        alternative=far[0] if far else None,
        views_used=used,
        views_rejected=rejected,
        points=len(points),
        seconds=time.perf_counter() - t0,
        merged_points=points,
    )
