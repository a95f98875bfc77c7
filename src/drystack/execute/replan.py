"""The closed loop (beyond the paper, its future work): the structure observed and rebuilt in a
*belief* world, the planned pose kept where it is a success there, else the placement
re-planned there (see :mod:`drystack.execute` and :class:`~drystack.execute.config.ReplanConfig`)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.spatial.transform import Rotation

from drystack.commit import Check, CommitContext, first_failure, replan_checks
from drystack.execute.config import ExecutionConfig, ReplanConfig
from drystack.execute.simulate import judge, lift_clear, settle
from drystack.feasible import FeasibleConfig, FeasiblePose, evaluate_starts, place, release_pose
from drystack.features import pose_features
from drystack.geometry import Pose
from drystack.physics import PhysicsConfig, World
from drystack.plan import Plan, Step
from drystack.policies import Candidate, PlacementContext, TowerFilter, WallFilter
from drystack.records import check_format, from_json
from drystack.support import SupportConfig
from drystack.targets import PlacedStone, Tower, Wall

# ---------------------------------------------------------------------------------------------
# Closed loop: the belief world and the re-planned placement


def _feasible_config(plan: Plan) -> FeasibleConfig:
    """The plan's own feasible-test settings (``parameters.planner.feasible``), else its
    planner's defaults.

    Raises:
        DrystackError: the recorded settings name an unknown field or hold a value not of its
            field's type (one line, naming it).
    """
    return _recorded(plan, "feasible", FeasibleConfig)


def _support_config(plan: Plan) -> SupportConfig:
    """The plan's own support-polygon settings (``parameters.planner.support``), else its
    planner's defaults.

    Raises:
        DrystackError: the recorded settings name an unknown field, a method or surface
            drystack does not have, or a value not of its field's type (one line, naming it).
    """
    return _recorded(plan, "support", SupportConfig)


def _recorded(plan: Plan, key: str, cls):
    """The settings ``parameters.planner.<key>`` of ``plan``, read over its planner's defaults
    for them: a record of :data:`~drystack.records.SETTINGS_FORMAT` 2 holds only the fields that
    differ from those (the greedy planner's or the towers'); an older one holds every field,
    read over ``cls``'s."""
    from drystack.planner_config import PlannerConfig
    from drystack.towers import TowerConfig

    planner = plan.parameters.get("planner") if isinstance(plan.parameters, dict) else None
    if not isinstance(planner, dict):
        return cls()
    check_format(planner.get("format"), "parameters.planner.format")
    owner = {"greedy": PlannerConfig, "tower": TowerConfig}.get(planner.get("planner"))
    base = getattr(owner(), key) if planner.get("format") and owner is not None else cls()
    if key not in planner:
        return base
    return from_json(base, planner[key], f"parameters.planner.{key}")


def target_of(plan: Plan) -> Wall | Tower | None:
    """The plan's target as an object (None for a target drystack does not know)."""
    t = dict(plan.target or {})
    kind = t.pop("type", None)
    cls = {"wall": Wall, "tower": Tower}.get(kind)
    if cls is None:
        return None
    known = {f.name for f in fields(cls)}
    if cls is Wall:
        # a plan written before tight joints existed was planned with stones released by their
        # CoM: re-planning it must not lay its stones tight
        t.setdefault("joint_m", None)
    try:
        return cls(**{k: v for k, v in t.items() if k in known})
    except (TypeError, ValueError):
        return cls()


@dataclass
class _Built:
    """A stone in the execution world: its body, the real stone's offset, its plan step."""

    body: int
    offset: Pose
    step: Step
    intended: Pose


class _Replanner:
    """Re-plans one placement against the observed structure (see the module's docstring)."""

    def __init__(
        self,
        plan: Plan,
        config: ReplanConfig,
        physics: PhysicsConfig,
        checks: list[Check] | None = None,
    ):
        self.plan = plan
        self.config = config
        self.physics = physics
        self.checks = replan_checks(config) if checks is None else list(checks)
        self.feasible = _feasible_config(plan)
        self.support = _support_config(plan)
        self.target = target_of(plan)
        planner = plan.parameters.get("planner", {}) if plan.parameters else {}
        self.flat_tol = np.radians(float(planner.get("flat_tolerance_deg", 5.0)))
        self.max_slope = np.radians(float(planner.get("max_top_slope_deg", 15.0)))

    def replan(
        self,
        step: Step,
        observed: list[tuple[Step, Pose]],
        rng: np.random.Generator,
    ) -> tuple[Pose | None, int]:
        """The re-planned pose of ``step``'s stone on the ``observed`` structure (the placed
        steps and their observed poses, in order), and how many candidates were dropped."""
        tried = 0
        for scale in (1.0, self.config.widen_factor):
            found, n = self._search(step, observed, rng, scale)
            tried += n
            if found is not None:
                return found, tried
        return None, tried

    def keeps(
        self,
        step: Step,
        observed: list[tuple[Step, Pose]],
        config: ExecutionConfig,
        release_height_m: float,
    ) -> bool:
        """Whether ``step``'s stone, placed at its planned pose on the ``observed`` structure as
        the execution places it (released ``release_height_m`` above it, raised clear, let
        settle), is a success there by :func:`classify` (see :class:`ReplanConfig`,
        ``keep_planned``)."""
        stone = self.plan.stones[step.stone]
        with World(self.physics) as world:
            bodies = self._rebuild(world, observed)
            before = {b: world.pose(b) for b in bodies}
            p = step.pose
            body = world.add_stone(
                stone, Pose.from_arrays(p.p + [0.0, 0.0, release_height_m], p.quat_xyzw)
            )
            lift_clear(world, body, bodies, config)
            settle(world, [*bodies, body], config)
            return judge(world, body, p, before, config)[0] == "success"

    def _search(self, step, observed, rng, scale: float) -> tuple[Pose | None, int]:
        cfg = self.config
        half, pitch = cfg.half_size_m * scale, cfg.grid_step_m * scale
        stone = self.plan.stones[step.stone]
        with World(self.physics) as world:
            bodies = self._rebuild(world, observed)
            body = world.body(stone)
            planned_of = {s.stone: s.pose for s, _ in observed}
            now = {s.stone: world.pose(b) for (s, _), b in zip(observed, bodies)}
            centre = step.pose.p[:2] + self._shift(step, observed, planned_of, now)
            n = int(np.floor(2 * half / pitch + 1e-9)) + 1
            axis = np.linspace(-half, half, n) if n > 1 else np.zeros(1)
            grid = [centre + np.array([dx, dy]) for dx in axis for dy in axis]
            rotations = [
                Rotation.from_euler("z", np.radians(d * scale)) * step.pose.rotation
                for d in cfg.yaw_offsets_deg
            ]
            starts = [
                release_pose(world, stone, xy, r, self.feasible.clearance_m)
                for xy in grid
                for r in rotations
            ]
            placed = self._placed_records(world, observed, bodies)
            poses = evaluate_starts(world, stone, starts, self.feasible).poses
            state = world.save_state()
            try:
                candidates, context, policy = self._candidates(world, stone, step, poses, placed)
                pool = list(candidates)
                decision = policy.choose(pool, context, rng)
                for _ in range(cfg.max_commits):
                    if decision.index is None:
                        break
                    chosen = pool[decision.index]
                    if self._stands(world, state, body, bodies, chosen.pose):
                        return chosen.pose.pose, len(starts)
                    pool.pop(decision.index)
                    decision = policy.choose(pool, context, rng)
                return None, len(starts)
            finally:
                world.remove_state(state)

    def _rebuild(self, world: World, observed: list[tuple[Step, Pose]]) -> list[int]:
        """The observed structure from the planner's stone models: each stone added at its
        observed pose (raised clear of what is below), the whole let settle."""
        for s in self.plan.stones.values():
            world.body(s)
        bodies: list[int] = []
        lift_cfg = ExecutionConfig(physics=self.physics)
        for st, pose in observed:
            b = world.add_stone(self.plan.stones[st.stone], pose)
            lift_clear(world, b, bodies, lift_cfg)
            bodies.append(b)
        world.step(int(round(self.config.belief_settle_s / self.physics.timestep_s)))
        return bodies

    def _shift(self, step, observed, planned_of, now) -> np.ndarray:
        """Median horizontal displacement (now - planned) of the stones within
        ``support_radius_m`` of the planned position and below it."""
        moves = [
            (now[s.stone].p - planned_of[s.stone].p)[:2]
            for s, _ in observed
            if s.pose.p[2] < step.pose.p[2]
            and np.linalg.norm(s.pose.p[:2] - step.pose.p[:2]) <= self.config.support_radius_m
        ]
        return np.median(np.array(moves), axis=0) if moves else np.zeros(2)

    def _placed_records(self, world, observed, bodies) -> dict[int, PlacedStone]:
        out = {}
        for (st, _), b in zip(observed, bodies):
            out[b] = PlacedStone.at(b, world.stone_of(b), world.pose(b), st.course, st.role)
        return out

    def _candidates(self, world, stone, step, poses, placed):
        placed_com = {b: np.array(p.com) for b, p in placed.items()}
        last = list(placed.values())[-1] if placed else None
        target = self.target
        out = []
        if isinstance(target, Tower):
            for fp in poses:
                if not target.admits(fp, last, world.ground):
                    continue
                feats = pose_features(
                    stone,
                    fp,
                    ground=world.ground,
                    placed_com=placed_com,
                    previous_com=target.base if last is None else np.array(last.com),
                    support=self.support,
                    world=world,
                )
                out.append(Candidate(fp, feats, True))
            return out, PlacementContext(role="tower", course=step.course), TowerFilter()
        wall = target if isinstance(target, Wall) else Wall()
        hull = np.vstack(stone.parts)
        course = [p for p in placed.values() if p.course == step.course]
        for fp in poses:
            world_hull = fp.pose.apply(hull)
            if not wall.admits(fp, world_hull, step.course, placed, world.ground):
                continue
            x = fp.pose.position[0]
            left = max((p for p in course if p.com[0] < x), key=lambda p: p.com[0], default=None)
            right = min((p for p in course if p.com[0] >= x), key=lambda p: p.com[0], default=None)
            feats = pose_features(
                stone,
                fp,
                ground=world.ground,
                placed_com=placed_com,
                previous_com=None if last is None else np.array(last.com),
                left_com=None if left is None else np.array(left.com),
                right_com=None if right is None else np.array(right.com),
                support=self.support,
                world=world,
            )
            inward = wall.top_is_inward(
                feats.top_normal,
                feats.top_slope_rad,
                feats.com,
                step.role,
                self.flat_tol,
                self.max_slope,
            )
            out.append(Candidate(fp, feats, inward))
        context = PlacementContext(
            role=step.role,
            course=step.course,
            corner_heights_m=tuple(p.com[2] for p in course if p.role == "corner"),
        )
        return out, context, WallFilter()

    def _stands(self, world, state, body, bodies, fp: FeasiblePose) -> bool:
        """Replay the chosen drop and run the re-planned placement's commit checks
        (:func:`~drystack.commit.replan_checks`: the structure stands ``commit_s``, no stone
        moving more than ``commit_tolerance_m``); whether it passes them. Leaves the world in
        ``state``."""
        try:
            world.restore_state(state)
            place(world, world.stone_of(body), fp, self.feasible)  # an exact replay
            context = CommitContext(world, body, [*bodies, body], self.physics)
            return first_failure(self.checks, context) is None
        finally:
            world.set_static(body, True)
            world.restore_state(state)
