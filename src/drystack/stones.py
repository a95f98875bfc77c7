"""Stones: irregular rigid bodies with true mass properties, loaded from meshes or manifests.

A :class:`Stone` stores its mesh in its own frame: origin at the centre of mass (Section 3.1 of
the paper) and axes on the principal axes of inertia, x the axis of least inertia (the longest)
and z the axis of most inertia (for a slab, its thickness). PyBullet's own guess of the inertia
(a bounding box, about 2x too large on stones) is never used.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from drystack.decompose import DecompositionConfig, convex_parts
from drystack.errors import DrystackError, DrystackWarning
from drystack.fileio import sha256_bytes
from drystack.geometry import exact_matmul, reduce_hull, symmetric_eigh3

MESH_SUFFIXES = (".obj", ".stl", ".ply")
MANIFEST_NAME = "stones.json"
MANIFEST_FORMAT = "drystack.stones/1"
SHALE_DENSITY_KG_M3 = 2650.0


STONE_ORDERS = ("random", "broad-first")
"""Which stones a placement tries: drawn at random (Algorithm 3), or, beyond the paper, the
broadest first (:attr:`Stone.footprint_m2`), as a mason builds broad stones first."""


def check_stone_order(order: str) -> None:
    if order not in STONE_ORDERS:
        raise ValueError(f"unknown stone order '{order}' (choose from {', '.join(STONE_ORDERS)})")


@dataclass(frozen=True)
class StoneConfig:
    """How meshes become stones.

    ``density_kg_m3`` and ``friction`` are defaults a manifest may override per stone.
    A stone is concave when its volume is below ``convex_solidity`` times its hull's *and* its
    hull stands more than ``concavity_depth_m`` off its surface somewhere; a concave stone is
    decomposed into convex parts, a convex one collides as its hull. (Volume alone cannot tell:
    0.7 mm of roughness takes a 4 cm slab's solidity to ~0.88.) Collision hulls are reduced to
    within ``hull_tolerance_m`` of the true hull. A largest extent outside
    [``min_extent_m``, ``max_extent_m``] is taken as a unit mistake.
    """

    density_kg_m3: float = SHALE_DENSITY_KG_M3
    friction: float = 0.7
    convex_solidity: float = 0.95
    concavity_depth_m: float = 0.005
    hull_tolerance_m: float = 0.0005
    min_extent_m: float = 0.005
    max_extent_m: float = 2.0
    decomposition: DecompositionConfig = field(default_factory=DecompositionConfig)


@dataclass(frozen=True, eq=False)
class Stone:
    """An irregular rigid stone in its own frame (origin at the CoM, principal axes).

    Attributes:
        id: name, unique within a stone set.
        vertices: (n, 3) float, m, in the stone frame.
        faces: (m, 3) int, a closed triangle mesh.
        mass_kg: mass.
        inertia_kg_m2: (3,) principal moments about the CoM, ascending (x, y, z).
        friction: lateral friction coefficient (PyBullet multiplies the two bodies' values).
        parts: convex collision parts, each the (k, 3) vertices of a hull in the stone frame;
            one part (the hull) for a convex stone.
        source: the mesh file it came from, if any.
        file_from_stone: (4, 4) rigid transform from the stone frame to the scaled file frame:
            ``scale * p_file = file_from_stone @ p_stone``.
        scale: factor applied to the file's coordinates to get metres.
        watertight: whether the mesh (after repair) is closed.
    """

    id: str
    vertices: np.ndarray
    faces: np.ndarray
    mass_kg: float
    inertia_kg_m2: tuple[float, float, float]
    friction: float
    parts: tuple[np.ndarray, ...]
    source: str | None = None
    file_from_stone: np.ndarray = field(default_factory=lambda: np.eye(4))
    scale: float = 1.0
    watertight: bool = True

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        """The stone's surface in its own frame."""
        return trimesh.Trimesh(self.vertices, self.faces, process=False)

    @property
    def volume_m3(self) -> float:
        return float(self.mesh.volume)

    @property
    def density_kg_m3(self) -> float:
        return self.mass_kg / self.volume_m3

    @cached_property
    def extents_m(self) -> tuple[float, float, float]:
        """Bounding-box edge lengths along the principal axes, largest first, m."""
        e = self.vertices.max(axis=0) - self.vertices.min(axis=0)
        return tuple(float(v) for v in sorted(e, reverse=True))

    @property
    def footprint_m2(self) -> float:
        """Largest times middle extent, m^2: how broad the stone is lying flat."""
        return self.extents_m[0] * self.extents_m[1]

    @property
    def convex(self) -> bool:
        return len(self.parts) == 1

    @cached_property
    def content_hash(self) -> str:
        """SHA-256 of the mesh and the collision parts (what the physics engine sees)."""
        chunks = [
            np.ascontiguousarray(self.vertices, "<f8").tobytes(),
            np.ascontiguousarray(self.faces, "<i8").tobytes(),
        ]
        chunks += [np.ascontiguousarray(p, "<f8").tobytes() for p in self.parts]
        return sha256_bytes(*chunks)

    def with_physics(self, mass_kg: float | None = None, friction: float | None = None) -> Stone:
        """A copy with another mass (inertia scaled with it) or friction."""
        s = self
        if mass_kg is not None:
            k = mass_kg / self.mass_kg
            s = replace(
                s,
                mass_kg=float(mass_kg),
                inertia_kg_m2=tuple(float(i * k) for i in self.inertia_kg_m2),
            )
        if friction is not None:
            s = replace(s, friction=float(friction))
        return s


# ---------------------------------------------------------------------------------------------
# Loading one mesh


def _read_mesh(path: Path) -> trimesh.Trimesh:
    if not path.exists():
        raise DrystackError(f"{path}: no such file")
    if path.is_dir():
        raise DrystackError(f"{path}: is a folder, not a mesh file")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise DrystackError(
            f"{path}: unsupported mesh format '{path.suffix}' (use OBJ, STL or PLY)"
        )
    try:
        loaded = trimesh.load(path, force="mesh", process=True)
    except Exception as e:  # trimesh raises many kinds on bad files
        reason = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise DrystackError(f"{path}: cannot read the mesh ({reason})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise DrystackError(f"{path}: the file holds no triangles (empty or degenerate mesh)")
    return loaded


def _check_units(path: Path, extent: float, config: StoneConfig, scale: float = 1.0) -> None:
    scaled = f" after scaling by {scale:g}" if scale != 1.0 else ""
    if extent > config.max_extent_m:
        if extent > 20 * config.max_extent_m:
            unit, scale = "millimetres", "0.001"
        else:
            unit, scale = "centimetres", "0.01"
        raise DrystackError(
            f"{path}: largest extent is {extent:.4g} units{scaled}, so the mesh looks like it is in {unit}; "
            f'drystack works in metres: pass --scale {scale} (or set "scale" in stones.json)'
        )
    if extent < config.min_extent_m:
        raise DrystackError(
            f"{path}: largest extent is {extent:.3g} m{scaled}, too small for a stone; "
            "if the mesh is in another unit, pass --scale"
        )


def _make_watertight(path: Path, mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, bool]:
    """Repair what trimesh can; else fall back to the convex hull with a warning."""
    if mesh.is_watertight and mesh.is_winding_consistent:
        return mesh, True
    m = mesh.copy()
    m.merge_vertices()
    m.update_faces(m.nondegenerate_faces())
    m.update_faces(m.unique_faces())
    m.remove_unreferenced_vertices()
    trimesh.repair.fill_holes(m)
    trimesh.repair.fix_normals(m)
    if m.is_watertight and m.is_winding_consistent:
        warnings.warn(
            DrystackWarning(f"{path}: mesh was not watertight; repaired it"), stacklevel=3
        )
        return m, True
    try:
        hull = mesh.convex_hull
    except Exception:  # qhull refuses flat or degenerate point sets
        raise DrystackError(f"{path}: mesh is flat or degenerate (it encloses no volume)") from None
    warnings.warn(
        DrystackWarning(
            f"{path}: mesh is not watertight and could not be repaired; using its convex hull"
        ),
        stacklevel=3,
    )
    return hull, False


def _principal_frame(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(R, centre, moments): rotation whose columns are the principal axes (ascending moments,
    right-handed), the centre of mass, and the moments, for unit density."""
    centre = np.asarray(mesh.center_mass, dtype=float)
    inertia = np.asarray(mesh.moment_inertia, dtype=float)  # about the CoM, density 1
    moments, axes = symmetric_eigh3(inertia)
    # Make each axis point where most of the mass's third moment is, so the frame does not
    # depend on the eigen-solver's sign choice.
    local = exact_matmul(np.asarray(mesh.vertices) - centre, axes)
    for k in range(3):
        if np.sum(local[:, k] * local[:, k] * local[:, k]) < 0:  # not ** (SIMD pow)
            axes[:, k] = -axes[:, k]
    if np.linalg.det(axes) < 0:
        axes[:, 2] = -axes[:, 2]
    return axes, centre, moments


def concavity_depth(mesh: trimesh.Trimesh, samples: int = 4000) -> float:
    """How far the convex hull stands off the surface, m: the 99th percentile, over points
    spread on the hull, of the distance to the nearest point sampled on the mesh."""
    on_mesh, _ = trimesh.sample.sample_surface_even(mesh, samples, seed=0)
    on_hull, _ = trimesh.sample.sample_surface_even(mesh.convex_hull, samples // 2, seed=1)
    d, _ = cKDTree(on_mesh).query(on_hull)
    return float(np.percentile(d, 99))


def is_concave(mesh: trimesh.Trimesh, config: StoneConfig = StoneConfig()) -> bool:
    """Whether a closed mesh needs a convex decomposition (see :class:`StoneConfig`)."""
    if float(mesh.volume) >= config.convex_solidity * float(mesh.convex_hull.volume):
        return False
    return concavity_depth(mesh) > config.concavity_depth_m


def collision_parts(
    vertices: np.ndarray, faces: np.ndarray, config: StoneConfig = StoneConfig()
) -> tuple[np.ndarray, ...]:
    """The convex collision parts of a closed mesh in its own frame: CoACD's when it is concave,
    else its hull; each reduced to within ``config.hull_tolerance_m``."""
    local = trimesh.Trimesh(vertices, faces, process=False)
    if is_concave(local, config):
        parts = convex_parts(vertices, faces, config.decomposition)
    else:
        parts = (np.asarray(local.convex_hull.vertices, dtype=float),)
    return tuple(reduce_hull(p, config.hull_tolerance_m) for p in parts)


def stone_from_mesh(
    mesh: trimesh.Trimesh,
    stone_id: str,
    *,
    source: str | Path | None = None,
    mass_kg: float | None = None,
    density_kg_m3: float | None = None,
    friction: float | None = None,
    scale: float = 1.0,
    config: StoneConfig = StoneConfig(),
) -> Stone:
    """Build a :class:`Stone` from a trimesh in the file's frame (already scaled to metres)."""
    where = Path(source) if source is not None else Path(f"<{stone_id}>")
    extent = float(np.max(mesh.extents))
    _check_units(where, extent, config, scale)
    mesh, watertight = _make_watertight(where, mesh)
    volume = float(mesh.volume)
    if volume < 0:
        mesh.invert()
        volume = -volume
    if not np.isfinite(volume) or volume < 1e-6 * extent**3:
        raise DrystackError(
            f"{where}: mesh has (nearly) zero volume ({volume:.3g} m^3), a degenerate stone"
        )
    density = float(density_kg_m3 if density_kg_m3 is not None else config.density_kg_m3)
    if density <= 0:
        raise DrystackError(f"{where}: density must be positive, got {density}")
    axes, centre, moments_unit = _principal_frame(mesh)
    vertices = exact_matmul(np.asarray(mesh.vertices) - centre, axes)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    mass = float(mass_kg) if mass_kg is not None else density * volume
    if mass <= 0:
        raise DrystackError(f"{where}: mass must be positive, got {mass}")
    # Inertia scales with mass at a fixed shape: I = (m / V) * I_unit_density.
    inertia = tuple(float(v) for v in moments_unit * (mass / volume))
    file_from_stone = np.eye(4)
    file_from_stone[:3, :3] = axes
    file_from_stone[:3, 3] = centre
    if not np.all(np.isfinite(vertices)):
        raise DrystackError(f"{where}: mesh has non-finite coordinates")
    parts = collision_parts(vertices, faces, config)
    return Stone(
        id=stone_id,
        vertices=vertices,
        faces=faces,
        mass_kg=mass,
        inertia_kg_m2=inertia,
        friction=float(friction if friction is not None else config.friction),
        parts=parts,
        source=str(source) if source is not None else None,
        file_from_stone=file_from_stone,
        scale=float(scale),
        watertight=watertight,
    )


def load_stone(
    path: str | Path,
    *,
    stone_id: str | None = None,
    scale: float = 1.0,
    mass_kg: float | None = None,
    density_kg_m3: float | None = None,
    friction: float | None = None,
    config: StoneConfig = StoneConfig(),
) -> Stone:
    """Load an OBJ, STL or PLY mesh as a stone.

    Raises:
        DrystackError: a missing or unreadable file, an empty or degenerate mesh, or a mesh whose
            size says it is not in metres (the message suggests ``--scale``).
    """
    path = Path(path)
    if not (scale > 0 and np.isfinite(scale)):
        raise DrystackError(f"{path}: scale must be a positive number, got {scale}")
    mesh = _read_mesh(path)
    if scale != 1.0:
        mesh.apply_scale(scale)
    return stone_from_mesh(
        mesh,
        stone_id or path.stem,
        source=path,
        mass_kg=mass_kg,
        density_kg_m3=density_kg_m3,
        friction=friction,
        scale=scale,
        config=config,
    )


def obj_text(vertices: np.ndarray, faces: np.ndarray, header: str = "") -> str:
    """A plain OBJ with fixed precision (0.1 um): byte-for-byte reproducible files."""
    lines = [f"# {header}"] if header else []
    lines += [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in np.asarray(vertices)]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in np.asarray(faces)]
    return "\n".join(lines) + "\n"


def stone_in_own_frame(
    mesh: trimesh.Trimesh,
    stone_id: str,
    *,
    mass_kg: float,
    inertia_kg_m2,
    friction: float,
    source: str | Path | None = None,
    config: StoneConfig = StoneConfig(),
) -> Stone:
    """A stone whose mesh is already in its CoM frame (as a plan file stores it), with the given
    physics. The collision parts are derived as :func:`stone_from_mesh` derives them.

    Raises:
        DrystackError: the mesh is open, degenerate, or not centred on its centre of mass.
    """
    where = Path(source) if source is not None else Path(f"<{stone_id}>")
    if not mesh.is_watertight or mesh.volume <= 0:
        raise DrystackError(f"{where}: the stored stone mesh is not a closed solid")
    offset = float(np.linalg.norm(mesh.center_mass))
    if offset > 1e-4:
        raise DrystackError(
            f"{where}: the stored stone mesh is not in its centre-of-mass frame (off by {offset * 1000:.2f} mm)"
        )
    vertices = np.asarray(mesh.vertices, dtype=float)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    parts = collision_parts(vertices, faces, config)
    return Stone(
        id=stone_id,
        vertices=vertices,
        faces=faces,
        mass_kg=float(mass_kg),
        inertia_kg_m2=tuple(float(v) for v in inertia_kg_m2),
        friction=float(friction),
        parts=parts,
        source=str(source) if source is not None else None,
    )


# ---------------------------------------------------------------------------------------------
# Stone sets: a folder of meshes plus an optional manifest


def _manifest_entries(folder: Path) -> list[dict]:
    path = folder / MANIFEST_NAME
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DrystackError(
            f"{path}: not a readable JSON manifest ({e.__class__.__name__}: {e})"
        ) from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        found = data.get("format") if isinstance(data, dict) else None
        raise DrystackError(
            f"{path}: not a drystack stone manifest (format {found!r}, expected {MANIFEST_FORMAT!r})"
        )
    stones = data.get("stones")
    if not isinstance(stones, list) or not stones:
        raise DrystackError(f"{path}: the manifest lists no stones")
    seen = set()
    for i, s in enumerate(stones):
        if not isinstance(s, dict) or "mesh" not in s:
            raise DrystackError(f"{path}: stone #{i} has no 'mesh' field")
        sid = str(s.get("id", Path(s["mesh"]).stem))
        if sid in seen:
            raise DrystackError(f"{path}: stone id '{sid}' appears twice")
        seen.add(sid)
        for key in ("mass", "density", "friction", "scale"):
            if key in s and not (isinstance(s[key], int | float) and s[key] > 0):
                raise DrystackError(
                    f"{path}: stone '{sid}' has a bad '{key}' ({s[key]!r}); it must be a positive number"
                )
    from drystack.schema import validate

    validate(data, MANIFEST_FORMAT, str(path))  # what the checks above do not name
    return stones


def load_stone_set(
    folder: str | Path,
    *,
    scale: float | None = None,
    config: StoneConfig = StoneConfig(),
    progress=None,
) -> list[Stone]:
    """Load every stone of a folder: the manifest's list if there is one, else every mesh file.

    ``scale`` (e.g. from ``--scale``) overrides the manifest's per-stone scale. ``progress`` is
    an optional callable taking (done, total) after each stone.
    """
    folder = Path(folder)
    if not folder.exists():
        raise DrystackError(f"{folder}: no such folder")
    if not folder.is_dir():
        raise DrystackError(f"{folder}: not a folder of stone meshes")
    if (folder / MANIFEST_NAME).exists():
        entries = _manifest_entries(folder)
    else:
        files = sorted(p for p in folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES)
        if not files:
            raise DrystackError(f"{folder}: no mesh files (OBJ, STL or PLY) and no {MANIFEST_NAME}")
        entries = [{"id": p.stem, "mesh": p.name} for p in files]
    stones = []
    for i, e in enumerate(entries):
        stones.append(
            load_stone(
                folder / e["mesh"],
                stone_id=str(e.get("id", Path(e["mesh"]).stem)),
                scale=float(scale if scale is not None else e.get("scale", 1.0)),
                mass_kg=e.get("mass"),
                density_kg_m3=e.get("density"),
                friction=e.get("friction"),
                config=config,
            )
        )
        if progress is not None:
            progress(i + 1, len(entries))
    return stones


def stone_set_summary(stones: list[Stone]) -> dict[str, tuple[float, float]]:
    """Mean and standard deviation of extents (m), mass (kg) and convex parts over a set."""
    ext = np.array([s.extents_m for s in stones])
    mass = np.array([s.mass_kg for s in stones])
    parts = np.array([len(s.parts) for s in stones], dtype=float)
    out = {}
    for k, name in enumerate(("extent_x_m", "extent_y_m", "extent_z_m")):
        out[name] = (
            float(ext[:, k].mean()),
            float(ext[:, k].std(ddof=1)) if len(stones) > 1 else 0.0,
        )
    out["mass_kg"] = (float(mass.mean()), float(mass.std(ddof=1)) if len(stones) > 1 else 0.0)
    out["parts"] = (float(parts.mean()), float(parts.std(ddof=1)) if len(stones) > 1 else 0.0)
    return out
