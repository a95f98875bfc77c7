"""The physics world: one PyBullet client per :class:`World`, no module-level state.

Facts measured here shape it (DESIGN.md): with ``deterministicOverlappingPairs=1`` PyBullet is
bit-for-bit repeatable, also after ``restoreState``; ``removeBody`` leaks, so bodies are reused
(parked out of the way when not in use); mesh files are cached by path inside a client, so
collision files are named by their content hash; and PyBullet prints from C, so its output is
kept off the user's terminal.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from types import ModuleType

import numpy as np

from drystack.fileio import atomic_write_text, cache_dir, quiet_c_stdout
from drystack.geometry import Pose, translation_distance
from drystack.stones import Stone

_PB: ModuleType | None = None


def pybullet() -> ModuleType:
    """The pybullet module, imported without its build-time banner."""
    global _PB
    if _PB is None:
        with quiet_c_stdout():
            _PB = importlib.import_module("pybullet")
    return _PB


@dataclass(frozen=True)
class PhysicsConfig:
    """Engine settings. PyBullet multiplies two bodies' friction values, so each body gets the
    square root of its coefficient: two stones of friction 0.7 then meet with 0.7. What
    ``friction_anchor`` was measured to do: ``docs/speed.md``, "Settings and what they were
    measured to do (PhysicsConfig)"."""

    timestep_s: float = 1.0 / 240.0
    """Engine timestep, s (1/240: 240 Hz)."""
    gravity_m_s2: float = 9.81
    """Gravity's acceleration, m/s^2."""
    solver_iterations: int = 50
    """Iterations of the engine's contact solver per step."""
    ground_friction: float = 0.7
    """Friction coefficient of the ground against a stone (stones' own: the stones')."""
    restitution: float = 0.0
    """Restitution of every body (0: no bounce)."""
    rolling_friction: float = 0.0
    """Rolling friction coefficient of every body."""
    spinning_friction: float = 0.0
    """Spinning friction coefficient of every body."""
    friction_anchor: bool = False
    """Keep each contact's friction anchor, so stones held by static friction do not creep."""

    LIMITS = {
        "positive": ("timestep_s", "gravity_m_s2", "solver_iterations"),
        "non_negative": ("ground_friction", "restitution", "rolling_friction", "spinning_friction"),
    }
    """The limits of recorded engine settings (:func:`~drystack.records.from_json`)."""

    def to_json(self) -> dict:
        """The settings as a dict; ``friction_anchor`` only when on, so that the record of
        settings made before it existed (and the cache names hashed from it) stays the same."""
        d = asdict(self)
        if not d["friction_anchor"]:
            del d["friction_anchor"]
        return d


@dataclass(frozen=True)
class Contact:
    """One contact point of a body with ``other``.

    ``point`` (3,) is on this body, ``point_other`` (3,) on the other, ``normal`` (3,) unit from
    the other body toward this one, ``distance_m`` negative when penetrating.
    """

    other: int
    point: tuple[float, float, float]
    point_other: tuple[float, float, float]
    normal: tuple[float, float, float]
    distance_m: float
    normal_force_n: float


@dataclass(frozen=True)
class Snapshot:
    """The state of a world's stone bodies, in creation order: per body (stone id, content
    hash, position, quaternion xyzw, linear velocity, angular velocity, static), as the engine
    holds them, so that a world rebuilt from it starts exactly where this one is."""

    rows: tuple[tuple, ...]


def engine_friction(coefficient: float) -> float:
    """The per-body value that makes PyBullet's product of two bodies' values their geometric mean."""
    return float(np.sqrt(coefficient))


PARK_ORIGIN_M = np.array([1000.0, 1000.0, 10.0])
_PARK_ORIGIN = tuple(float(v) for v in PARK_ORIGIN_M)
PARK_SPACING_M = 1.0


def collision_file(stone: Stone) -> Path:
    """An OBJ file with one object per convex part; PyBullet loads it as a compound of hulls."""
    path = cache_dir("collision") / f"{stone.content_hash}.obj"
    if not path.exists():
        lines = []
        offset = 1
        for k, part in enumerate(stone.parts):
            from scipy.spatial import ConvexHull

            hull = ConvexHull(part)
            lines.append(f"o part{k}")
            lines += [f"v {x:.9f} {y:.9f} {z:.9f}" for x, y, z in part]
            lines += [f"f {a + offset} {b + offset} {c + offset}" for a, b, c in hull.simplices]
            offset += len(part)
        atomic_write_text(path, "\n".join(lines) + "\n")
    return path


class World:
    """A PyBullet world (DIRECT mode) with a ground plane at z = 0 and stones.

    Use it as a context manager, or call :meth:`close`. Body ids are PyBullet's.
    """

    def __init__(self, config: PhysicsConfig = PhysicsConfig(), ground: bool = True):
        pb = pybullet()
        self.pb = pb
        self.config = config
        with quiet_c_stdout():
            self.client = pb.connect(pb.DIRECT)
        self._has_ground = ground
        self._refreshed: tuple[Snapshot, Snapshot] | None = None  # (from, after)
        self._setup()

    def _setup(self) -> None:
        """An empty simulation: engine settings, gravity and the ground."""
        pb, c, config = self.pb, self.client, self.config
        pb.resetSimulation(physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=config.timestep_s,
            numSolverIterations=config.solver_iterations,
            deterministicOverlappingPairs=1,
            physicsClientId=c,
        )
        pb.setGravity(0, 0, -config.gravity_m_s2, physicsClientId=c)
        self.ground: int | None = None
        if self._has_ground:
            shape = pb.createCollisionShape(pb.GEOM_PLANE, physicsClientId=c)
            self.ground = pb.createMultiBody(0, shape, physicsClientId=c)
            pb.changeDynamics(
                self.ground,
                -1,
                lateralFriction=engine_friction(config.ground_friction),
                restitution=config.restitution,
                physicsClientId=c,
            )
        self._stones: dict[int, Stone] = {}
        self._body_of: dict[str, int] = {}
        self._static: dict[int, bool] = {}
        self._shapes: dict[str, int] = {}

    # -- life cycle -----------------------------------------------------------------------

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        if self.client is not None and self.client >= 0:
            try:
                with quiet_c_stdout():
                    self.pb.disconnect(physicsClientId=self.client)
            except Exception:
                pass
            self.client = -1

    def __del__(self):
        self.close()

    def snapshot(self) -> Snapshot:
        """Every stone body's state, in creation order (see :class:`Snapshot`)."""
        pb, c = self.pb, self.client
        rows = []
        for b, stone in self._stones.items():
            p, q = pb.getBasePositionAndOrientation(b, physicsClientId=c)
            v, w = pb.getBaseVelocity(b, physicsClientId=c)
            rows.append((stone.id, stone.content_hash, p, q, v, w, self._static[b]))
        return Snapshot(tuple(rows))

    def refresh(self) -> Snapshot:
        """Rebuild the simulation from scratch with every stone where it is, moving as it moves.

        What the engine carries from step to step beyond the bodies' poses and velocities
        (contact manifolds with their warm-start impulses, the broadphase's history) is dropped,
        so what follows depends on the stones' state alone: a world refreshed from a
        :meth:`snapshot` and one built from it by :meth:`from_snapshot`, in this process or
        another, step alike, bit for bit. Body ids stay the same; saved states are lost.
        Returns the snapshot S it was rebuilt from: the world is now what
        ``World.from_snapshot(S, ...)`` builds. A world whose stones are in the same state
        as right after its last refresh (poses, velocities and static flags alike; e.g. after
        a run of candidates restored the structure) is left as it is and the same S returned.
        """
        if self.pb.getNumBodies(physicsClientId=self.client) != len(self._stones) + (
            self.ground is not None
        ):
            raise RuntimeError("refresh() needs a world of stones only")
        snap = self.snapshot()
        if self._refreshed is not None and snap == self._refreshed[1]:
            # Nothing moved since the last refresh (a run of candidates restores the structure
            # exactly): rebuilding again would only round the orientations once more.
            return self._refreshed[0]
        stones = list(self._stones.values())
        self._setup()
        for stone in stones:
            self.body(stone)
        self._apply(snap)
        self._refreshed = (snap, self.snapshot())
        return snap

    @classmethod
    def from_snapshot(
        cls, snapshot: Snapshot, stones: dict[str, Stone], config: PhysicsConfig = PhysicsConfig()
    ) -> World:
        """A new world whose stones (``stones`` by id) are in the state of ``snapshot``: the
        world :meth:`refresh` makes of the world the snapshot was taken of. (Refreshing it again
        is not a no-op: the engine may round a quaternion it is given by an ulp.)"""
        world = cls(config)
        try:
            for sid, content_hash, *_ in snapshot.rows:
                stone = stones[sid]
                if stone.content_hash != content_hash:
                    raise ValueError(f"stone '{sid}' differs from the one in the snapshot")
                world.body(stone)
            world._apply(snapshot)
        except BaseException:
            world.close()
            raise
        return world

    def restore(self, snapshot: Snapshot) -> None:
        """Every stone back in its state in ``snapshot``, a :meth:`snapshot` of this world
        (poses, velocities, static flags; what the engine carries beyond them is not restored:
        :meth:`refresh` drops it)."""
        self._apply(snapshot)

    def _apply(self, snapshot: Snapshot) -> None:
        pb, c = self.pb, self.client
        for (sid, _, p, q, v, w, static), b in zip(snapshot.rows, self._stones):
            if self._stones[b].id != sid:
                raise ValueError("the snapshot's stones are not this world's, in its order")
            self.set_static(b, static)
            pb.resetBasePositionAndOrientation(b, p, q, physicsClientId=c)
            pb.resetBaseVelocity(b, v, w, physicsClientId=c)

    # -- bodies ---------------------------------------------------------------------------

    def body(self, stone: Stone) -> int:
        """The body of ``stone``, created the first time (parked and static) and reused after."""
        b = self._body_of.get(stone.id)
        if b is not None:
            if self._stones[b].content_hash != stone.content_hash:
                raise ValueError(f"another stone with id '{stone.id}' is already in this world")
            self._stones[b] = stone  # friction or mass may differ; applied when made dynamic
            return b
        pb, c = self.pb, self.client
        shape = self._shapes.get(stone.content_hash)
        if shape is None:
            with quiet_c_stdout():
                # SAT features give face-on-face contacts their full manifold (4 points at
                # once; without them a box on a box keeps 1 point) and drop the ~1 mm margin gap.
                shape = pb.createCollisionShape(
                    pb.GEOM_MESH,
                    fileName=str(collision_file(stone)),
                    flags=pb.URDF_INITIALIZE_SAT_FEATURES,
                    physicsClientId=c,
                )

            self._shapes[stone.content_hash] = shape
        park = self._park_pose(len(self._body_of))
        with quiet_c_stdout():
            b = pb.createMultiBody(
                baseMass=0.0,
                baseCollisionShapeIndex=shape,
                basePosition=park.position,
                baseOrientation=park.quat_xyzw,
                physicsClientId=c,
            )
        pb.changeDynamics(
            b,
            -1,
            lateralFriction=engine_friction(stone.friction),
            restitution=self.config.restitution,
            rollingFriction=self.config.rolling_friction,
            spinningFriction=self.config.spinning_friction,
            activationState=pb.ACTIVATION_STATE_DISABLE_SLEEPING,
            frictionAnchor=int(self.config.friction_anchor),
            physicsClientId=c,
        )
        self._stones[b] = stone
        self._body_of[stone.id] = b
        self._static[b] = True
        return b

    def add_stone(self, stone: Stone, pose: Pose, static: bool = False) -> int:
        """Put ``stone`` at ``pose`` (its CoM frame in the world), at rest; returns its body."""
        b = self.body(stone)
        self.set_static(b, static)
        self.set_pose(b, pose)
        return b

    def stone_of(self, body: int) -> Stone:
        return self._stones[body]

    def body_of(self, stone_id: str) -> int | None:
        return self._body_of.get(stone_id)

    @property
    def stone_bodies(self) -> dict[int, Stone]:
        """Every stone body created in this world (placed or parked)."""
        return dict(self._stones)

    def is_static(self, body: int) -> bool:
        return self._static[body]

    def set_static(self, body: int, static: bool) -> None:
        """Make a stone static (infinite mass, at rest) or dynamic with its true mass and
        inertia."""
        if self._static.get(body) == static:
            return
        stone = self._stones[body]
        if static:
            self.pb.changeDynamics(body, -1, mass=0.0, physicsClientId=self.client)
            # Bullet keeps a static body's velocity and moves it by it, step after step: a
            # stone toppling when frozen went on turning, 70 deg in a candidate's settling
            self.zero_velocity(body)
        else:
            # Mass and inertia in one call: createMultiBody's inertia is a bounding-box guess.
            self.pb.changeDynamics(
                body,
                -1,
                mass=stone.mass_kg,
                localInertiaDiagonal=list(stone.inertia_kg_m2),
                lateralFriction=engine_friction(stone.friction),
                physicsClientId=self.client,
            )
        self._static[body] = static

    def set_dynamic_only(self, bodies: frozenset[int] | None) -> None:
        """Make the placed stones in ``bodies`` dynamic, moving as they moved, and every other
        placed stone static, at rest; ``None`` makes them all dynamic.

        Every placed stone is switched to static and then, if in ``bodies``, back to dynamic, in
        creation order, whatever its state was. Switching only those that differ made a
        candidate's outcome depend on the candidates before it (a wall plan's replay diverged);
        so did re-sending "static" to a stone already static. Our reading: a real switch
        re-inserts the body into Bullet's collision world, whose insertion order orders the
        contact pairs, and a switch to the state a body is in does nothing.
        """
        placed = self.placed()
        if bodies is None:
            bodies = frozenset(placed)
        # a switch to static stops a stone; those that end dynamic go on as they moved
        moving = {b: self.velocity(b) for b in placed if b in bodies}
        # Make every stone dynamic first, so that each one really changes state when switched
        # to static, in creation order.
        for b in placed:
            self.set_static(b, False)
        for b in placed:
            self.set_static(b, True)
        for b in placed:
            if b in bodies:
                self.set_static(b, False)
        for b, (v, w) in moving.items():
            self.pb.resetBaseVelocity(b, v.tolist(), w.tolist(), physicsClientId=self.client)

    def aabb(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """The body's axis-aligned bounding box in the world, (min, max), m."""
        lo, hi = self.pb.getAABB(body, -1, physicsClientId=self.client)
        return np.asarray(lo), np.asarray(hi)

    def _park_pose(self, index: int) -> Pose:
        return Pose.from_arrays(PARK_ORIGIN_M + [PARK_SPACING_M * index, 0.0, 0.0], [0, 0, 0, 1])

    def park(self, body: int) -> None:
        """Move a stone out of the way (static, far from the origin) so it can be reused later."""
        index = list(self._body_of.values()).index(body)
        self.set_static(body, True)
        self.set_pose(body, self._park_pose(index))

    def is_parked(self, body: int) -> bool:
        p, _ = self.pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return math.dist(p, _PARK_ORIGIN) < 500.0

    def placed(self) -> list[int]:
        """Stone bodies that are in the scene (not parked), in creation order."""
        return [b for b in self._stones if not self.is_parked(b)]

    # -- state ----------------------------------------------------------------------------

    def set_pose(self, body: int, pose: Pose, zero_velocity: bool = True) -> None:
        self.pb.resetBasePositionAndOrientation(
            body, pose.position, pose.quat_xyzw, physicsClientId=self.client
        )
        if zero_velocity:
            self.pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def pose(self, body: int) -> Pose:
        p, q = self.pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return Pose.from_arrays(p, q)

    def velocity(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """(linear m/s, angular rad/s), each (3,), in the world frame."""
        v, w = self.pb.getBaseVelocity(body, physicsClientId=self.client)
        return np.array(v), np.array(w)

    def speeds(self, body: int) -> tuple[float, float]:
        """(linear m/s, angular rad/s): the magnitudes of :meth:`velocity`, in plain floats."""
        v, w = self.pb.getBaseVelocity(body, physicsClientId=self.client)
        return math.hypot(*v), math.hypot(*w)

    def zero_velocity(self, body: int) -> None:
        self.pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=self.client)

    def kinetic_energy(self, body: int) -> float:
        """Translational plus rotational kinetic energy, J."""
        stone = self._stones[body]
        v, w = self.velocity(body)
        rot = self.pose(body).rotation
        w_local = rot.inv().apply(w)
        return float(
            0.5 * stone.mass_kg * v @ v + 0.5 * np.sum(np.asarray(stone.inertia_kg_m2) * w_local**2)
        )

    def push(self, body: int, force_n, point_m) -> None:
        """Apply ``force_n`` (3,), N, at the world point ``point_m`` (3,) during the next step
        only (the engine clears external forces after each step)."""
        self.pb.applyExternalForce(
            body, -1, list(force_n), list(point_m), self.pb.WORLD_FRAME, physicsClientId=self.client
        )

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.pb.stepSimulation(physicsClientId=self.client)

    def save_state(self) -> int:
        return self.pb.saveState(physicsClientId=self.client)

    def restore_state(self, state: int) -> None:
        self.pb.restoreState(stateId=state, physicsClientId=self.client)

    def remove_state(self, state: int) -> None:
        self.pb.removeState(state, physicsClientId=self.client)

    # -- queries --------------------------------------------------------------------------

    def contacts(self, body: int, other: int | None = None) -> list[Contact]:
        """Contact points of ``body`` (with ``other`` only, if given) after the last step."""
        kw = {"bodyA": body, "physicsClientId": self.client}
        if other is not None:
            kw["bodyB"] = other
        out = []
        for cp in self.pb.getContactPoints(**kw):
            out.append(Contact(cp[2], cp[5], cp[6], cp[7], cp[8], cp[9]))
        return out

    def near(self, body: int, within_m: float) -> set[int]:
        """Bodies closer than ``within_m`` to ``body`` (the ground included), from the shapes
        alone: unlike the contact points (:meth:`contacts`), it needs no step since
        the last change."""
        pb, c = self.pb, self.client
        lo, hi = pb.getAABB(body, -1, physicsClientId=c)
        grow = np.full(3, within_m)
        overlapping = pb.getOverlappingObjects(
            list(np.asarray(lo) - grow), list(np.asarray(hi) + grow), physicsClientId=c
        )
        others = sorted({o for o, _ in overlapping or ()} - {body})
        return {o for o in others if pb.getClosestPoints(body, o, within_m, physicsClientId=c)}

    def stands_rebuilt(
        self,
        bodies: list[int],
        seconds: float,
        tolerance_m: float,
        allowance: dict[int, float] | None = None,
    ) -> bool:
        """Whether ``bodies`` hold still (within ``tolerance_m``, plus ``allowance``: see
        :meth:`held_still`) for ``seconds`` in a copy of this world built from its stones'
        state alone (:meth:`from_snapshot`, as :meth:`refresh` rebuilds it): without the
        engine's contact warm start, a stone balanced only with it topples. This world is left
        as it is."""
        stones = {s.id: s for s in self._stones.values()}
        moves = rebuilt_moves(self.snapshot(), stones, self.config, bodies, seconds)
        return within(moves, tolerance_m, allowance)

    def held_still(
        self,
        poses: dict[int, Pose],
        tolerance_m: float,
        allowance: dict[int, float] | None = None,
    ) -> bool:
        """Whether every body of ``poses`` ({body: pose then}) is within ``tolerance_m`` of it,
        or with ``allowance`` ({body: m}) within ``tolerance_m`` plus the body's allowance."""
        return within(self.moves(poses), tolerance_m, allowance)

    def moves(self, poses: dict[int, Pose]) -> dict[int, float]:
        """How far (m) each body of ``poses`` ({body: pose then}) is from it."""
        return {b: translation_distance(p, self.pose(b)) for b, p in poses.items()}

    def heights(self, xy: np.ndarray, top_m: float = 5.0) -> np.ndarray:
        """Height of the first surface hit by a vertical ray down at each (x, y), m; 0 on bare
        ground (or below it where there is no ground).

        Args:
            xy: (n, 2) positions.
        Returns:
            (n,) heights.
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        out = np.zeros(len(xy))
        batch = (
            self.pb.MAX_RAY_INTERSECTION_BATCH_SIZE
            if hasattr(self.pb, "MAX_RAY_INTERSECTION_BATCH_SIZE")
            else 16384
        )
        for start in range(0, len(xy), batch):
            chunk = xy[start : start + batch]
            src = np.hstack([chunk, np.full((len(chunk), 1), top_m)])
            dst = np.hstack([chunk, np.full((len(chunk), 1), -1.0)])
            hits = self.pb.rayTestBatch(src.tolist(), dst.tolist(), physicsClientId=self.client)
            for k, h in enumerate(hits):
                out[start + k] = h[3][2] if h[0] >= 0 else 0.0
        return out


def within(
    moves: dict[int, float], tolerance_m: float, allowance: dict[int, float] | None = None
) -> bool:
    """Whether every body of ``moves`` ({body: m moved}) moved no more than ``tolerance_m``,
    with ``allowance`` ({body: m}) no more than ``tolerance_m`` plus the body's allowance."""
    allowance = allowance or {}  # adding 0.0 leaves the tolerance as it is
    return all(m <= tolerance_m + allowance.get(b, 0.0) for b, m in moves.items())


def rebuilt_moves(
    snapshot: Snapshot,
    stones: dict[str, Stone],
    config: PhysicsConfig,
    bodies: list[int],
    seconds: float,
) -> dict[int, float]:
    """How far (m) each of ``bodies`` moves standing ``seconds`` in a world built from
    ``snapshot`` (:meth:`World.from_snapshot`), in this process or another alike."""
    with World.from_snapshot(snapshot, stones, config) as copy:
        start = {b: copy.pose(b) for b in bodies}
        copy.step(int(round(seconds / config.timestep_s)))
        return copy.moves(start)
