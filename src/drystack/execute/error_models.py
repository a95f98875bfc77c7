"""The errors a robot makes, each with its unit (:class:`ErrorModel`): pose detection, grasp and
placement, the gripper opening, the reality gap of the executed stone (:func:`real_stone`); a
placement's draws of them (:func:`draw_step`) and the pose the stone is then released at
(:func:`executed_pose`). See :mod:`drystack.execute` for how each reaches the stone."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from drystack.data import data_file
from drystack.errors import DrystackError
from drystack.geometry import Pose
from drystack.stones import Stone

PERCEPTION_RESULTS = data_file("perception.json")

# Per-axis standard deviations of the pose detection error, fitted (maximum likelihood, zero
# mean) to the 40 shale trials of drystack/data/perception.json (`python benchmarks/perception.py
# --trials 40`): 0.80 mm and 0.16 deg per axis, i.e. medians of 1.22 mm and 0.23 deg.
SHALE_DETECTION_TRANSLATION_SD_M = 0.00080
SHALE_DETECTION_ROTATION_SD_DEG = 0.16


# ---------------------------------------------------------------------------------------------
# Error models


@dataclass(frozen=True)
class ErrorModel:
    """The errors of one execution, each with its unit in its name.

    ``detection``: ``none``, ``gaussian`` (zero-mean, per-axis s.d. ``detection_translation_sd_m``
    and ``detection_rotation_sd_deg``, the rotation as a rotation vector) or ``empirical`` (the
    stone-frame errors the perception pipeline actually made in its benchmark, drawn at random
    from ``detection_samples``: ``((tx, ty, tz), (rx, ry, rz))`` in m and rad).
    ``placement_*``: the grasp and the arm, per-axis s.d. in the world frame about the CoM.
    ``release_height_m``: how far above its pose the gripper lets the stone go.
    ``friction_sd``, ``mass_sd``: relative s.d. of the executed stone's friction and mass;
    ``mesh_noise_m``: r.m.s. normal displacement of its surface (a perturbed copy of the mesh).
    """

    detection: str = "gaussian"
    detection_translation_sd_m: float = SHALE_DETECTION_TRANSLATION_SD_M
    detection_rotation_sd_deg: float = SHALE_DETECTION_ROTATION_SD_DEG
    detection_samples: tuple = ()
    placement_translation_sd_m: float = 0.001
    placement_rotation_sd_deg: float = 0.5
    release_height_m: float = 0.002
    friction_sd: float = 0.1
    mass_sd: float = 0.05
    mesh_noise_m: float = 0.0003

    def __post_init__(self):
        if self.detection not in ("none", "gaussian", "empirical"):
            raise ValueError(f"unknown detection error model '{self.detection}'")
        if self.detection == "empirical" and not self.detection_samples:
            raise ValueError("the empirical detection model needs detection_samples")
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{f.name} must be a finite number >= 0, got {v}")

    @staticmethod
    def zero() -> ErrorModel:
        """No error at all: the plan executed exactly."""
        return ErrorModel(
            detection="none",
            placement_translation_sd_m=0.0,
            placement_rotation_sd_deg=0.0,
            release_height_m=0.0,
            friction_sd=0.0,
            mass_sd=0.0,
            mesh_noise_m=0.0,
        )

    @property
    def is_zero(self) -> bool:
        return self == ErrorModel.zero()

    def to_json(self) -> dict:
        d = asdict(self)
        d["detection_samples"] = len(self.detection_samples)
        return d


def perception_errors(path: str | Path = PERCEPTION_RESULTS, kind: str | None = "shale") -> tuple:
    """The stone-frame pose errors ``E = T^-1 D`` of a perception benchmark's trials
    (by default the shipped ``drystack/data/perception.json``): ``((t (3,), rotvec (3,)), ...)``
    in m and rad.

    Raises:
        DrystackError: the file is missing, not a perception results file, or has no trials of
            ``kind``.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        trials = data["trials"]
        out = []
        for t in trials:
            if kind is not None and t.get("kind") != kind:
                continue
            if t.get("found") is None:
                continue
            e = Pose.from_json(t["truth"]).inverse().multiply(Pose.from_json(t["found"]))
            out.append((tuple(e.p), tuple(e.rotation.as_rotvec())))
    except FileNotFoundError:
        raise DrystackError(f"{path}: no such file (run benchmarks/perception.py)") from None
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise DrystackError(f"{path}: not a perception results file ({e})") from None
    if not out:
        raise DrystackError(f"{path}: no detections of {kind} stones")
    return tuple(out)


def _small_rotation(rng: np.random.Generator, sd_rad: float) -> Rotation:
    return Rotation.from_rotvec(rng.normal(0.0, sd_rad, 3) if sd_rad > 0 else np.zeros(3))


def _smooth_field(rng: np.random.Generator, points: np.ndarray, rms: float, waves: int = 8):
    """A smooth random scalar field at ``points`` (n, 3): a sum of plane waves with wavelengths
    of 2-6 cm (a stone's bumps), of r.m.s. ``rms``."""
    direction = rng.normal(size=(waves, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    k = direction * (2 * np.pi / rng.uniform(0.02, 0.06, waves))[:, None]
    phase = rng.uniform(0, 2 * np.pi, waves)
    amp = rms * np.sqrt(2.0 / waves)
    return lambda p: amp * np.sin(np.asarray(p) @ k.T + phase).sum(axis=1)


def real_stone(stone: Stone, errors: ErrorModel, rng: np.random.Generator) -> tuple[Stone, Pose]:
    """The stone as it is in reality, and its CoM frame in the model's frame (``offset``).

    The copy's surface and collision hulls are displaced by one smooth field (so they stay
    consistent and no new convex decomposition is needed), its mass and inertia follow its new
    volume, then its mass and friction are scaled. Draws from ``rng`` even when an error is
    zero, so that changing one error leaves the others' draws alone.
    """
    friction_k = max(0.2, 1.0 + errors.friction_sd * rng.normal())
    mass_k = max(0.2, 1.0 + errors.mass_sd * rng.normal())
    bumps = _smooth_field(rng, stone.vertices, errors.mesh_noise_m)
    if errors.mesh_noise_m == 0.0:
        if friction_k == 1.0 and mass_k == 1.0:
            return stone, Pose()
        return stone.with_physics(stone.mass_kg * mass_k, stone.friction * friction_k), Pose()
    normals = np.asarray(stone.mesh.vertex_normals)
    vertices = stone.vertices + normals * bumps(stone.vertices)[:, None]
    mesh = trimesh.Trimesh(vertices, stone.faces, process=False)
    parts = []
    for part in stone.parts:
        outward = part - part.mean(axis=0)
        outward /= np.linalg.norm(outward, axis=1, keepdims=True) + 1e-12
        parts.append(part + outward * bumps(part)[:, None])
    volume = float(mesh.volume)
    centre = np.asarray(mesh.center_mass, dtype=float)
    moments, axes = np.linalg.eigh(np.asarray(mesh.moment_inertia, dtype=float))
    # The model's frame is principal (ascending moments): keep each axis pointing its way.
    for k in range(3):
        if axes[k, k] < 0:
            axes[:, k] = -axes[:, k]
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    mass = stone.mass_kg * (volume / stone.volume_m3) * mass_k
    copy = Stone(
        id=stone.id,
        vertices=(vertices - centre) @ axes,
        faces=stone.faces,
        mass_kg=float(mass),
        inertia_kg_m2=tuple(float(m) for m in moments * (mass / volume)),
        friction=float(stone.friction * friction_k),
        parts=tuple((p - centre) @ axes for p in parts),
        source=None,
    )
    return copy, Pose.from_arrays(centre, Rotation.from_matrix(axes).as_quat())


@dataclass(frozen=True)
class StepDraws:
    """One placement's pose errors: detection (stone frame) and grasp/placement (world)."""

    detection: Pose
    placement_translation_m: tuple[float, float, float]
    placement_rotvec_rad: tuple[float, float, float]


def draw_step(errors: ErrorModel, rng: np.random.Generator) -> StepDraws:
    """The pose errors of one placement (always the same number of draws from ``rng``)."""
    t_det = rng.normal(0.0, 1.0, 3)
    r_det = rng.normal(0.0, 1.0, 3)
    pick = rng.random()
    t_pl = rng.normal(0.0, 1.0, 3) * errors.placement_translation_sd_m
    r_pl = rng.normal(0.0, 1.0, 3) * np.radians(errors.placement_rotation_sd_deg)
    if errors.detection == "gaussian":
        t_det = t_det * errors.detection_translation_sd_m
        r_det = r_det * np.radians(errors.detection_rotation_sd_deg)
    elif errors.detection == "empirical":
        t, r = errors.detection_samples[int(pick * len(errors.detection_samples))]
        t_det, r_det = np.array(t), np.array(r)
    else:
        t_det, r_det = np.zeros(3), np.zeros(3)
    detection = Pose.from_arrays(t_det, Rotation.from_rotvec(r_det).as_quat())
    return StepDraws(detection, tuple(float(v) for v in t_pl), tuple(float(v) for v in r_pl))


def executed_pose(intended: Pose, draws: StepDraws) -> Pose:
    """Where the stone's (model) frame lands when the robot aims it at ``intended``: ``P E^-1``,
    then the placement error about the CoM in the world frame."""
    believed = intended.multiply(draws.detection.inverse())
    rot = Rotation.from_rotvec(draws.placement_rotvec_rad) * believed.rotation
    return Pose.from_rotation(believed.p + np.array(draws.placement_translation_m), rot)
