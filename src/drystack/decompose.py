"""Convex decomposition of concave stones (CoACD), cached on disk by mesh content.

PyBullet collides a dynamic mesh body as its convex hull, so a concave stone would rest on its
hull; a compound of convex parts lets it rest on its real shape (DESIGN.md, measured here).
Each part costs contact work in every step, so the number of parts is capped.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

import numpy as np
import trimesh

from drystack.fileio import atomic_write_bytes, cache_dir, quiet_c_stdout, sha256_bytes


@dataclass(frozen=True)
class DecompositionConfig:
    """CoACD settings. ``threshold`` is CoACD's concavity limit (relative); ``max_parts`` caps
    the number of convex parts (8 parts of a 10 cm lump took 7.6 s here)."""

    threshold: float = 0.1
    max_parts: int = 8
    preprocess_resolution: int = 50
    resolution: int = 2000
    seed: int = 0


def _key(vertices: np.ndarray, faces: np.ndarray, config: DecompositionConfig) -> str:
    v = np.ascontiguousarray(vertices, dtype="<f8")
    f = np.ascontiguousarray(faces, dtype="<i8")
    return sha256_bytes(
        v.tobytes(), f.tobytes(), json.dumps(asdict(config), sort_keys=True).encode()
    )


def convex_parts(
    vertices: np.ndarray, faces: np.ndarray, config: DecompositionConfig = DecompositionConfig()
) -> tuple[np.ndarray, ...]:
    """The convex parts of a closed mesh, each as the (k, 3) vertices of its hull.

    Results are cached in ``cache_dir("coacd")`` under the SHA-256 of the mesh and the settings,
    so a second run on the same stone is immediate.
    """
    key = _key(vertices, faces, config)
    path = cache_dir("coacd") / f"{key}.npz"
    if path.exists():
        try:
            with np.load(path) as data:
                n = int(data["count"])
                return tuple(data[f"part{i}"] for i in range(n))
        except Exception:  # a damaged cache entry is recomputed
            path.unlink(missing_ok=True)
    import coacd

    coacd.set_log_level("error")
    mesh = coacd.Mesh(np.asarray(vertices, dtype=float), np.asarray(faces, dtype=np.int32))
    with quiet_c_stdout():
        result = coacd.run_coacd(
            mesh,
            threshold=config.threshold,
            max_convex_hull=config.max_parts,
            preprocess_resolution=config.preprocess_resolution,
            resolution=config.resolution,
            seed=config.seed,
        )
    parts = []
    for part_vertices, part_faces in result:
        hull = trimesh.Trimesh(part_vertices, part_faces, process=True).convex_hull
        parts.append(np.asarray(hull.vertices, dtype=float))
    import io

    buf = io.BytesIO()
    np.savez(buf, count=len(parts), **{f"part{i}": p for i, p in enumerate(parts)})
    atomic_write_bytes(path, buf.getvalue())
    return tuple(parts)
