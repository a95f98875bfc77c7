"""The orientations Algorithm 1 releases a stone in (:mod:`drystack.feasible`): samplers
``(rng, stone, n, config) -> n rotations of the stone frame``, uniform, lying flat, or on the
stone's resting faces."""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from drystack.geometry import random_rotations
from drystack.stones import Stone

if TYPE_CHECKING:
    from drystack.feasible_config import FeasibleConfig


# ---------------------------------------------------------------------------------------------
# Orientation samplers: (rng, stone, n) -> n rotations of the stone frame


def sample_uniform(
    rng: np.random.Generator, stone: Stone, n: int, config: FeasibleConfig
) -> Rotation:
    """Uniform on SO(3), as in the paper."""
    return random_rotations(rng, n)


def sample_flat(rng: np.random.Generator, stone: Stone, n: int, config: FeasibleConfig) -> Rotation:
    """Thinnest extent vertical (either way up), a yaw, and a small random tilt.

    The axes are ranked by extent, not inertia: near-cubes otherwise stand on edge (DESIGN.md).
    The yaw turns the stone's longest axis to ``flat_yaw_deg`` +- ``flat_yaw_spread_deg``
    (uniform), either way round; a spread of 180 deg is a uniform yaw. A wall lays its stones
    along its length this way, as masons lay stretchers.
    """
    extent = stone.vertices.max(axis=0) - stone.vertices.min(axis=0)
    thin = int(np.argmin(extent))
    up = np.zeros(3)
    up[thin] = 1.0
    flips = rng.random(n) < 0.5
    spread = np.radians(min(config.flat_yaw_spread_deg, 180.0))
    yaw = (
        np.radians(config.flat_yaw_deg)
        + rng.uniform(-spread, spread, n)
        + np.pi * (rng.random(n) < 0.5)
    )

    tilt_axis = rng.uniform(0, 2 * np.pi, n)
    tilt = np.radians(config.flat_tilt_deg) * np.abs(rng.normal(size=n))
    base = Rotation.align_vectors([[0, 0, 1]], [up])[0]
    flip = Rotation.from_rotvec(np.outer(flips * np.pi, [1.0, 0.0, 0.0]))
    yaw_r = Rotation.from_euler("z", yaw[:, None])
    tilt_r = Rotation.from_rotvec(
        np.stack([np.cos(tilt_axis), np.sin(tilt_axis), np.zeros(n)], axis=1) * tilt[:, None]
    )
    return tilt_r * yaw_r * flip * base


def resting_orientations(stone: Stone) -> tuple[Rotation, np.ndarray]:
    """The stone's stable resting orientations on a plane and their probabilities (trimesh's
    quasi-static analysis of its convex hull about the CoM), most likely first."""
    import trimesh

    cached = _RESTING.get(stone.content_hash)
    if cached is None:
        hull = trimesh.convex.convex_hull(np.vstack(stone.parts))
        transforms, probs = trimesh.poses.compute_stable_poses(
            hull, center_mass=np.zeros(3), n_samples=1, threshold=0.0
        )
        probs = np.asarray(probs, dtype=float)
        cached = (Rotation.from_matrix(np.asarray(transforms)[:, :3, :3]), probs / probs.sum())
        _RESTING[stone.content_hash] = cached
    return cached


_RESTING: dict[str, tuple[Rotation, np.ndarray]] = {}


def sample_resting(
    rng: np.random.Generator, stone: Stone, n: int, config: FeasibleConfig
) -> Rotation:
    """A resting orientation of the stone's hull (drawn by its probability), then a yaw as in
    :func:`sample_flat`: the stone arrives on a face it can lie on."""
    rests, probs = resting_orientations(stone)
    pick = rng.choice(len(probs), size=n, p=probs)
    spread = np.radians(min(config.flat_yaw_spread_deg, 180.0))
    yaw = (
        np.radians(config.flat_yaw_deg)
        + rng.uniform(-spread, spread, n)
        + np.pi * (rng.random(n) < 0.5)
    )
    return Rotation.from_euler("z", yaw[:, None]) * rests[pick]


SAMPLERS: dict[str, Callable[[np.random.Generator, Stone, int, FeasibleConfig], Rotation]] = {
    "uniform": sample_uniform,
    "flat": sample_flat,
    "resting": sample_resting,
}
