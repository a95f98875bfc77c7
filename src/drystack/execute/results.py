"""What an execution records: each placement's outcome (:func:`classify`, the paper's Table 3
classes), a trial's placements, the trials of one plan in one mode (:class:`ExecutionReport`)
and their rates with Wilson intervals (:func:`group_rates`, :func:`summary`)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from drystack.execute.config import ExecutionConfig, ReplanConfig
from drystack.execute.error_models import ErrorModel

OUTCOMES = ("success", "poor_placement", "collapse", "set_aside")
EXECUTION_FORMAT = "drystack.execution/1"


# ---------------------------------------------------------------------------------------------
# Records


@dataclass(frozen=True)
class StepResult:
    """One executed placement. ``displacement_m`` / ``rotation_rad``: how far the stone ended
    from the pose it was meant to take; ``moved_others``: stones already placed that this
    placement moved beyond the tolerance; ``replan``: ``planned`` (open loop, or the first
    stone), ``kept`` (closed loop: the planned pose is a success on the observed structure),
    ``replanned``, ``fallback`` (re-planning found no pose that stands; placed as planned) or
    ``set_aside`` (the same, and the stone was not placed: outcome ``set_aside``)."""

    index: int
    stone: str
    course: int
    outcome: str
    displacement_m: float
    rotation_rad: float
    moved_others: int
    lift_m: float
    replan: str = "planned"
    replan_candidates: int = 0
    intended_shift_m: float = 0.0
    arm_touched: int = 0
    arm_penetration_m: float = 0.0

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class TrialResult:
    """One execution; ``in_place``: the stones that, once the last was placed, lie within the
    tolerance of the pose each was meant to take."""

    trial: int
    steps: tuple[StepResult, ...]
    seconds: float
    in_place: int = 0

    @property
    def collapsed(self) -> bool:
        return any(s.outcome == "collapse" for s in self.steps)

    def to_json(self) -> dict:
        return {
            "trial": self.trial,
            "collapsed": self.collapsed,
            "in_place": self.in_place,
            "seconds": self.seconds,
            "steps": [s.to_json() for s in self.steps],
        }


def classify(
    displacement_m: float, rotation_rad: float, moved_others: int, config: ExecutionConfig
) -> str:
    """The class of a placement (see the module's docstring)."""
    if moved_others >= config.collapse_min_moved:
        return "collapse"
    if (
        displacement_m > config.tolerance_m
        or rotation_rad > np.radians(config.tolerance_deg)
        or moved_others > 0
    ):
        return "poor_placement"
    return "success"


# ---------------------------------------------------------------------------------------------
# Many trials and their summary


@dataclass(frozen=True)
class ExecutionReport:
    """Trials of one plan in one mode (``open-loop`` or ``closed-loop``)."""

    plan: str
    target: str
    mode: str
    seed: int
    errors: ErrorModel
    config: ExecutionConfig
    replan: ReplanConfig | None
    trials: tuple[TrialResult, ...]
    arm: dict | None = None

    @property
    def by(self) -> str:
        """Rows are courses for walls (Table 3) and stones for towers (Table 2)."""
        return "stone" if self.target == "tower" else "course"

    def groups(self) -> list[dict]:
        return group_rates([self], self.by)

    def to_json(self) -> dict:
        return {
            "format": EXECUTION_FORMAT,
            "plan": self.plan,
            "target": self.target,
            "mode": self.mode,
            "seed": self.seed,
            "trials": len(self.trials),
            "errors": self.errors.to_json(),
            "config": self.config.to_json(),
            "replan": self.replan.to_json() if self.replan else None,
            "arm": self.arm,
            "by": self.by,
            "groups": self.groups(),
            "summary": summary(self.trials),
            "trial_results": [t.to_json() for t in self.trials],
        }


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """The Wilson score 95 % interval of a proportion k / n."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, mid - half), min(1.0, mid + half))


def group_rates(reports: list[ExecutionReport], by: str) -> list[dict]:
    """Per course (``by = "course"``) or per stone index (``"stone"``), pooled over the reports'
    trials: placements and the rate of each outcome, with Wilson 95 % intervals."""
    counts: dict[int, dict[str, int]] = {}
    for rep in reports:
        for t in rep.trials:
            for s in t.steps:
                key = s.course if by == "course" else s.index
                c = counts.setdefault(key, dict.fromkeys(OUTCOMES, 0))
                c[s.outcome] += 1
    rows = []
    for key in sorted(counts):
        c = counts[key]
        n = sum(c.values())
        row = {by: key + 1, "placements": n}
        for o in OUTCOMES:
            row[o] = c[o] / n if n else 0.0
            row[f"{o}_ci95"] = list(wilson(c[o], n))
        rows.append(row)
    return rows


def summary(trials) -> dict:
    steps = [s for t in trials for s in t.steps]
    n = len(steps)
    return {
        "trials": len(trials),
        "trials_without_collapse": sum(not t.collapsed for t in trials),
        "placements": n,
        **{f"{o}_rate": (sum(s.outcome == o for s in steps) / n if n else 0.0) for o in OUTCOMES},
        "replanned": sum(s.replan == "replanned" for s in steps),
        "kept": sum(s.replan == "kept" for s in steps),
        "fallback": sum(s.replan == "fallback" for s in steps),
        "set_aside": sum(s.replan == "set_aside" for s in steps),
        "mean_in_place": float(np.mean([t.in_place for t in trials])) if trials else 0.0,
        "arm_touched_placements": sum(s.arm_touched > 0 for s in steps),
        "arm_max_penetration_m": max((s.arm_penetration_m for s in steps), default=0.0),
        "seconds": sum(t.seconds for t in trials),
    }
