"""Policies: how one pose is chosen from the feasible set. One interface for the paper's
hierarchical filters and for the baselines.

The wall filter is Section 3.2.2's, in its order: Filter 1 keeps inward-sloping tops; Filter 2
keeps |n . v| >= the mean over X_F1; Filter 3 keeps support areas >= the mean over all stable
poses X_F; Filter 4, for a non-corner stone, keeps CoMs lower than the mean CoM height of the
course's corner stones; Filter 5 keeps interlocking >= the mean over X_F4. A pose is then drawn
at random from X_F5. The size of every set is recorded.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from drystack.feasible import FeasiblePose
from drystack.features import Features


@dataclass(frozen=True)
class Candidate:
    """A feasible pose with its features and the target's verdict on its top slope."""

    pose: FeasiblePose
    features: Features
    inward: bool


@dataclass(frozen=True)
class PlacementContext:
    """What a policy may know about the placement: role (``corner``/``middle``/``tower``),
    course, and the CoM heights (m) of the course's corner stones placed so far."""

    role: str
    course: int = 0
    corner_heights_m: tuple[float, ...] = ()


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


class WallFilter(Policy):
    """The paper's hierarchical filter for walls (Filters 1-5 of Section 3.2.2)."""

    name = "hierarchical"

    def choose(self, candidates, context, rng):
        idx = np.arange(len(candidates))
        sizes = {"X_F": len(idx)}
        if len(idx) == 0:
            return Decision(None, sizes)
        f = [c.features for c in candidates]
        all_area = np.array([x.support_area_m2 for x in f])
        # Filter 1: inward-sloping top surface.
        idx = idx[[candidates[i].inward for i in idx]]
        sizes["X_F1"] = len(idx)
        # Filter 2: |n . v| at least the mean over X_F1.
        if len(idx):
            align = np.array([f[i].thrust_alignment for i in idx])
            idx = idx[at_least_mean(align)]
        sizes["X_F2"] = len(idx)
        # Filter 3: support area at least the mean over all stable poses.
        if len(idx):
            idx = idx[at_least_mean(all_area[idx], all_area)]
        sizes["X_F3"] = len(idx)
        # Filter 4: a non-corner stone lower than the course's corner stones on average.
        if len(idx) and context.role != "corner" and context.corner_heights_m:
            limit = float(np.mean(context.corner_heights_m))
            idx = idx[[f[i].com[2] < limit for i in idx]]
        sizes["X_F4"] = len(idx)
        # Filter 5: interlocking at least the mean over X_F4.
        if len(idx):
            inter = np.array([f[i].interlocking for i in idx], dtype=float)
            idx = idx[at_least_mean(inter)]
        sizes["X_F5"] = len(idx)
        if len(idx) == 0:
            return Decision(None, sizes)
        return Decision(int(idx[rng.integers(len(idx))]), sizes)


class RandomPolicy(Policy):
    """A random pose of the feasible set (the paper's ``random`` baseline)."""

    name = "random"

    def choose(self, candidates, context, rng):
        sizes = {"X_F": len(candidates)}
        if not candidates:
            return Decision(None, sizes)
        return Decision(int(rng.integers(len(candidates))), sizes)


WALL_POLICIES: dict[str, type[Policy]] = {"hierarchical": WallFilter, "random": RandomPolicy}
