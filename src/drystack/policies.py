"""Policies: how one pose is chosen from the feasible set. One interface for the paper's
hierarchical filters and for the baselines.

The wall filter is Section 3.2.2's, in its order: Filter 1 keeps inward-sloping tops; Filter 2
keeps |n . v| >= the mean over X_F1; Filter 3 keeps support areas >= the mean over all stable
poses X_F; Filter 4, for a non-corner stone, keeps CoMs lower than the mean CoM height of the
course's corner stones; Filter 5 keeps interlocking >= the mean over X_F4. A pose is then drawn
at random from X_F5 (or, when the planner levels courses, the one whose top is nearest the
course's line). The size of every set is recorded.

For towers (Section 4.2.1), :class:`TowerFilter` is the paper's tower filter and
:class:`CostPolicy` the baselines of Furrer et al.: a single term of their cost (Eq. 3) or the
weighted sum with the paper's modified last term; :func:`tower_policy` makes one by name.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import asdict, dataclass

import numpy as np

from drystack.feasible import FeasiblePose
from drystack.features import Features


@dataclass(frozen=True)
class Candidate:
    """A feasible pose with its features, the target's verdict on its top slope, where along
    the wall the stone then lies (its x-range, m; None where the target has no length), for
    the tower's look-ahead, how many poses the next stones found on it (``future``; -1: the
    tower did not stand with it; None: not looked ahead), and for towers, how far the tower
    with it leans (``lean_m``, :func:`~drystack.towers.tower_lean`, measured where the policy
    filters on it) and how far its stones moved in a small shake (``shake_m``,
    :class:`RobustTowerFilter`); None: not measured."""

    pose: FeasiblePose
    features: Features
    inward: bool
    x_range_m: tuple[float, float] | None = None
    future: int | None = None
    lean_m: float | None = None
    shake_m: float | None = None


@dataclass(frozen=True)
class PlacementContext:
    """What a policy may know about the placement: role (``corner``/``middle``/``tower``),
    course, the CoM heights (m) of the course's corner stones placed so far, and the height
    (m) the course's tops are levelled to (None: no line; see
    :attr:`~drystack.planner.PlannerConfig.level_courses`), and the gap (x-range, m) the
    stone is to close, if it is the last of its course (None: not known)."""

    role: str
    course: int = 0
    corner_heights_m: tuple[float, ...] = ()
    course_line_m: float | None = None
    closing_gap_m: tuple[float, float] | None = None


@dataclass(frozen=True)
class Decision:
    """The chosen candidate's index (None when the filtered set is empty) and the sizes of the
    successive sets, in order (``X_F`` first)."""

    index: int | None
    sizes: dict[str, int]


class Policy(ABC):
    """Chooses one candidate of a placement, or none."""

    name: str = "policy"

    @abstractmethod
    def choose(
        self, candidates: list[Candidate], context: PlacementContext, rng: np.random.Generator
    ) -> Decision: ...


def at_least_mean(values: np.ndarray, over: np.ndarray | None = None) -> np.ndarray:
    """Mask of ``values >= mean(over)`` (``over`` defaults to ``values``), with a tolerance of
    1e-12 relative so that equal values all pass."""
    ref = float(np.mean(values if over is None else over))
    return values >= ref - 1e-12 * max(1.0, abs(ref))


WALL_FILTERS = ("inward", "thrust", "area", "height", "interlock")
"""The paper's wall filters, Filters 1-5 of Section 3.2.2 in its order: an inward-sloping top,
|n . v| >= the mean, support area >= the mean over all stable poses, a non-corner stone lower than
the course's corners, interlocking >= the mean."""

EXTRA_WALL_FILTERS = ("margin",)
"""Wall filters beyond the paper, which a :class:`WallFilter` applies where its ``filters`` name
them: ``margin``, a support margin (:func:`~drystack.features.support_margin`) at least the mean
over the set before it (a pose with no margin, its support spanning no area, fails). Not among
the planner's defaults: after Filter 3, with the fastest verifying settings of
``benchmarks/speed.py``, four default walls built 4.0 / 3.5 / 2.5 / 1.0 stones per course and two
failed verify (the same walls without it: 4.0 / 4.0 / 2.0 / 0.25, all verifying)."""


class WallFilter(Policy):
    """The paper's hierarchical filter for walls (Filters 1-5 of Section 3.2.2).

    With ``relax`` (beyond the paper), when X_F5 is empty the pose is drawn from the last
    non-empty set of X_F4 ... X_F1 instead of giving the stone up, and ``sizes["relaxed"]``
    says how many of the last filters were dropped. The paper's means leave one or two poses
    in X_F5 on upper courses, or none; a relaxed choice is still a feasible, inward-sloping pose,
    and the planner's commit checks decide whether the structure can keep it.

    ``filters`` (for the ablation): which of :data:`WALL_FILTERS` apply, in what order; each
    that compares with a mean takes it over the set the filter before it left, except the area
    filter, whose mean is over all stable poses as in the paper. ``X_Fk`` is the set after the
    k-th filter applied (the paper's numbering in its order). In another order, ``relax`` may
    fall back to a set that Filter 1 has not yet cut.
    """

    name = "hierarchical"

    def __init__(self, relax: bool = False, filters: tuple[str, ...] = WALL_FILTERS):
        if isinstance(filters, str) or len(set(filters)) != len(filters):
            raise ValueError("filters: a sequence of distinct filter names")
        unknown = set(filters) - set(WALL_FILTERS) - set(EXTRA_WALL_FILTERS)
        if unknown:
            raise ValueError(f"unknown wall filters: {', '.join(sorted(unknown))}")
        self.relax = relax
        self.filters = tuple(filters)
        if relax:
            self.name = "relaxed"

    def choose(self, candidates, context, rng):
        idx = np.arange(len(candidates))
        sizes = {"X_F": len(idx)}
        if len(idx) == 0:
            return Decision(None, sizes)
        levels = []
        f = [c.features for c in candidates]
        all_area = np.array([x.support_area_m2 for x in f])
        for k, name in enumerate(self.filters, start=1):
            if len(idx):
                idx = idx[self._keep(name, idx, candidates, f, all_area, context)]
            sizes[f"X_F{k}"] = len(idx)
            levels.append(idx)
        if len(idx) == 0 and self.relax:
            dropped = next((k for k, s in enumerate(reversed(levels[:-1]), 2) if len(s)), None)
            if dropped is not None:
                idx = levels[-dropped]
                sizes["relaxed"] = dropped - 1
        if len(idx) == 0:
            return Decision(None, sizes)
        if context.course_line_m is not None:
            # beyond the paper: the pose whose top is nearest the course's line, and for the
            # stone closing a course, the one that leaves the narrower joints
            miss = np.abs(np.array([f[i].top_height_m for i in idx]) - context.course_line_m)
            gap = context.closing_gap_m
            if gap is not None and all(candidates[i].x_range_m is not None for i in idx):
                miss += np.array([_widest_joint(candidates[i].x_range_m, gap) for i in idx])
            return Decision(int(idx[np.argmin(miss)]), sizes)
        return Decision(int(idx[rng.integers(len(idx))]), sizes)

    @staticmethod
    def _keep(name, idx, candidates, f, all_area, context) -> np.ndarray:
        """The mask over ``idx`` that the filter ``name`` keeps."""
        if name == "inward":
            # Filter 1: inward-sloping top surface
            return np.array([candidates[i].inward for i in idx], dtype=bool)
        if name == "thrust":  # Filter 2: |n . v| at least the mean over the set before it
            return at_least_mean(np.array([f[i].thrust_alignment for i in idx]))
        if name == "area":  # Filter 3: support area at least the mean over all stable poses
            return at_least_mean(all_area[idx], all_area)
        if name == "height":
            # Filter 4: a non-corner stone lower than the course's corner stones on average
            if context.role == "corner" or not context.corner_heights_m:
                return np.ones(len(idx), dtype=bool)
            limit = float(np.mean(context.corner_heights_m))
            return np.array([f[i].com[2] < limit for i in idx], dtype=bool)
        if name == "margin":  # beyond the paper: support margin at least the mean
            m = np.array([f[i].support_margin_m for i in idx], dtype=float)  # None: nan
            has = ~np.isnan(m)
            keep = np.zeros(len(idx), dtype=bool)
            if has.any():
                keep[has] = at_least_mean(m[has])
            return keep
        # Filter 5: interlocking at least the mean over the set before it
        return at_least_mean(np.array([f[i].interlocking for i in idx], dtype=float))


def _widest_joint(x_range: tuple[float, float], gap: tuple[float, float]) -> float:
    """The wider of the joints (m) a stone lying over ``x_range`` leaves in ``gap``."""
    return max(0.0, x_range[0] - gap[0], gap[1] - x_range[1])


class RandomPolicy(Policy):
    """A random pose of the feasible set (the paper's ``random`` baseline)."""

    name = "random"

    def choose(self, candidates, context, rng):
        sizes = {"X_F": len(candidates)}
        if not candidates:
            return Decision(None, sizes)
        return Decision(int(rng.integers(len(candidates))), sizes)


WALL_POLICIES: dict[str, Callable[[], Policy]] = {
    "hierarchical": WallFilter,
    "relaxed": lambda: WallFilter(relax=True),
    "random": RandomPolicy,
}


# ---------------------------------------------------------------------------------------------
# Towers (Section 4.2.1): the paper's tower filter and the baselines of Furrer et al.


TOWER_FILTERS = ("area", "distance", "slope")
"""The paper's tower filters, in its order: support area >= the mean, distance to the previous
stone <= the mean, top slope <= the mean."""

LEAN_FILTERS = ("area", "lean", "slope")
"""Beyond the paper: the tower filter of ``broad-lean``, the paper's with its distance filter
(the distance to the previous stone's CoM, a local measure) replaced by the lean of the whole
tower with the pose (:func:`~drystack.towers.tower_lean` <= the mean: the stones above every
bed stay centred over it, the classic condition for a stack to stand)."""


class TowerFilter(Policy):
    """The paper's hierarchical filter for towers (Section 4.2.1): "the filter contains contact
    polygon area C, distance r, and top surface slope", each against the mean, as the wall
    filter's are. Filter 1 keeps support areas >= the mean over X_F; Filter 2 keeps distances
    |r| to the previous stone's CoM <= the mean over X_F1; Filter 3 keeps top slopes <= the mean
    over X_F2 (a flatter top for the next stone). A pose is then drawn at random from X_F3.

    ``filters`` (for the ablation): which of :data:`TOWER_FILTERS` apply, in what order; each
    compares with the mean over the set the filter before it left.
    """

    name = "proposed"

    def __init__(self, filters: tuple[str, ...] = TOWER_FILTERS):
        unknown = set(filters) - {*TOWER_FILTERS, *LEAN_FILTERS}
        if unknown:
            raise ValueError(f"unknown tower filters: {', '.join(sorted(unknown))}")
        self.filters = tuple(filters)

    def choose(self, candidates, context, rng):
        idx, sizes = self.survivors(candidates)
        if len(idx) == 0:
            return Decision(None, sizes)
        return Decision(int(idx[rng.integers(len(idx))]), sizes)

    def survivors(self, candidates: list[Candidate]) -> tuple[np.ndarray, dict[str, int]]:
        """The indices of the candidates every filter kept, and the size of each set."""
        idx = np.arange(len(candidates))
        sizes = {"X_F": len(idx)}
        if len(idx) == 0:
            return idx, sizes
        f = [c.features for c in candidates]
        for k, name in enumerate(self.filters, start=1):
            # larger is better for each score, so each filter keeps score >= its mean
            if name == "area":
                score = np.array([f[i].support_area_m2 for i in idx])
            elif name == "distance":
                score = -np.array([_distance(f[i]) for i in idx])
            elif name == "lean":
                score = -np.array([candidates[i].lean_m or 0.0 for i in idx])
            else:
                score = -np.array([f[i].top_slope_rad for i in idx])
            idx = idx[at_least_mean(score)]
            sizes[f"X_F{k}"] = len(idx)
        return idx, sizes


class RobustTowerFilter(TowerFilter):
    """Beyond the paper: the paper's tower filter, then of the poses it keeps, the one whose
    tower stands firmest: the tower planner rebuilds the tower with each of (at most
    ``candidates`` of) them, shakes its base a little (``amplitude_m`` at ``frequency_hz`` for
    ``seconds``, along x and along y, :func:`~drystack.verify.shake`) and records how far its
    stones moved (``Candidate.shake_m``, the larger of the two); the least wins (ties at
    random). A stack that rocks under a small shake is one the next stone's landing topples,
    which is what ends tall block towers (docs/towers.md, "What ends block towers"). Unmeasured
    survivors are chosen only when none was measured."""

    name = "broad-robust"
    candidates = 4
    amplitude_m = 0.002
    frequency_hz = 2.0
    seconds = 2.0

    def choose(self, candidates, context, rng):
        idx, sizes = self.survivors(candidates)
        if len(idx) == 0:
            return Decision(None, sizes)
        scored = [int(i) for i in idx if candidates[i].shake_m is not None]
        sizes["shaken"] = len(scored)
        if not scored:
            return Decision(int(idx[rng.integers(len(idx))]), sizes)
        least = min(candidates[i].shake_m for i in scored)
        best = [i for i in scored if candidates[i].shake_m == least]
        return Decision(best[int(rng.integers(len(best)))] if len(best) > 1 else best[0], sizes)


class AreaTowerFilter(TowerFilter):
    """Beyond the paper: the paper's tower filter, then of the poses it keeps, the one on the
    broadest support (the largest support polygon area; ties at random) instead of one at
    random. The area filter is the one that carries the filter's gain (the ablation,
    ``results/ablation/``). It did not lift block towers: 10.40 stones against broad-filter's
    9.90 on block seed 1 (10 towers each, +0.50, -0.43 to +1.43; ``results/towers-block-design``),
    and 9.73 over its first 11 towers on block seed 2 against broad-filter's 9.97 over 60."""

    name = "broad-area"

    def choose(self, candidates, context, rng):
        idx, sizes = self.survivors(candidates)
        if len(idx) == 0:
            return Decision(None, sizes)
        area = np.array([candidates[i].features.support_area_m2 for i in idx])
        best = idx[area == area.max()]
        return Decision(
            int(best[rng.integers(len(best))]) if len(best) > 1 else int(best[0]), sizes
        )


class LookaheadPolicy(Policy):
    """Beyond the paper: the candidate on which the next stones find the most poses.

    The tower planner looks ahead for it (:class:`~drystack.towers.LookaheadConfig`): each
    candidate it looks at is placed in a copy of the world, must stand there, and is scored by
    the number of feasible poses that a few of the remaining stones then find on top of it
    (``Candidate.future``). A tower stops when a placement finds no pose, far more often than
    because a placed stone fell (``results/table1.md``), so this ranks what ends towers; ties
    are broken at random. Candidates not looked at, or that did not stand, are never chosen.
    """

    name = "lookahead"

    def choose(self, candidates, context, rng):
        sizes = {"X_F": len(candidates)}
        scored = [i for i, c in enumerate(candidates) if c.future is not None and c.future >= 0]
        sizes["looked_ahead"] = sum(c.future is not None for c in candidates)
        sizes["stood"] = len(scored)
        if not scored:
            return Decision(None, sizes)
        best = max(candidates[i].future for i in scored)
        top = [i for i in scored if candidates[i].future == best]
        return Decision(int(top[rng.integers(len(top))]) if len(top) > 1 else top[0], sizes)


class LookaheadTowerFilter(TowerFilter):
    """Beyond the paper: the paper's tower filter, then of the poses it keeps, the one on which
    the next stones find the most poses: the tower planner looks ahead (as for
    :class:`LookaheadPolicy`, :class:`~drystack.towers.LookaheadConfig`) at the survivors only,
    and tries another stone first when the best of them offers the next stones none. Tall block
    towers stop because nothing dropped on them stays (docs/towers.md, "What ends block towers"): this
    ranks the filter's poses by that. Survivors not looked at, or that did not stand, are never
    chosen; ties at random. After a failed commit the filter runs again on the poses left, as
    the other filters do; where none of its new survivors was looked at, the stone is given
    up (the next one is tried): :class:`VerifiedLookaheadTowerFilter` closes that leak."""

    name = "broad-lookahead"
    verified = False
    """Whether the planner verifies each survivor it looks at as rebuilt, and a failed commit
    falls back on the survivors already looked at (:class:`VerifiedLookaheadTowerFilter`)."""

    def choose(self, candidates, context, rng):
        idx, sizes = self.survivors(candidates)
        if self.verified:
            # the survivors of the trial's first filtering, less those whose commit failed
            idx = [i for i, c in enumerate(candidates) if c.future is not None]
        scored = [int(i) for i in idx if candidates[i].future is not None]
        sizes["looked_ahead"] = len(scored)
        scored = [i for i in scored if candidates[i].future >= 0]
        sizes["stood"] = len(scored)
        if not scored:
            return Decision(None, sizes)
        best = max(candidates[i].future for i in scored)
        top = [i for i in scored if candidates[i].future == best]
        return Decision(top[int(rng.integers(len(top)))] if len(top) > 1 else top[0], sizes)


class VerifiedLookaheadTowerFilter(LookaheadTowerFilter):
    """Beyond the paper: :class:`LookaheadTowerFilter` with its two leaks closed. A survivor
    that stands in the copy of the world is probed only if the plan with it added also
    verifies as rebuilt (as the commit's verify and the tower's height measure it; else it
    scores -1 and is never chosen), so the commit's verify keeps the pose chosen; and where a
    commit fails all the same (its check in the world itself), the next choice is among the
    survivors already looked at instead of a new filtering of the poses left (whose new
    survivors were never looked at, so that the stone was given up). On block seed 2, 25 of 60
    ``broad-lookahead`` towers ended ``unverified``. A survivor that does not verify is not
    recorded as an unverified commit: such a stone's trial reads as no pose."""

    name = "broad-lookahead-verified"
    verified = True


def _distance(f: Features) -> float:
    """|r|: the distance from the previous stone's CoM (m); 0 when there is none."""
    return 0.0 if f.distance_to_previous_m is None else float(f.distance_to_previous_m)


def _inverse(x: float) -> float:
    return 1.0 / x if x > 0 else np.inf


COST_TERMS: dict[str, Callable[[Features], float]] = {
    # C^-1: contact (support) polygon area, 1/m^2
    "area": lambda f: _inverse(f.support_area_m2),
    # E_kin: the stone's kinetic energy at the end of the feasible test, J
    "kinetic-energy": lambda f: float(f.kinetic_energy_j),
    # |r|: distance from the previous stone's CoM, m
    "distance": _distance,
    # |n . v|: Eq. 3 of the paper as printed (large alignment costs more)
    "deviation-mult": lambda f: float(f.thrust_alignment),
    # |n . v|^-1: the paper's modified last term
    "deviation-div": lambda f: _inverse(f.thrust_alignment),
}
"""The single cost terms of Eq. 3 of the paper (Furrer et al.'s cost), by method name."""

WEIGHTED_TERMS = ("area", "kinetic-energy", "distance", "deviation-div")
"""The terms of the weighted cost, in the order of the weights w1..w4 (Eq. 3, modified)."""


class CostPolicy(Policy):
    """The pose of least cost ``f = sum_k w_k term_k(features)`` (terms from :data:`COST_TERMS`);
    exact ties are broken at random. An infinite cost (no contact area) ranks last.

    ``local_search``: whether the planner refines the chosen pose by a local search on the same
    cost through the simulator (Furrer et al.'s gradient descent); the policy only says so.
    """

    def __init__(self, name: str, weights: dict[str, float], local_search: bool = False) -> None:
        unknown = set(weights) - set(COST_TERMS)
        if unknown:
            raise ValueError(f"unknown cost terms: {', '.join(sorted(unknown))}")
        self.name = name
        self.weights = dict(weights)
        self.local_search = local_search

    def cost(self, features: Features) -> float:
        total = 0.0
        for term, w in self.weights.items():
            if w == 0.0:
                continue
            total += w * COST_TERMS[term](features)
        return float(total)

    def choose(self, candidates, context, rng):
        sizes = {"X_F": len(candidates)}
        if not candidates:
            return Decision(None, sizes)
        cost = np.array([self.cost(c.features) for c in candidates])
        best = np.flatnonzero(cost == cost.min())
        pick = best[0] if len(best) == 1 else best[rng.integers(len(best))]
        return Decision(int(pick), sizes)


@dataclass(frozen=True)
class CostWeights:
    """The weights w1..w4 of the weighted cost (Eq. 3 with the paper's modified last term):
    ``f = w1 C^-1 + w2 E_kin + w3 |r| + w4 |n . v|^-1``, SI units (w1 in m^2, w2 in 1/J, w3 in
    1/m, w4 dimensionless), so each product is a pure number."""

    area: float
    kinetic_energy: float
    distance: float
    deviation: float

    def as_terms(self) -> dict[str, float]:
        return dict(
            zip(WEIGHTED_TERMS, (self.area, self.kinetic_energy, self.distance, self.deviation))
        )

    def to_json(self) -> dict:
        return asdict(self)

    @staticmethod
    def from_json(d: dict) -> CostWeights:
        return CostWeights(
            *(float(d[k]) for k in ("area", "kinetic_energy", "distance", "deviation"))
        )


TERM_SCALES = CostWeights(area=1e-4, kinetic_energy=1e-9, distance=0.035, deviation=1.0)
"""Typical sizes of the weighted cost's terms, measured on shale towers here: a stone on a stone
has C ~ 1 cm^2 (7 cm^2 on the ground), E_kin ~ 1e-9 J after the feasible test, |r| ~ 3.5 cm,
|n . v|^-1 ~ 1.05. The weights ``1 / scale`` (area: ``scale``) make every term about 1: the
starting point of the tuning, and the default without tuned weights."""


def unit_weights() -> CostWeights:
    """Weights that bring each term of the weighted cost to about 1 (see :data:`TERM_SCALES`)."""
    s = TERM_SCALES
    return CostWeights(s.area, 1.0 / s.kinetic_energy, 1.0 / s.distance, 1.0 / s.deviation)


TOWER_METHODS = (
    "random",
    "area",
    "kinetic-energy",
    "distance",
    "deviation-mult",
    "deviation-div",
    "weighted",
    "proposed",
)
"""The methods of the tower experiment (Fig. 5 and Table 1), in the paper's order."""

EXTRA_TOWER_METHODS = (
    "broad-filter",
    "broad-lean",
    "broad-robust",
    "broad-area",
    "broad-lookahead",
    "broad-lookahead-verified",
    "lookahead",
)
"""Tower methods beyond the paper, not in the paper's ``all``: ``broad-filter``, the paper's
tower filter with the planner's broadest stones first and every placement verified as rebuilt
(:data:`drystack.towers.METHOD_PLANNER`); ``broad-lean``, the same planner with the filter
:data:`LEAN_FILTERS`; ``broad-robust``, the same with :class:`RobustTowerFilter`;
``broad-area``, the same with :class:`AreaTowerFilter`; ``broad-lookahead``, the same with
:class:`LookaheadTowerFilter`; ``broad-lookahead-verified``, the same with
:class:`VerifiedLookaheadTowerFilter`; and ``lookahead`` (:class:`LookaheadPolicy`)."""


def tower_policy(
    method: str, weights: CostWeights | None = None, local_search: bool = True
) -> Policy:
    """The policy of a tower method. ``weights`` (for ``weighted``) default to
    :func:`unit_weights`; ``local_search`` applies to ``weighted`` only, as in Furrer et al."""
    if method == "random":
        return RandomPolicy()
    if method == "proposed":
        return TowerFilter()
    if method == "lookahead":
        return LookaheadPolicy()
    if method == "broad-robust":
        return RobustTowerFilter()
    if method == "broad-area":
        return AreaTowerFilter()
    if method == "broad-lookahead":
        return LookaheadTowerFilter()
    if method == "broad-lookahead-verified":
        return VerifiedLookaheadTowerFilter()
    if method in ("broad-filter", "broad-lean"):
        policy = TowerFilter(LEAN_FILTERS if method == "broad-lean" else TOWER_FILTERS)
        policy.name = method
        return policy
    if method in COST_TERMS:
        return CostPolicy(method, {method: 1.0})
    if method == "weighted":
        w = weights if weights is not None else unit_weights()
        return CostPolicy("weighted", w.as_terms(), local_search=local_search)
    names = ", ".join((*TOWER_METHODS, *EXTRA_TOWER_METHODS))
    raise ValueError(f"unknown tower method '{method}' (choose from {names})")
