"""A simulated wrist RGB-D camera: pinhole intrinsics, camera poses around the pick-up area,
depth noise, camera-pose error, rendering in PyBullet, and depth images to point clouds.

Frames: a camera pose is ``world_from_camera`` in the *optical* convention (OpenCV, ROS
``*_optical_frame``): x right, y down, z along the viewing direction. Pixel (u, v) is column u,
row v, and its centre is the ray through ``K^-1 [u, v, 1]``. Depth images hold the z coordinate
in the camera frame (not the ray length), in metres; 0 marks a pixel with no reading.

Rendering uses PyBullet's TinyRenderer (DESIGN.md: ~75 ms at 640x480, DIRECT mode). Two of its
habits are undone here: its depth buffer is non-linear (``z = far*near/(far-(far-near)*d)``), and
it samples pixel (u, v) at window coordinates (u + 0, v + 1) rather than at the pixel centre, so
the projection matrix is shifted by one row to make pixel (u, v) the ray of ``K``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from drystack.geometry import Pose
from drystack.physics import World
from drystack.stones import Stone

# Camera-frame convention changes: OpenCV optical (x right, y down, z forward) and OpenGL
# (x right, y up, z backward) differ by a half turn about x.
_GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera: image size in pixels and the matrix ``K`` (focal lengths and principal
    point in pixels, OpenCV convention: pixel centres at integer coordinates).

    The default is like an Intel RealSense D435's colour stream at 640x480 (~55 x 43 deg field of
    view), the kind of wrist camera the paper's Fig. 2 uses.
    """

    width_px: int = 640
    height_px: int = 480
    fx_px: float = 615.0
    fy_px: float = 615.0
    cx_px: float = 319.5
    cy_px: float = 239.5

    def matrix(self) -> np.ndarray:
        """The (3, 3) intrinsic matrix ``K``."""
        return np.array(
            [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
        )

    @staticmethod
    def from_matrix(k: np.ndarray, width_px: int, height_px: int) -> Intrinsics:
        k = np.asarray(k, dtype=float).reshape(3, 3)
        return Intrinsics(
            int(width_px), int(height_px), float(k[0, 0]), float(k[1, 1]), k[0, 2], k[1, 2]
        )

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """(n, 3) camera-frame points -> (n, 2) pixel coordinates (u, v)."""
        p = np.asarray(points_camera, dtype=float).reshape(-1, 3)
        return np.stack(
            [
                self.fx_px * p[:, 0] / p[:, 2] + self.cx_px,
                self.fy_px * p[:, 1] / p[:, 2] + self.cy_px,
            ],
            axis=1,
        )


@dataclass(frozen=True)
class DepthNoise:
    """Depth noise of a stereo RGB-D camera.

    Gaussian along the viewing ray with a standard deviation of ``sigma_at_reference_m`` at
    ``reference_depth_m``, growing with depth squared (stereo disparity error: a RealSense D4xx
    has ~1 mm at 0.4 m); then quantised to ``depth_unit_m`` (the D4xx's 16-bit depth unit, 1 mm
    by default). Readings outside [``min_depth_m``, ``max_depth_m``] come back as 0 (no data).
    """

    sigma_at_reference_m: float = 0.001
    reference_depth_m: float = 0.4
    depth_unit_m: float = 0.001
    min_depth_m: float = 0.1
    max_depth_m: float = 3.0

    def sigma_m(self, depth_m: np.ndarray) -> np.ndarray:
        """Standard deviation of a reading at ``depth_m`` (any shape), m."""
        return self.sigma_at_reference_m * (np.asarray(depth_m) / self.reference_depth_m) ** 2

    def apply(self, depth_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """A noisy, quantised copy of a (h, w) depth image (0 stays 0)."""
        d = np.asarray(depth_m, dtype=np.float64)
        valid = (d >= self.min_depth_m) & (d <= self.max_depth_m)
        noisy = d + rng.standard_normal(d.shape) * self.sigma_m(d)
        if self.depth_unit_m > 0:
            noisy = np.round(noisy / self.depth_unit_m) * self.depth_unit_m
        noisy[~valid] = 0.0
        return noisy.astype(np.float32)


NOISE_FREE = DepthNoise(sigma_at_reference_m=0.0, depth_unit_m=0.0)


@dataclass(frozen=True)
class PoseError:
    """Error of the camera pose the robot reports (its kinematics and hand-eye calibration).

    Each view's reported pose is its true pose moved by an independent random rigid error: a
    position offset with RMS length ``position_m`` (isotropic Gaussian) and a rotation about the
    camera centre with RMS angle ``rotation_rad`` (isotropic Gaussian rotation vector).
    """

    position_m: float = 0.002
    rotation_rad: float = float(np.radians(0.5))

    def apply(self, pose: Pose, rng: np.random.Generator) -> Pose:
        """The pose the robot would report for a camera truly at ``pose``."""
        dp = rng.standard_normal(3) * (self.position_m / np.sqrt(3.0))
        dr = Rotation.from_rotvec(rng.standard_normal(3) * (self.rotation_rad / np.sqrt(3.0)))
        return Pose.from_rotation(pose.p + dp, dr * pose.rotation)


EXACT_POSES = PoseError(position_m=0.0, rotation_rad=0.0)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray = (0.0, 0.0, 1.0)) -> Pose:
    """The optical-frame camera pose at ``eye`` (3,) looking at ``target`` (3,), image "up"
    toward ``up`` (3,), all in world coordinates (m)."""
    eye, target, up = (np.asarray(a, dtype=float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    y = -up - (-up @ z) * z
    if np.linalg.norm(y) < 1e-9:  # looking along `up`: any image orientation will do
        y = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    m = np.eye(4)
    m[:3, :3] = np.stack([x, y, z], axis=1)
    m[:3, 3] = eye
    return Pose.from_matrix(m)


@dataclass(frozen=True)
class ViewPlan:
    """Where the wrist camera looks from: ``views`` poses on a ring around the pick-up point,
    each ``distance_m`` from it at ``elevation_rad`` above the table, evenly spread in azimuth
    starting at ``azimuth_rad``; all look at the pick-up point ``aim_height_m`` above the table."""

    views: int = 6
    distance_m: float = 0.4
    elevation_rad: float = float(np.radians(55.0))
    azimuth_rad: float = 0.0
    aim_height_m: float = 0.02

    def poses(self, centre: np.ndarray = (0.0, 0.0, 0.0)) -> list[Pose]:
        """Camera poses (world_from_camera, optical frame) around ``centre`` (3,) on the table."""
        target = np.asarray(centre, dtype=float) + [0.0, 0.0, self.aim_height_m]
        out = []
        for k in range(self.views):
            a = self.azimuth_rad + 2 * np.pi * k / self.views
            d = self.distance_m * np.array(
                [
                    np.cos(self.elevation_rad) * np.cos(a),
                    np.cos(self.elevation_rad) * np.sin(a),
                    np.sin(self.elevation_rad),
                ]
            )
            out.append(look_at(target + d, target))
        return out


@dataclass(frozen=True)
class RGBD:
    """One rendered frame: ``depth_m`` (h, w) float32 z-depth (0: no reading), ``color`` (h, w, 3)
    uint8, ``segmentation`` (h, w) int body ids (-1: background), and the true camera pose."""

    depth_m: np.ndarray
    color: np.ndarray
    segmentation: np.ndarray
    camera_pose: Pose
    intrinsics: Intrinsics


@dataclass(frozen=True)
class View:
    """One view as the pipeline gets it: ``points`` (n, 3) in the camera frame, m; ``colors``
    (n, 3) in [0, 1] or None; ``camera_pose`` the pose the robot reports (world_from_camera,
    optical frame); ``name`` for messages (a file name, or ``view 2``)."""

    points: np.ndarray
    camera_pose: Pose
    colors: np.ndarray | None = None
    name: str = "view"

    def world_points(self) -> np.ndarray:
        """(n, 3) the points in the world frame, through the reported camera pose."""
        return self.camera_pose.apply(self.points)


def depth_to_points(
    depth_m: np.ndarray, intrinsics: Intrinsics, color: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Back-project a depth image into camera-frame points.

    Args:
        depth_m: (h, w) z-depth, m; pixels <= 0 or non-finite have no reading.
        color: optional (h, w, 3) uint8 image registered to the depth image.
    Returns:
        ((n, 3) points in m, (n, 3) colours in [0, 1] or None), one per valid pixel.
    """
    d = np.asarray(depth_m, dtype=np.float64)
    if d.shape != (intrinsics.height_px, intrinsics.width_px):
        raise ValueError(
            f"depth image is {d.shape[1]}x{d.shape[0]}, intrinsics say "
            f"{intrinsics.width_px}x{intrinsics.height_px}"
        )
    v, u = np.nonzero(np.isfinite(d) & (d > 0))
    z = d[v, u]
    pts = np.stack(
        [
            (u - intrinsics.cx_px) * z / intrinsics.fx_px,
            (v - intrinsics.cy_px) * z / intrinsics.fy_px,
            z,
        ],
        axis=1,
    )
    cols = None if color is None else np.asarray(color)[v, u, :3].astype(np.float64) / 255.0
    return pts, cols


def _gl_projection(intrinsics: Intrinsics, near_m: float, far_m: float) -> list[float]:
    """Column-major OpenGL projection whose pixel (u, v) in TinyRenderer is the ray of ``K``.

    TinyRenderer samples pixel (u, v) at window coordinates (u + 0, v + 1) (measured, DESIGN.md),
    so the principal point handed to OpenGL is (cx, cy + 1).
    """
    w, h = intrinsics.width_px, intrinsics.height_px
    cx, cy = intrinsics.cx_px, intrinsics.cy_px + 1.0
    n, f = near_m, far_m
    p = np.zeros((4, 4))
    p[0, 0] = 2 * intrinsics.fx_px / w
    p[1, 1] = 2 * intrinsics.fy_px / h
    p[0, 2] = 1 - 2 * cx / w
    p[1, 2] = 2 * cy / h - 1
    p[2, 2] = -(f + n) / (f - n)
    p[2, 3] = -2 * f * n / (f - n)
    p[3, 2] = -1.0
    return p.T.flatten().tolist()


def _gl_view(camera_pose: Pose) -> list[float]:
    """Column-major OpenGL view matrix (camera_from_world, OpenGL camera axes)."""
    world_from_gl = camera_pose.matrix() @ _GL_FROM_CV
    return np.linalg.inv(world_from_gl).T.flatten().tolist()


@dataclass(frozen=True)
class SceneLook:
    """Colours of the rendered scene (RGBA in [0, 1]) and the table's size."""

    stone_rgba: tuple[float, float, float, float] = (0.55, 0.5, 0.45, 1.0)
    table_rgba: tuple[float, float, float, float] = (0.8, 0.78, 0.72, 1.0)
    table_half_size_m: float = 0.6
    table_thickness_m: float = 0.02


@dataclass
class WristCamera:
    """A simulated RGB-D camera over a table (the plane z = 0) on which one stone lies.

    It owns a PyBullet client of its own holding visual bodies only (a stone's collision body
    renders as its convex hull, which would hide its concavities). Use it as a context manager.
    """

    intrinsics: Intrinsics = field(default_factory=Intrinsics)
    near_m: float = 0.05
    far_m: float = 3.0
    look: SceneLook = field(default_factory=SceneLook)

    def __post_init__(self) -> None:
        self._world = World(ground=False)
        pb, c = self._world.pb, self._world.client
        lk = self.look
        half = [lk.table_half_size_m, lk.table_half_size_m, lk.table_thickness_m / 2]
        table = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=list(lk.table_rgba), physicsClientId=c
        )
        self.table_body = pb.createMultiBody(
            0.0, -1, table, basePosition=[0, 0, -lk.table_thickness_m / 2], physicsClientId=c
        )
        self._stone_body: dict[str, int] = {}
        self._shown: int | None = None

    def __enter__(self) -> WristCamera:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._world.close()

    def _body(self, stone: Stone) -> int:
        b = self._stone_body.get(stone.content_hash)
        if b is None:
            pb, c = self._world.pb, self._world.client
            mesh = stone.mesh
            shape = pb.createVisualShape(
                pb.GEOM_MESH,
                vertices=np.asarray(mesh.vertices).tolist(),
                indices=np.asarray(mesh.faces).reshape(-1).tolist(),
                normals=np.asarray(mesh.vertex_normals).tolist(),
                rgbaColor=list(self.look.stone_rgba),
                physicsClientId=c,
            )
            b = pb.createMultiBody(0.0, -1, shape, basePosition=[0, 0, -100.0], physicsClientId=c)
            self._stone_body[stone.content_hash] = b
        return b

    def place(self, stone: Stone | None, pose: Pose | None = None) -> None:
        """Show ``stone`` at ``pose`` (its CoM frame in the world); None leaves the table bare."""
        pb, c = self._world.pb, self._world.client
        if self._shown is not None:
            pb.resetBasePositionAndOrientation(
                self._shown, [0, 0, -100.0], [0, 0, 0, 1], physicsClientId=c
            )
            self._shown = None
        if stone is not None:
            b = self._body(stone)
            pose = pose or Pose()
            pb.resetBasePositionAndOrientation(b, pose.position, pose.quat_xyzw, physicsClientId=c)
            self._shown = b

    def render(self, camera_pose: Pose) -> RGBD:
        """A noise-free frame from ``camera_pose`` (world_from_camera, optical frame)."""
        pb, c = self._world.pb, self._world.client
        k = self.intrinsics
        w, h, rgb, depth, seg = pb.getCameraImage(
            k.width_px,
            k.height_px,
            _gl_view(camera_pose),
            _gl_projection(k, self.near_m, self.far_m),
            renderer=pb.ER_TINY_RENDERER,
            physicsClientId=c,
        )
        d = np.reshape(np.asarray(depth, dtype=np.float64), (h, w))
        n, f = self.near_m, self.far_m
        z = f * n / (f - (f - n) * d)
        seg = np.reshape(np.asarray(seg), (h, w))
        z[seg < 0] = 0.0  # nothing there: no reading
        color = np.reshape(np.asarray(rgb, dtype=np.uint8), (h, w, 4))[:, :, :3]
        return RGBD(z.astype(np.float32), color.copy(), seg, camera_pose, k)

    def body_of(self, stone: Stone) -> int | None:
        """The visual body showing ``stone`` (its id in segmentation images), if it was placed."""
        return self._stone_body.get(stone.content_hash)


def simulate_views(
    camera: WristCamera,
    camera_poses: list[Pose],
    rng: np.random.Generator,
    depth_noise: DepthNoise = DepthNoise(),
    pose_error: PoseError = PoseError(),
) -> list[View]:
    """Render each pose, add depth noise, back-project, and pair each cloud with the camera pose
    the robot would report (the true one plus ``pose_error``)."""
    views = []
    for i, pose in enumerate(camera_poses):
        frame = camera.render(pose)
        depth = depth_noise.apply(frame.depth_m, rng)
        pts, cols = depth_to_points(depth, camera.intrinsics, frame.color)
        views.append(View(pts, pose_error.apply(pose, rng), cols, name=f"view {i}"))
    return views


def resting_pose(
    world: World,
    stone: Stone,
    rng: np.random.Generator,
    centre_xy: tuple[float, float] = (0.0, 0.0),
    settle_s: float = 3.0,
) -> Pose:
    """A random stable pose of ``stone`` lying on the ground of ``world``, its centre of mass
    over ``centre_xy``: dropped in a uniformly random orientation from just above the ground and
    settled with full dynamics (the stone is parked again afterwards)."""
    from drystack.geometry import random_rotations

    rot = random_rotations(rng, 1)[0]
    local = rot.apply(np.vstack(stone.parts))
    start = Pose.from_rotation([0.0, 0.0, 0.002 - local[:, 2].min()], rot)
    body = world.add_stone(stone, start)
    steps = int(settle_s / world.config.timestep_s)
    for _ in range(0, steps, 24):
        world.step(24)
        v, w = world.velocity(body)
        if np.linalg.norm(v) < 1e-3 and np.linalg.norm(w) < 1e-2:
            break
    pose = world.pose(body)
    world.park(body)
    return Pose.from_arrays([centre_xy[0], centre_xy[1], pose.position[2]], pose.quat_xyzw)
