"""Towers (Section 4.2.1 of the paper): each new stone on top of the previous one.

Per placement, Algorithm 3: a random remaining stone, its feasible poses (Algorithm 1) released
over a small square centred on the top stone's CoM, kept when they continue the tower (the stone
touches the top stone and not the ground: DESIGN.md's acceptance rule for towers), the policy's
choice among them, and the commit check of the wall planner (the whole tower must then stand
``commit_seconds`` with no stone moving more than ``commit_tolerance_m``; else another pose of
the set is tried); else another stone, up to ``max_trials``. The tower stops when a placement
finds no pose (``no_feasible_pose``), when every chosen pose failed the commit check
(``unstable``), at ``max_stones``, or when the stones run out.

For the weighted cost, the chosen pose is refined as Furrer et al. do, by gradient descent on
the cost "through the simulator": :func:`local_pose_search`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
from scipy.spatial.transform import Rotation

from drystack import __version__
from drystack.commit import Check, CommitContext, PlanVerifies, Stand, commit_drop, tower_checks
from drystack.errors import DrystackError
from drystack.feasible import (
    FeasibleConfig,
    FeasiblePose,
    at_engine_rate,
    evaluate_starts,
    feasible_poses,
    place,
    release_pose,
)
from drystack.features import Features, pose_features
from drystack.geometry import translation_distance
from drystack.physics import PhysicsConfig, World
from drystack.plan import Plan, Step
from drystack.policies import (
    Candidate,
    CostPolicy,
    LookaheadPolicy,
    LookaheadTowerFilter,
    PlacementContext,
    Policy,
    RobustTowerFilter,
    TowerFilter,
)
from drystack.records import SETTINGS_FORMAT, to_record
from drystack.stones import Stone, check_stone_order
from drystack.support import SupportConfig
from drystack.targets import PlacedStone, Tower

if TYPE_CHECKING:
    from drystack.parallel import CandidatePool

Progress = Callable[[int, int, str], None]

STOP_REASONS = ("no_feasible_pose", "unstable", "unverified", "max_stones", "out_of_stones")
"""Why a tower's planning stopped: no trial stone of the last placement had a pose that
continues the tower; every chosen pose failed the commit check; every chosen pose passed it
but the plan with it did not verify (``verify_commit_s``); the tower reached its
``max_stones``; no stone was left."""


@dataclass(frozen=True)
class LocalSearchConfig:
    """Furrer et al.'s local pose search, by finite differences through the simulator.

    The variables are the release pose's offsets in x and y (m) and yaw (rad) from the chosen
    candidate's release pose. Each evaluation releases the stone there (its height set by the
    feasible test's clearance rule) and runs the feasible test on it from the same saved state;
    a pose that fails the test or does not continue the tower costs infinity. Per iteration the
    gradient is taken by forward differences of ``fd_step_m`` / ``fd_step_rad`` (backward where
    forward fails), then a step of ``move_m`` / ``move_rad`` along the normalised descent
    direction, halved up to ``backtracks`` times until the cost falls. The best pose seen is
    kept; it is never worse than the candidate it started from.
    """

    iterations: int = 3
    """Gradient steps of the local search."""
    fd_step_m: float = 0.002
    """Finite-difference step in x and y, m."""
    fd_step_rad: float = 0.05
    """Finite-difference step in yaw, rad."""
    move_m: float = 0.003
    """Length of a descent step in x and y, m."""
    move_rad: float = 0.08
    """Length of a descent step in yaw, rad."""
    backtracks: int = 2
    """Times a step is halved until the cost falls."""


@dataclass(frozen=True)
class LookaheadConfig:
    """The look-ahead of :class:`~drystack.policies.LookaheadPolicy` (beyond the paper).

    Per trial stone, at most ``candidates`` of its poses that continue the tower (drawn at
    random when there are more) are each placed in a copy of the world built from the
    structure's state (:meth:`~drystack.physics.World.from_snapshot`); the tower must stand
    there for the commit check's time and tolerance; then ``probe_stones`` of the other
    remaining stones (the same ones, with the same random draws, for every candidate of the
    trial) are released over the footprint centred on it, ``orientations_per_position`` each
    per position, and the poses that continue the tower on it are counted.
    """

    candidates: int = 6
    """Poses per trial stone that are looked ahead from (drawn at random if more)."""
    probe_stones: int = 2
    """Other remaining stones released on each such pose."""
    orientations_per_position: int = 2
    """Orientations per release position of each probe stone."""


@dataclass(frozen=True)
class TowerConfig:
    """Tower planner settings; units in the names. ``max_trials`` is Algorithm 3's maximum
    number of stones tried per placement. ``stone_order``: which stones those are, ``random``
    (Algorithm 3) or ``broad-first`` (beyond the paper: the remaining stones of the largest
    footprint, largest times middle extent, as a mason builds a pillar broad stones first).
    ``verify_commit_s`` > 0 (beyond the paper; 0: off): a stone is kept only if the plan so far
    stands that long, within ``verify_tolerance_m``, when rebuilt from its file's poses alone,
    as ``drystack verify`` and the tower experiment's height rebuild it."""

    feasible: FeasibleConfig = field(
        default_factory=lambda: FeasibleConfig(sampler="flat", orientations_per_position=6)
    )
    """Algorithm 1's settings."""
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    """The engine's settings."""
    max_trials: int = 5
    """Stones tried per placement (Algorithm 3)."""
    commit_seconds: float = 2.0
    """How long the tower must stand after a placement to commit it, s."""
    commit_tolerance_m: float = 0.003
    """Most any stone may move in that stand, m."""
    fresh_stand_s: float = 0.0
    """Stand in a world rebuilt from the stones' state to commit, s (0: off)."""
    max_commits: int = 3
    """Poses of a placement tried against the commit checks."""
    local_search: LocalSearchConfig = field(default_factory=LocalSearchConfig)
    """Furrer et al.'s local pose search (the ``proposed`` method's)."""
    lookahead: LookaheadConfig = field(default_factory=LookaheadConfig)
    """The ``lookahead`` method's look-ahead."""
    stone_order: str = "random"
    """Stones a placement tries: ``random`` (Algorithm 3) or ``broad-first`` (broadest)."""
    verify_commit_s: float = 0.0
    """Stand the plan so far, rebuilt from its poses, must pass to commit, s (0: off)."""
    verify_tolerance_m: float = 0.01
    """Most a stone may move in that stand, m."""
    support: SupportConfig = field(default_factory=SupportConfig)
    """How the support polygon is measured."""

    def __post_init__(self):
        check_stone_order(self.stone_order)

    def at_rate(self, hz: float) -> TowerConfig:
        """These settings with the engine stepped at ``hz`` a second (240 by default): the
        timestep 1/``hz``, and the feasible test's step counts scaled so that each lasts as long
        as before (the settings in seconds stay as they are)."""
        return at_engine_rate(self, hz)

    def to_json(self) -> dict:
        """The settings as a plan records them: ``planner``, ``format`` and the fields that
        differ from the defaults (:func:`~drystack.records.to_record`)."""
        return {"planner": "tower", "format": SETTINGS_FORMAT, **to_record(self)}


METHOD_PLANNER: dict[str, dict] = {
    "broad-filter": {"stone_order": "broad-first", "verify_commit_s": 5.0},
    "broad-lean": {"stone_order": "broad-first", "verify_commit_s": 5.0},
    "broad-robust": {"stone_order": "broad-first", "verify_commit_s": 5.0},
    "broad-area": {"stone_order": "broad-first", "verify_commit_s": 5.0},
    "broad-lookahead": {"stone_order": "broad-first", "verify_commit_s": 5.0},
    "broad-lookahead-verified": {"stone_order": "broad-first", "verify_commit_s": 5.0},
}
"""Planner settings that are part of a tower method (beyond the paper): ``broad-filter`` tries
the broadest stones first and keeps a stone only if the plan so far verifies (5 s, as the tower
experiment measures heights). They override the experiment's settings for that method."""


def method_config(method: str, config: TowerConfig) -> TowerConfig:
    """``config`` with the planner settings of ``method`` (:data:`METHOD_PLANNER`)."""
    return replace(config, **METHOD_PLANNER.get(method, {}))


def local_pose_search(
    world: World,
    stone: Stone,
    start: Candidate,
    cost: Callable[[Features], float],
    evaluate: Callable[[FeasiblePose], Candidate | None],
    feasible: FeasibleConfig,
    config: LocalSearchConfig = LocalSearchConfig(),
) -> tuple[Candidate, dict]:
    """Refine a chosen candidate by gradient descent on ``cost`` through the simulator (see
    :class:`LocalSearchConfig`). ``evaluate`` turns a feasible pose into a candidate, or None
    when it does not continue the structure. Leaves the world as it found it (the stone parked).

    Returns:
        the best candidate seen and a trace: evaluations (drops), the cost before and after.
    """
    f0 = cost(start.features)
    trace = {"evaluations": 0, "cost_before": f0, "cost_after": f0, "improved": False}
    if config.iterations < 1 or not np.isfinite(f0):
        return start, trace
    origin = start.pose.start
    scale = np.array([config.fd_step_m, config.fd_step_m, config.fd_step_rad])
    move = np.array([config.move_m, config.move_m, config.move_rad]) / scale

    def drop(u: np.ndarray) -> tuple[float, Candidate | None]:
        d = u * scale
        rot = Rotation.from_euler("z", d[2]) * origin.rotation
        release = release_pose(world, stone, origin.p[:2] + d[:2], rot, feasible.clearance_m)
        run = evaluate_starts(world, stone, [release], feasible)
        trace["evaluations"] += 1
        cand = evaluate(run.poses[0]) if run.poses else None
        return (np.inf, None) if cand is None else (cost(cand.features), cand)

    u, f, best = np.zeros(3), f0, start
    for _ in range(config.iterations):
        g = np.zeros(3)
        for k in range(3):
            e = np.eye(3)[k]
            fk, _ = drop(u + e)
            if np.isfinite(fk):
                g[k] = fk - f
            else:
                fb, _ = drop(u - e)
                g[k] = f - fb if np.isfinite(fb) else 0.0
        norm = float(np.linalg.norm(g))
        if norm == 0.0:
            break
        step = move * (-g / norm)
        for _ in range(config.backtracks + 1):
            fn, cn = drop(u + step)
            if cn is not None and fn < f:
                u, f, best = u + step, fn, cn
                break
            step = step / 2
        else:
            break
    trace["cost_after"] = f
    trace["improved"] = bool(f < f0)
    return best, trace


def commit(
    world: World, stone: Stone, chosen: FeasiblePose, placed: list[int], config: TowerConfig
) -> bool:
    """Place ``stone`` at ``chosen`` (an exact replay of its drop), let the whole structure
    stand ``commit_seconds`` and keep it if no stone moved more than ``commit_tolerance_m``
    (with ``fresh_stand_s`` > 0, also not while it stands that long in a world rebuilt from the
    stones' state, :meth:`~drystack.physics.World.stands_rebuilt`); else restore the structure
    and report False (the checks of :func:`~drystack.commit.tower_checks` less the plan's
    verify)."""
    checks = [c for c in tower_checks(config) if not isinstance(c, PlanVerifies)]
    failure = commit_drop(
        world, stone, chosen, config.feasible, placed, checks, physics=config.physics
    )
    return failure is None


class TowerPlanner:
    """Plans a :class:`~drystack.targets.Tower` from a stone set, one stone on another."""

    def __init__(
        self,
        stones: list[Stone],
        tower: Tower = Tower(),
        policy: Policy | None = None,
        config: TowerConfig = TowerConfig(),
        seed: int = 0,
        progress: Progress | None = None,
        pool: CandidatePool | None = None,
        checks: list[Check] | None = None,
    ):
        if not stones:
            raise DrystackError("a tower needs at least one stone")
        ids = [s.id for s in stones]
        if len(set(ids)) != len(ids):
            raise DrystackError("two stones share an id; stone ids must be unique")
        self.stones = list(stones)
        self.tower = tower
        self.policy = policy or TowerFilter()
        self.config = config
        self.seed = int(seed)
        self.progress = progress
        self.pool = pool
        self.checks = tower_checks(config) if checks is None else list(checks)
        self.rng = np.random.default_rng(self.seed)
        self._mass = {s.id: s.mass_kg for s in self.stones}
        self.steps: list[Step] = []  # the plan so far (plan() starts them afresh)
        self.placed: list[PlacedStone] = []

    def plan(self) -> Plan:
        t0 = time.perf_counter()
        self.records: list[dict] = []
        self.steps, self.placed = [], []
        with World(self.config.physics) as world:
            self.world = world
            for s in self.stones:  # every body up front, so replays see the same world
                world.body(s)
            self.remaining = list(self.stones)
            while True:
                if len(self.steps) >= self.tower.max_stones:
                    stop = "max_stones"
                    break
                if not self.remaining:
                    stop = "out_of_stones"
                    break
                self._report(f"stone {len(self.steps) + 1}")
                stop = self._place(len(self.steps))
                if stop is not None:
                    break
            self._report("done")
            top = max(
                (
                    float(world.pose(p.body).apply(world.stone_of(p.body).vertices)[:, 2].max())
                    for p in self.placed
                ),
                default=0.0,
            )
            drift = [
                translation_distance(st.pose, world.pose(world.body_of(st.stone)))
                for st in self.steps
            ]
        seconds = time.perf_counter() - t0
        trials = [t for r in self.records for t in r["trials"]]
        searches = [t["local_search"] for t in trials if t.get("local_search")]
        metrics = {
            "stones_placed": len(self.steps),
            "stop_reason": stop,
            "stones_per_course": [1] * len(self.steps),
            "height_m": top,
            "planning_seconds": seconds,
            "seconds_per_stone": seconds / max(1, len(self.steps)),
            "trials": len(trials),
            "candidates": sum(t["candidates"] for t in trials),
            "feasible": sum(t["feasible"] for t in trials),
            "in_target": sum(t["in_target"] for t in trials),
            "unstable_commits": sum(t["unstable"] for t in trials),
            "unverified_commits": sum(t.get("unverified", 0) for t in trials),
            "local_search_drops": sum(s["evaluations"] for s in searches),
            "local_search_improved": sum(s["improved"] for s in searches),
            "max_settling_m": max(drift, default=0.0),
            "placements": self.records,
        }
        parameters = {
            "policy": self.policy.name,
            "planner": self.config.to_json(),
            "drystack": __version__,
        }
        if isinstance(self.policy, CostPolicy):
            parameters["cost_weights"] = dict(self.policy.weights)
            parameters["local_search"] = self.policy.local_search
        return Plan(
            target=self.tower.to_json(),
            stones={s.id: s for s in self.stones},
            steps=list(self.steps),
            seed=self.seed,
            parameters=parameters,
            metrics=metrics,
            unplaced=[s.id for s in self.remaining],
        )

    def _report(self, what: str) -> None:
        if self.progress is not None:
            total = min(self.tower.max_stones, len(self.stones))
            self.progress(len(self.steps), total, what)

    def _top(self) -> PlacedStone | None:
        """The top stone, its record brought up to date (placed stones settle a little)."""
        if not self.placed:
            return None
        p = self.placed[-1]
        return placed_stone(self.world, p.body, p.course)

    def _candidate(self, stone: Stone, fp: FeasiblePose, top: PlacedStone | None):
        world = self.world
        if not self.tower.admits(fp, top, world.ground):
            return None
        feats = pose_features(
            stone,
            fp,
            ground=world.ground,
            placed_com={p.body: np.array(p.com) for p in self.placed},
            previous_com=self.tower.base if top is None else np.array(top.com),
            support=self.config.support,
            world=world,
        )
        if "lean" not in getattr(self.policy, "filters", ()):
            return Candidate(fp, feats, True)
        lean = tower_lean(
            [*(p.com for p in self.placed), feats.com],
            [*(self._mass[p.stone_id] for p in self.placed), stone.mass_kg],
            [*(s.features["support_centroid"] for s in self.steps), feats.support_centroid],
        )
        return Candidate(fp, feats, True, lean_m=lean)

    def _shake_survivors(self, stone: Stone, candidates: list[Candidate], level: int):
        """The candidates, with ``shake_m`` measured for (at most ``policy.candidates`` of) those
        the filter keeps (see :class:`~drystack.policies.RobustTowerFilter`)."""
        from drystack.verify import shake

        policy = self.policy
        idx, _ = policy.survivors(candidates)
        rng = np.random.default_rng(self.rng.integers(2**63))
        if len(idx) > policy.candidates:
            idx = np.sort(rng.choice(idx, policy.candidates, replace=False))
        stones = {s.id: s for s in self.stones}
        out = list(candidates)
        for i in idx:
            step = Step(stone=stone.id, pose=candidates[i].pose.pose, course=level, role="tower")
            plan = Plan(self.tower.to_json(), stones, [*self.steps, step], 0)
            moved = max(
                shake(
                    plan,
                    policy.amplitude_m,
                    policy.frequency_hz,
                    policy.seconds,
                    direction,
                    self.config.verify_tolerance_m,
                    self.config.physics,
                ).max_displacement_m
                for direction in ("across", "along")
            )
            out[i] = replace(candidates[i], shake_m=moved)
        return out

    def _look_ahead(self, stone: Stone, candidates: list[Candidate], level: int):
        """The candidates, those looked at scored (``future``; see :class:`LookaheadConfig`):
        any of them, or with a :class:`~drystack.policies.LookaheadTowerFilter` those its
        filter keeps."""
        cfg, world = self.config.lookahead, self.world
        if not candidates:
            return candidates
        rng = np.random.default_rng(self.rng.integers(2**63))
        look = np.arange(len(candidates))
        if isinstance(self.policy, LookaheadTowerFilter):
            look = np.asarray(self.policy.survivors(candidates)[0], dtype=int)
        if len(look) > cfg.candidates:
            look = np.sort(rng.choice(look, cfg.candidates, replace=False))
        others = [s for s in self.remaining if s is not stone]
        probes = [others[i] for i in rng.permutation(len(others))[: cfg.probe_stones]]
        probe_seed = int(rng.integers(2**63))
        probe_config = replace(
            self.config.feasible, orientations_per_position=cfg.orientations_per_position
        )
        snapshot = world.snapshot()  # the copies start alike; this world is not touched
        stones = {s.id: s for s in self.stones}
        out = list(candidates)
        for i in look:
            with World.from_snapshot(snapshot, stones, self.config.physics) as copy:
                out[i] = replace(
                    candidates[i],
                    future=self._future(
                        copy, stone, candidates[i], probes, probe_config, probe_seed, level
                    ),
                )
        return out

    def _future(
        self,
        copy: World,
        stone: Stone,
        cand: Candidate,
        probes: list[Stone],
        probe_config: FeasibleConfig,
        probe_seed: int,
        level: int,
    ) -> int:
        """Poses the ``probes`` find on the stone placed at ``cand`` in ``copy``; -1 when the
        tower does not stand with it there."""
        config = self.config
        place(copy, stone, cand.pose, config.feasible)
        body = copy.body(stone)
        bodies = [*(p.body for p in self.placed), body]
        stand = Stand(config.commit_seconds, config.commit_tolerance_m)
        if stand.failure(CommitContext(copy, body, bodies, config.physics)) is not None:
            return -1
        # the verify rebuilds the plan in a world of its own: checked second, as it costs more
        if getattr(self.policy, "verified", False) and not self._verifies(stone, cand, level):
            return -1
        top = placed_stone(copy, body, level)
        region = self.tower.region(top.com[:2])
        found = 0
        for k, probe in enumerate(probes):
            run = feasible_poses(
                copy, probe, region, probe_config, np.random.default_rng([probe_seed, k])
            )
            found += sum(self.tower.admits(fp, top, copy.ground) for fp in run.poses)
        return found

    def _verifies(self, stone: Stone, cand: Candidate, level: int) -> bool:
        """Whether the plan so far with ``stone`` at ``cand`` stands, rebuilt from its poses
        alone, as the commit check's verify (``verify_commit_s``) judges it; True when off."""
        if self.config.verify_commit_s <= 0:
            return True
        step = Step(stone=stone.id, pose=cand.pose.pose, course=level, role="tower")
        return self._plan_verifies(step)

    def _plan_with(self, step: Step) -> Plan:
        """The plan so far with ``step`` added, to rebuild."""
        return Plan(self.tower.to_json(), {s.id: s for s in self.stones}, [*self.steps, step], 0)

    def _plan_verifies(self, step: Step) -> bool:
        """Whether the plan so far with ``step`` added stands ``verify_commit_s``, within
        ``verify_tolerance_m``, rebuilt from its poses alone
        (:class:`~drystack.commit.PlanVerifies`)."""
        config = self.config
        check = PlanVerifies(config.verify_commit_s, config.verify_tolerance_m)
        return check.holds(self._plan_with(step), config.physics)

    # -- Algorithm 3 --------------------------------------------------------------------------

    def _place(self, level: int) -> str | None:
        """Place the next stone; None when placed, else why the tower stops."""
        world, config = self.world, self.config
        top = self._top()
        region = self.tower.region(None if top is None else top.com[:2])
        context = PlacementContext(role="tower", course=level)
        record = {"level": level, "placed": None, "trials": []}
        self.records.append(record)
        lookahead = isinstance(self.policy, (LookaheadPolicy, LookaheadTowerFilter))
        deferred = []
        order = [self.remaining[i] for i in self.rng.permutation(len(self.remaining))]
        if config.stone_order == "broad-first":
            order.sort(key=lambda s: -s.footprint_m2)
        order = order[: config.max_trials]
        for trial, stone in enumerate(order, start=1):
            run_rng = np.random.default_rng(self.rng.integers(2**63))
            run = feasible_poses(world, stone, region, config.feasible, run_rng, pool=self.pool)
            candidates = [
                c for c in (self._candidate(stone, fp, top) for fp in run.poses) if c is not None
            ]
            if lookahead:
                candidates = self._look_ahead(stone, candidates, level)
            if isinstance(self.policy, RobustTowerFilter):
                candidates = self._shake_survivors(stone, candidates, level)
            decision = self.policy.choose(candidates, context, self.rng)
            trace = {
                "stone": stone.id,
                "candidates": run.tried,
                "feasible": len(run.poses),
                "in_target": len(candidates),
                "sizes": decision.sizes,
                "outcomes": dict(run.reasons),
                "unstable": 0,
            }
            record["trials"].append(trace)
            attempt = (trial, stone, run, candidates, decision, trace)
            if (
                lookahead
                and decision.index is not None
                and candidates[decision.index].future == 0
                and trial < len(order)
            ):
                # beyond the paper: no next stone found a pose on it; try another stone first
                # and come back to this one if none does better
                trace["deferred"] = True
                deferred.append(attempt)
                continue
            if self._commit_choice(level, top, context, *attempt):
                return None
        for attempt in deferred:
            if self._commit_choice(level, top, context, *attempt):
                return None
        failures = {k for t in record["trials"] for k in ("unstable", "unverified") if t.get(k)}
        if "unstable" in failures:
            return "unstable"
        return "unverified" if failures else "no_feasible_pose"

    def _commit(self, stone: Stone, chosen: Candidate, step: Step) -> str | None:
        """Replay the chosen drop and keep the stone if it passes the planner's commit checks
        (:func:`~drystack.commit.tower_checks` of its settings, or the ``checks`` it was given:
        the tower stands, and with ``verify_commit_s`` > 0 the plan with ``step`` added stands
        that long when rebuilt from its poses alone, as :func:`~drystack.verify.verify`
        rebuilds it); else the structure is put back. None when the stone is kept, else why
        not: ``unstable`` (the stand) or ``unverified``."""
        config = self.config
        return commit_drop(
            self.world,
            stone,
            chosen.pose,
            config.feasible,
            [p.body for p in self.placed],
            self.checks,
            physics=config.physics,
            plan=lambda: self._plan_with(step),
        )

    def _commit_choice(
        self, level, top, context, trial, stone, run, candidates, decision, trace
    ) -> bool:
        """Commit the policy's choice, or its next ones when the tower does not stand with it
        (up to ``max_commits``); whether the stone was placed."""
        world, config = self.world, self.config
        search = isinstance(self.policy, CostPolicy) and self.policy.local_search
        pool = list(candidates)
        for _ in range(config.max_commits):
            if decision.index is None:
                return False
            chosen = pool[decision.index]
            if search:
                chosen, trace["local_search"] = local_pose_search(
                    world,
                    stone,
                    chosen,
                    self.policy.cost,
                    lambda fp, s=stone, t=top: self._candidate(s, fp, t),
                    config.feasible,
                    config.local_search,
                )
            step = Step(
                stone=stone.id,
                pose=chosen.pose.pose,
                course=level,
                role="tower",
                filter_sizes=decision.sizes,
                features=chosen.features.to_json(),
                trial=trial,
                candidates=run.tried,
            )
            failed = self._commit(stone, chosen, step)
            if failed is None:
                self.placed.append(placed_stone(world, world.body(stone), level))
                self.remaining.remove(stone)
                self.steps.append(step)
                self.records[-1]["placed"] = stone.id
                return True
            # It passed the feasible test but the tower did not stand (or was not verified):
            # choose again.
            trace[failed] = trace.get(failed, 0) + 1
            pool.pop(decision.index)
            decision = self.policy.choose(pool, context, self.rng)
        return False


def tower_lean(coms, masses, centroids) -> float:
    """How far a tower leans, m: over its stones k (bottom first), the largest horizontal
    distance from the CoM of stone k and all above it to the centroid of stone k's support
    patch (:attr:`~drystack.features.Features.support_centroid`). A stack stands while each
    such CoM is over its bed; the smaller this is, the farther every bed is from tipping.

    Args:
        coms: (n, 3) the stones' CoMs, m; masses: (n,) kg; centroids: (n, 3) m.
    """
    c = np.asarray(coms, dtype=float)[:, :2]
    m = np.asarray(masses, dtype=float)
    above = np.cumsum((m[:, None] * c)[::-1], axis=0)[::-1] / np.cumsum(m[::-1])[::-1, None]
    return float(np.max(np.linalg.norm(above - np.asarray(centroids, dtype=float)[:, :2], axis=1)))


def placed_stone(world: World, body: int, level: int) -> PlacedStone:
    """The tower's record of the stone ``body`` where it is now, at ``level``."""
    return PlacedStone.at(body, world.stone_of(body), world.pose(body), level, "tower")


def plan_tower(
    stones: list[Stone],
    tower: Tower = Tower(),
    policy: Policy | None = None,
    config: TowerConfig = TowerConfig(),
    seed: int = 0,
    progress: Progress | None = None,
    pool: CandidatePool | None = None,
    checks: list[Check] | None = None,
) -> Plan:
    """Plan a tower; see :class:`TowerPlanner` (and :func:`drystack.planner.plan_wall` for
    ``pool`` and ``checks``)."""
    return TowerPlanner(stones, tower, policy, config, seed, progress, pool, checks).plan()


def verified_height(
    plan: Plan,
    seconds: float = 5.0,
    tolerance_m: float = 0.01,
    physics: PhysicsConfig = PhysicsConfig(),
) -> int:
    """The number of the plan's first stones that stand when rebuilt from the plan alone in a
    fresh world (:func:`drystack.verify.verify`, with the engine settings it was planned
    with): the whole tower if it stands, else the tallest part of it, from the bottom, that
    does."""
    from drystack.verify import verify

    for n in range(len(plan.steps), 0, -1):
        if verify(replace(plan, steps=plan.steps[:n]), seconds, tolerance_m, physics).passed:
            return n
    return 0
