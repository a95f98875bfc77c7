"""The accuracy experiment: random stone poses on the table, simulated wrist views, the pipeline.

Each trial drops a stone in a random orientation onto the table at a random spot of the pick-up
area, lets it settle (PyBullet), renders the views of :class:`~drystack.perception.camera.ViewPlan`
from a random starting azimuth, adds depth noise and camera-pose error, and runs
:func:`~drystack.perception.pipeline.detect_pose`. A detection succeeds when it is within
``success_rotation_rad`` and ``success_translation_m`` of the true pose.
"""

from __future__ import annotations

import time
import zlib
from collections.abc import Callable
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from drystack.errors import DrystackError
from drystack.geometry import Pose, rotation_angle, translation_distance
from drystack.perception.camera import (
    DepthNoise,
    PoseError,
    ViewPlan,
    WristCamera,
    resting_pose,
    simulate_views,
)
from drystack.perception.pipeline import (
    PerceptionConfig,
    detect_pose,
    stone_model,
    symmetry_turns,
)
from drystack.physics import World
from drystack.stones import Stone


@dataclass(frozen=True)
class BenchConfig:
    """One accuracy experiment: ``trials`` per stone kind, stones used in turn; the stone's
    centre lands uniformly within ``pickup_half_size_m`` of the pick-up point (the origin)."""

    trials: int = 40
    seed: int = 0
    view_plan: ViewPlan = field(default_factory=ViewPlan)
    depth_noise: DepthNoise = field(default_factory=DepthNoise)
    pose_error: PoseError = field(default_factory=PoseError)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    pickup_half_size_m: float = 0.03
    success_rotation_rad: float = float(np.radians(5.0))
    success_translation_m: float = 0.005


@dataclass(frozen=True)
class Trial:
    """The outcome of one detection. ``flipped``: the pose found is (within 20 deg) the true one
    turned half a turn about a principal axis, or a quarter turn about one. ``guarded``: the flip guard changed the pose the
    global registration found. ``error`` holds the message when the pipeline gave up."""

    kind: str
    stone: str
    trial: int
    truth: Pose
    found: Pose | None
    rotation_error_rad: float
    translation_error_m: float
    success: bool
    flipped: bool
    guarded: bool
    trustworthy: bool
    fitness: float
    rmse_m: float
    flip_gap: float
    views_rejected: int
    seconds: float
    error: str | None = None

    def to_json(self) -> dict:
        d = {
            k: (None if isinstance(v, float) and not np.isfinite(v) else v)
            for k, v in asdict(self).items()
        }
        d["truth"] = self.truth.to_json()
        d["found"] = self.found.to_json() if self.found is not None else None
        return d


def _is_flip(
    stone: Stone, truth: Pose, found: Pose, tolerance_rad: float = np.radians(20.0)
) -> bool:
    """Whether ``found`` is (within ``tolerance_rad``) ``truth`` turned by one of the stone's
    near-symmetries (:func:`~drystack.perception.pipeline.symmetry_turns`, with the half turns
    about all three principal axes always included)."""
    turns = [Rotation.from_matrix(t) for t in symmetry_turns(stone, 1.0).values()]
    return any(
        ((truth.rotation * t).inv() * found.rotation).magnitude() < tolerance_rad for t in turns
    )


def run_trials(
    stones: list[Stone],
    kind: str,
    config: BenchConfig = BenchConfig(),
    progress: Callable[[int, int], None] | None = None,
) -> list[Trial]:
    """``config.trials`` detections of the stones of one kind (used in turn)."""
    if not stones:
        raise DrystackError(f"no stones of kind '{kind}' to run the experiment on")
    pc = config.perception
    models: dict[str, object] = {}
    out = []
    kind_key = zlib.crc32(kind.encode())
    with World() as world, WristCamera() as camera:
        for t in range(config.trials):
            rng = np.random.default_rng([config.seed, kind_key, t])
            stone = stones[t % len(stones)]
            if stone.id not in models:
                models[stone.id] = stone_model(stone, pc)
            xy = rng.uniform(-config.pickup_half_size_m, config.pickup_half_size_m, 2)
            truth = resting_pose(world, stone, rng, (float(xy[0]), float(xy[1])))
            camera.place(stone, truth)
            plan = ViewPlan(
                views=config.view_plan.views,
                distance_m=config.view_plan.distance_m,
                elevation_rad=config.view_plan.elevation_rad,
                azimuth_rad=float(rng.uniform(0, 2 * np.pi)),
                aim_height_m=config.view_plan.aim_height_m,
            )
            views = simulate_views(
                camera,
                plan.poses([xy[0], xy[1], 0.0]),
                rng,
                config.depth_noise,
                config.pose_error,
            )
            t0 = time.perf_counter()
            try:
                res = detect_pose(views, models[stone.id], pc)
            except DrystackError as e:
                out.append(
                    Trial(
                        kind, stone.id, t, truth, None, np.pi, np.inf, False, False, False,
                        False, 0.0, np.inf, 0.0, 0, time.perf_counter() - t0, str(e),
                    )
                )  # fmt: skip
            else:
                rot = rotation_angle(truth, res.pose)
                tr = translation_distance(truth, res.pose)
                far = res.alternative
                out.append(
                    Trial(
                        kind=kind,
                        stone=stone.id,
                        trial=t,
                        truth=truth,
                        found=res.pose,
                        rotation_error_rad=rot,
                        translation_error_m=tr,
                        success=bool(
                            rot < config.success_rotation_rad and tr < config.success_translation_m
                        ),
                        flipped=_is_flip(stone, truth, res.pose),
                        guarded=res.candidates[0].origin.startswith("flip"),
                        trustworthy=res.trustworthy,
                        fitness=res.fitness,
                        rmse_m=res.rmse_m,
                        flip_gap=res.fitness - far.fitness if far is not None else 1.0,
                        views_rejected=len(res.views_rejected),
                        seconds=res.seconds,
                    )
                )
            if progress is not None:
                progress(t + 1, config.trials)
    return out


def summarise(trials: list[Trial]) -> dict:
    """Success rate, error percentiles (deg, mm; None when no detection came back), flip and
    trust counts, seconds per detection."""
    ok = [t for t in trials if t.found is not None]
    rot = np.degrees([t.rotation_error_rad for t in ok])
    tr = 1000 * np.array([t.translation_error_m for t in ok])
    secs = np.array([t.seconds for t in trials])

    def pct(values: np.ndarray, q: float) -> float | None:
        return float(np.percentile(values, q)) if len(values) else None

    return {
        "trials": len(trials),
        "success_rate": float(np.mean([t.success for t in trials])),
        "rotation_median_deg": pct(rot, 50),
        "rotation_p90_deg": pct(rot, 90),
        "translation_median_mm": pct(tr, 50),
        "translation_p90_mm": pct(tr, 90),
        "flips": int(sum(t.flipped for t in trials)),
        "flips_caught": int(sum(t.guarded and t.success for t in trials)),
        "failed": len(trials) - len(ok),
        "untrusted": int(sum(not t.trustworthy for t in trials)),
        "trusted_but_wrong": int(sum(t.trustworthy and not t.success for t in trials)),
        "untrusted_but_right": int(sum((not t.trustworthy) and t.success for t in trials)),
        "min_flip_gap_when_right": pct(np.array([t.flip_gap for t in ok if t.success]), 0),
        "seconds_per_detection": float(np.mean(secs)),
        "seconds_per_detection_p90": float(np.percentile(secs, 90)),
    }


def experiment(
    stones_by_kind: dict[str, list[Stone]],
    config: BenchConfig = BenchConfig(),
    progress: Callable[[str, int, int], None] | None = None,
) -> dict:
    """Run :func:`run_trials` for each kind; returns ``{"config", "kinds": {kind: summary},
    "trials": [...]}`` (JSON-ready)."""
    kinds, rows = {}, []
    for kind, stones in stones_by_kind.items():
        cb = (lambda d, n, k=kind: progress(k, d, n)) if progress else None
        trials = run_trials(stones, kind, config, cb)
        kinds[kind] = {"stones": len(stones), **summarise(trials)}
        rows += [t.to_json() for t in trials]
    return {"config": _config_json(config), "kinds": kinds, "trials": rows}


def _config_json(config: BenchConfig) -> dict:
    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, tuple | list):
            return [clean(x) for x in v]
        return v

    return clean(asdict(config))


def table_rows(kinds: dict[str, dict]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the experiment's table, one row per stone kind."""
    header = [
        "stones",
        "trials",
        "success",
        "rot med (deg)",
        "rot p90 (deg)",
        "trans med (mm)",
        "trans p90 (mm)",
        "flips (caught)",
        "untrusted (wrong)",
        "s / detection",
    ]

    def num(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    rows = []
    for kind, s in kinds.items():
        rows.append(
            [
                f"{kind} ({s['stones']})",
                str(s["trials"]),
                f"{100 * s['success_rate']:.1f} %",
                num(s["rotation_median_deg"]),
                num(s["rotation_p90_deg"]),
                num(s["translation_median_mm"]),
                num(s["translation_p90_mm"]),
                f"{s['flips']} ({s['flips_caught']})",
                f"{s['untrusted']} ({s['untrusted'] - s['untrusted_but_right']})",
                f"{s['seconds_per_detection']:.2f}",
            ]
        )
    return header, rows
