"""Point-cloud files (PLY, PCD) and camera-pose files: real camera data in, simulated views out.

A camera-pose file is JSON::

    {"format": "drystack.camera_poses/1",
     "poses": [{"cloud": "view0.ply", "position": [x, y, z], "quat_xyzw": [x, y, z, w]}, ...]}

Each pose is ``world_from_camera`` for the camera's *optical* frame (x right, y down, z along
the view; ROS ``*_optical_frame``), and the clouds hold points in that frame, in metres (a
RealSense's PLY export does). ``"matrix"`` (a 4x4 row-major transform) may stand in for
``position`` + ``quat_xyzw``. Entries are matched to clouds by file name when they name one, else
by order. A bare list of poses is accepted too.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from pathlib import Path

import numpy as np

from drystack.errors import DrystackError
from drystack.fileio import atomic_write_json, quiet_c_stdout
from drystack.geometry import Pose
from drystack.perception.camera import View

CAMERA_POSES_FORMAT = "drystack.camera_poses/1"
CLOUD_SUFFIXES = (".ply", ".pcd")
# A wrist camera sees a stone from well under this; a cloud whose points lie farther away is
# almost surely in millimetres.
_FAR_M = 20.0


def _pose_entry(path: Path, i: int, e) -> Pose:
    where = f"{path}: pose #{i}"
    if not isinstance(e, dict):
        raise DrystackError(f"{where} is not an object with 'position' and 'quat_xyzw'")
    try:
        if "matrix" in e:
            m = np.asarray(e["matrix"], dtype=float)
            if m.shape != (4, 4):
                raise DrystackError(f"{where}: 'matrix' must be 4x4, got shape {m.shape}")
            r = m[:3, :3]
            if not np.allclose(r @ r.T, np.eye(3), atol=1e-4) or np.linalg.det(r) < 0:
                raise DrystackError(f"{where}: 'matrix' is not a rigid transform")
            pose = Pose.from_matrix(m)
        else:
            p = np.asarray(e["position"], dtype=float)
            q = np.asarray(e["quat_xyzw"], dtype=float)
            if p.shape != (3,) or q.shape != (4,):
                raise DrystackError(
                    f"{where}: 'position' needs 3 numbers and 'quat_xyzw' 4, got {p.size} and {q.size}"
                )
            if not (np.all(np.isfinite(q)) and np.linalg.norm(q) > 1e-6):
                raise DrystackError(f"{where}: 'quat_xyzw' is not a rotation ({q.tolist()})")
            pose = Pose.from_arrays(p, q)
    except KeyError as k:
        raise DrystackError(f"{where} has no {k} field") from None
    except (TypeError, ValueError):
        raise DrystackError(f"{where}: position and orientation must be numbers") from None
    if not np.all(np.isfinite(pose.position)):
        raise DrystackError(f"{where}: 'position' is not finite")
    return pose


def read_camera_poses(path: str | os.PathLike) -> list[tuple[str | None, Pose]]:
    """The (cloud file name or None, pose) entries of a camera-pose file, in file order.

    Raises:
        DrystackError: a missing or unreadable file, or an entry without a valid pose.
    """
    path = Path(path)
    if not path.is_file():
        raise DrystackError(f"{path}: no such camera-pose file")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DrystackError(
            f"{path}: not a readable JSON file ({e.__class__.__name__}: {e})"
        ) from None
    if isinstance(data, dict):
        fmt = data.get("format")
        if fmt is not None and fmt != CAMERA_POSES_FORMAT:
            raise DrystackError(
                f"{path}: format {fmt!r} is not a camera-pose file ({CAMERA_POSES_FORMAT!r})"
            )
        entries = data.get("poses")
    else:
        entries = data
    if not isinstance(entries, list) or not entries:
        raise DrystackError(f"{path}: no camera poses (expected a 'poses' list)")
    out = []
    for i, e in enumerate(entries):
        name = e.get("cloud") if isinstance(e, dict) else None
        out.append((str(name) if name is not None else None, _pose_entry(path, i, e)))
    return out


def _check_cloud_path(path: Path) -> None:
    if not path.is_file():
        raise DrystackError(f"{path}: no such point-cloud file")
    if path.suffix.lower() not in CLOUD_SUFFIXES:
        raise DrystackError(
            f"{path}: unsupported point-cloud format '{path.suffix}' (use PLY or PCD)"
        )


def read_cloud(path: str | os.PathLike, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray | None]:
    """Points (n, 3) in metres (times ``scale``) and colours (n, 3) in [0, 1] or None of a PLY
    or PCD file.

    Raises:
        DrystackError: a missing, unreadable or empty file, or one that looks like millimetres.
    """
    from drystack.perception.pipeline import open3d

    path = Path(path)
    _check_cloud_path(path)
    o3d = open3d()
    with quiet_c_stdout():
        pc = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(pc.points, dtype=np.float64) * scale
    if len(pts) == 0:
        if path.stat().st_size == 0:
            raise DrystackError(f"{path}: the point cloud is empty (the file has no bytes)")
        raise DrystackError(
            f"{path}: the point cloud is empty (or not a readable {path.suffix[1:].upper()} file)"
        )
    finite = np.all(np.isfinite(pts), axis=1)
    keep = finite & np.any(pts != 0.0, axis=1)  # (0, 0, 0) is how many cameras write "no depth"
    if not keep.any():
        raise DrystackError(f"{path}: the point cloud has no valid points (all zero or not finite)")
    far = float(np.median(np.linalg.norm(pts[keep], axis=1)))
    if far > _FAR_M:
        raise DrystackError(
            f"{path}: points lie a median {far:.4g} units from the camera, so the cloud looks like "
            "it is in millimetres; drystack works in metres: pass --cloud-scale 0.001"
        )
    cols = np.asarray(pc.colors, dtype=np.float64) if pc.has_colors() else None
    return pts[keep], (cols[keep] if cols is not None else None)


def load_views(
    clouds: list[str | os.PathLike], camera_poses: str | os.PathLike, scale: float = 1.0
) -> list[View]:
    """Views from point-cloud files and a camera-pose file (see the module docstring).

    Raises:
        DrystackError: any bad file, or poses that do not match the clouds.
    """
    if not clouds:
        raise DrystackError("no point-cloud files given")
    paths = [Path(c) for c in clouds]
    for p in paths:  # name a bad cloud file before any mismatch with the poses
        _check_cloud_path(p)
    entries = read_camera_poses(camera_poses)
    named = {n: p for n, p in entries if n is not None}
    poses = []
    if named:
        for p in paths:
            pose = named.get(p.name, named.get(str(p)))
            if pose is None:
                raise DrystackError(
                    f"{camera_poses}: no pose for cloud '{p.name}' (it names {', '.join(sorted(named))})"
                )
            poses.append(pose)
    else:
        if len(entries) != len(paths):
            raise DrystackError(
                f"{camera_poses}: {len(entries)} camera poses for {len(paths)} point clouds; "
                "give one pose per cloud, in the same order"
            )
        poses = [p for _, p in entries]
    views = []
    for p, pose in zip(paths, poses):
        pts, cols = read_cloud(p, scale)
        views.append(View(pts, pose, cols, name=str(p)))
    return views


def _write_ply(path: Path, points: np.ndarray, colors: np.ndarray | None) -> None:
    """Atomically write a binary PLY (Open3D writes to a path, so: a temporary name, then rename)."""
    from drystack.perception.pipeline import _cloud, open3d

    o3d = open3d()
    pc = _cloud(points)
    if colors is not None:
        pc.colors = o3d.utility.Vector3dVector(np.asarray(colors, dtype=np.float64))
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        with quiet_c_stdout():
            ok = o3d.io.write_point_cloud(tmp, pc, write_ascii=False)
        if not ok:
            raise DrystackError(f"{path}: could not write the point cloud")
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_views(views: list[View], folder: str | os.PathLike, stem: str = "view") -> list[Path]:
    """Write views as ``stem{i}.ply`` (camera-frame points) plus ``camera_poses.json`` in
    ``folder``, the files ``drystack detect`` reads. Returns the cloud paths."""
    folder = Path(folder)
    paths, entries = [], []
    for i, v in enumerate(views):
        p = folder / f"{stem}{i}.ply"
        _write_ply(p, v.points, v.colors)
        paths.append(p)
        entries.append({"cloud": p.name, **v.camera_pose.to_json()})
    atomic_write_json(
        folder / "camera_poses.json",
        {
            "format": CAMERA_POSES_FORMAT,
            "frame": "world_from_camera, optical (x right, y down, z forward), m",
            "poses": entries,
        },
    )
    return paths
