"""Speed benchmark (issue 7): Algorithm 1's candidates per second and acceptance on wall-like
structures of K placed stones, full against local dynamics on the very same candidates (with
how often they agree), for the paper's uniform orientations, the planner's flat ones and the
resting-orientation sampler; then whole walls,
paper-faithful settings against fast ones, timed in the same run.

The structures of every K share their middle, where the candidates are released (two courses
of stones grown outward from x = 0, :func:`common.build_columns`): a candidate's neighbourhood
is the same and only the structure's size differs, which is what local dynamics claims not to
pay for. (Until 2026-12-14 the structures grew taller with K and were dropped stones, most of
which fell off the course below; see the history of results/speed.md.)

    python benchmarks/speed.py [--ks 6,10,20,40] [--candidates 96] [--walls 2] [--long-wall]
    python benchmarks/speed.py --only-long-wall [--long-wall-budget 480] [--setting NAME ...]
        [--long-wall-kind block] [--long-wall-stones N]
    python benchmarks/speed.py --no-candidates --walls N [--long-wall] [--setting NAME ...]
        [--runs speed-runs-DIR] [--name NAME]

Prints Markdown tables and writes results/speed.json and results/speed.md (with
``--only-long-wall`` results/speed-long-wall.*, with ``--no-candidates`` results/speed-walls.*;
with ``--name`` results/NAME.*). The default walls are planned seed by seed, each seed with
every setting, so that the machine's drifting speed falls on all of them alike.
``--setting`` (repeatable) plans the default walls with those of :data:`SETTINGS` only (default:
all); each row's speed-up is against ``paper``'s walls of the same seeds, when it is among them.
The long wall is planned with the fast settings, unreseated and reseated, and reseated with the
cheapest candidates, with and without giving placements up, on a footing of headers and on a
frozen structure (:data:`LONG_WALL_SETTINGS`; with ``--only-long-wall`` and ``--setting``, those
named), from 80 generated shale stones or (``--long-wall-kind``) 120 of another kind
(``--long-wall-stones``). Resumable: the candidate runs and every wall are kept in
results/speed-runs/ (``--runs``) and not run again. A setting's name with ``, N workers`` after it
plans its walls with a pool of N processes evaluating each placement's candidates: the same
walls, in less time on a machine with N cores (time those alone: a second process on the
other core slows both).
"""

from __future__ import annotations

import argparse
import json
import re
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from common import (
    RESULTS,
    broken,
    build_columns,
    joint_offsets,
    print_table,
    settings_digest,
    write_result,
)

from drystack.argtypes import non_negative_int, positive_int
from drystack.bench.towers import stone_set_hash
from drystack.commands import candidate_pool
from drystack.feasible import FeasibleConfig, Region, feasible_poses
from drystack.fileio import atomic_write_json
from drystack.geometry import rotation_angle, translation_distance
from drystack.physics import PhysicsConfig, Snapshot, World
from drystack.plan import load_plan, save_plan
from drystack.planner import PlannerConfig, plan_wall
from drystack.stonegen import KINDS, generate_mesh
from drystack.stones import stone_from_mesh
from drystack.support import SupportConfig
from drystack.targets import Wall
from drystack.verify import planned_physics, verify

SPARE_STONES = 1.0
"""Stones beyond K, per stone of K, offered to :func:`common.build_columns` (some find no
pose)."""
RUNS = RESULTS / "speed-runs"
"""Where every wall planned and the candidate runs are kept, unless ``--runs`` names another
folder (``speed-runs...``) under results/."""


def structures(structure_stones, candidates, ks, seed: int) -> dict:
    """Standing structures of each K (:func:`common.build_columns`, two courses), the
    candidate stones parked beside them, by K."""
    with World() as world:
        for s in [*structure_stones, *candidates]:
            world.body(s)
        return build_columns(world, structure_stones, ks, seed)


SAMPLERS = ("uniform", "flat", "resting")
"""The orientation samplers compared (the rows screened for support, ``screen_factor``, were
retired in issue 43; they are in git tag ``lab-2026-12``)."""


def candidate_runs(snapshot: Snapshot, stones: dict, candidates, k, sampler, dynamics, n, seed):
    """Algorithm 1 for the ``candidates`` stones over the middle of the top of a structure
    (of :func:`structures`); the same structure and candidates for every ``dynamics``."""
    with World.from_snapshot(snapshot, stones) as world:
        config = FeasibleConfig(
            grid_step_m=0.02,
            orientations_per_position=max(1, n // (4 * len(candidates))),
            sampler=sampler,
            dynamics=dynamics,
        )
        region = Region(-0.03, 0.03, 0.0, 0.0)
        runs = []
        for j, c in enumerate(candidates):
            runs.append(
                feasible_poses(world, c, region, config, np.random.default_rng([seed, k, j]))
            )
    return runs


def agreement(full, local) -> dict:
    """Decisions that agree, and how far apart the poses both accept are."""
    same, dists, angles = 0, [], []
    total = 0
    for rf, rl in zip(full, local):
        accepted_f = {p.index: p for p in rf.poses}
        accepted_l = {p.index: p for p in rl.poses}
        total += rf.tried
        for i in range(rf.tried):
            same += (i in accepted_f) == (i in accepted_l)
            if i in accepted_f and i in accepted_l:
                dists.append(translation_distance(accepted_f[i].pose, accepted_l[i].pose))
                angles.append(np.degrees(rotation_angle(accepted_f[i].pose, accepted_l[i].pose)))
    return {
        "decisions_agree": same / total,
        "both_accepted": len(dists),
        "pose_diff_max_mm": 1000 * max(dists, default=0.0),
        "pose_diff_p95_mm": 1000 * float(np.percentile(dists, 95)) if dists else 0.0,
        "angle_diff_max_deg": max(angles, default=0.0),
        "within_2mm_2deg": (
            float(np.mean([(d <= 0.002 and a <= 2.0) for d, a in zip(dists, angles)]))
            if dists
            else 1.0
        ),
    }


def summary(runs) -> dict:
    tried = sum(r.tried for r in runs)
    seconds = sum(r.seconds for r in runs)
    return {
        "candidates": tried,
        "feasible": sum(len(r.poses) for r in runs),
        "acceptance": sum(len(r.poses) for r in runs) / tried,
        "ms_per_candidate": 1000 * seconds / tried,
        "steps_per_candidate": sum(r.steps for r in runs) / tried,
    }


def candidates_section(structure_stones, candidates, ks, n, seed):
    rows, payload = [], []
    by_id = {s.id: s for s in [*structure_stones, *candidates]}
    built = structures(structure_stones, candidates, ks, seed)
    for sampler in SAMPLERS:
        base = {}
        for k in ks:
            args = (built[k], by_id, candidates, k, sampler)
            full = candidate_runs(*args, "full", n, seed)
            local = candidate_runs(*args, "local", n, seed)
            sf, sl, agree = summary(full), summary(local), agreement(full, local)
            base.setdefault("full", sf["ms_per_candidate"])
            base.setdefault("local", sl["ms_per_candidate"])
            rec = {"k": k, "sampler": sampler, "full": sf, "local": sl, "agreement": agree}
            payload.append(rec)
            rows.append(
                [
                    k,
                    sampler,
                    sf["candidates"],
                    f"{sf['ms_per_candidate']:.1f}",
                    f"{sl['ms_per_candidate']:.1f}",
                    f"{sf['ms_per_candidate'] / sl['ms_per_candidate']:.1f}x",
                    f"{sl['ms_per_candidate'] / base['local']:.2f}",
                    f"{100 * sf['acceptance']:.0f} %",
                    f"{100 * sl['acceptance']:.0f} %",
                    f"{100 * agree['decisions_agree']:.1f} %",
                    f"{agree['both_accepted']}",
                    f"{100 * agree['within_2mm_2deg']:.0f} %",
                    f"{agree['pose_diff_max_mm']:.2f} / {agree['angle_diff_max_deg']:.2f}",
                ]
            )
    table = print_table(
        "Algorithm 1 on wall-like structures of K stones with the same middle (two courses), "
        "full vs local dynamics, same candidates",
        [
            "K",
            "sampler",
            "candidates",
            "ms/cand full",
            "ms/cand local",
            "speed-up",
            f"local cost / K={ks[0]}",
            "accept full",
            "accept local",
            "decisions agree",
            "both accepted",
            "within 2 mm / 2 deg",
            "max pose diff mm / deg",
        ],
        rows,
    )
    return table, payload


def _fast(base: FeasibleConfig, **more) -> FeasibleConfig:
    """``base`` with drystack's flat orientations and local dynamics, and ``more``."""
    return replace(base, sampler="flat", dynamics="local", **more)


CHEAP = {"orientations_per_position": 3, "release_heights": "hulls", "hold_steps": 0}
"""The cheaper candidates of the fastest settings."""
EXIT_1X = {**CHEAP, "early_exit_factor": 1.0}
HEADERS = {"flat_yaw_deg": 90.0, "flat_yaw_spread_deg": 15.0}
"""Stones laid as headers, their longest extent across the wall (y) within 15 deg."""


def _exit_1x(base: FeasibleConfig) -> FeasibleConfig:
    """The fastest candidates (the settings below that differ in the planner's fields only)."""
    return _fast(base, **EXIT_1X)


def _frozen(base: FeasibleConfig) -> FeasibleConfig:
    """The fastest candidates, settled on a frozen structure."""
    return replace(_exit_1x(base), dynamics="frozen")


SETTINGS = {
    # The paper's Algorithm 1: uniform orientations, every placed stone simulated (and, in
    # plan_one, the support polygon of contact points).
    "paper": lambda base: replace(base, sampler="uniform", dynamics="full"),
    # drystack's flat orientations, every placed stone simulated.
    "flat, full": lambda base: replace(base, sampler="flat", dynamics="full"),
    # drystack's flat orientations, local dynamics.
    "fast": lambda base: _fast(base),
    # ... and fewer orientations per release position: of the flat sampler's candidates 16-23 %
    # are accepted (the uniform sampler's 1-4 %), so fewer draws still leave the filter a choice.
    "fast, 3 per position": lambda base: _fast(base, orientations_per_position=3),
    "fast, 2 per position": lambda base: _fast(base, orientations_per_position=2),
    # ... and cheaper candidates: release heights from the stones' hulls instead of the
    # engine's rays, and no hold (the rest check), the commit's 2 s stand test being left to
    # catch a chosen stone that creeps (of the fast wall's accepted candidates 1.7 % failed it).
    "fast, 3 per position, hull heights, no hold": lambda base: _fast(base, **CHEAP),
    # ... and a candidate given up as soon as it has moved past the accept distance or angle
    # (not twice them): 70 % of these candidates are rejected as moved, and a stone that has
    # slid 3 cm or turned 45 deg off its release does not come back.
    "fast, 3 per position, hull heights, no hold, exit 1x": _exit_1x,
    # ... and a placement given up after three stones in a row found no feasible pose at all
    # (PLANNER_FIELDS)
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 3 empty": _exit_1x,
    # ... or after five: of the placements of the exit-1x row that succeeded, 6 of 119 did so
    # after three stones in a row without a pose
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty": _exit_1x,
    # ... exit 1x, with the stones laid as headers: the longest extent within 15 deg of across
    # the wall (a mason's "length into the wall"), where any yaw lays most of them along it and
    # the upper courses' candidates fall off the wall's faces.
    "fast, 3 per position, hull heights, no hold, exit 1x, headers": lambda base: _fast(
        base, **EXIT_1X, **HEADERS
    ),
    # ... give up after 5 empty, and the first course laid as headers (PLANNER_FIELDS): a
    # footing of stones across the wall, the courses above laid along it as before
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, "
    "first course headers": _exit_1x,
    # ... give up after 5 empty, with the candidates settled on a frozen structure (no placed
    # stone simulated; FeasibleConfig.dynamics): the commit checks, which stand the whole
    # structure dynamic, judge whether it bears the chosen stone
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, frozen": _frozen,
    # ... and on the footing of headers
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, "
    "first course headers, frozen": _frozen,
    # ... give up after 5 empty, frozen, and the commit checks judging what the new stone
    # changes (PLANNER_FIELDS; PlannerConfig.commit_baseline): a tall structure creeps by itself
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, frozen, "
    "commit baseline": _frozen,
    # ... give up after 5 empty, frozen, in an engine whose contacts keep their friction anchors
    # (PLANNER_FIELDS; PhysicsConfig.friction_anchor): stones that stick stop creeping
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, frozen, "
    "anchored": _frozen,
    # ... and the commit checks judging what the new stone changes
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, frozen, "
    "anchored, commit baseline": _frozen,
}
PLANNER_FIELDS = {
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 3 empty": {
        "max_empty_trials": 3
    },
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty": {
        "max_empty_trials": 5
    },
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, "
    "first course headers": {"max_empty_trials": 5, "header_courses": (0,)},
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, frozen": {
        "max_empty_trials": 5
    },
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, "
    "first course headers, frozen": {"max_empty_trials": 5, "header_courses": (0,)},
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, frozen, "
    "commit baseline": {"max_empty_trials": 5, "commit_baseline": True},
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, frozen, "
    "anchored": {"max_empty_trials": 5, "physics": PhysicsConfig(friction_anchor=True)},
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, frozen, "
    "anchored, commit baseline": {
        "max_empty_trials": 5,
        "physics": PhysicsConfig(friction_anchor=True),
        "commit_baseline": True,
    },
}
"""The :class:`~drystack.planner.PlannerConfig` fields a setting changes, beside its feasible
settings (:data:`SETTINGS`)."""


RESEATED = ", reseated"
"""A setting's name with this after it: the same settings with ``PlannerConfig.reseat``."""
WORKERS = re.compile(r", (\d+) workers$")
"""A setting's name (reseated or not) with ``, N workers`` after it: the same settings, each
placement's candidates evaluated by a pool of N processes (the same plan, bit for bit)."""


def split_setting(name: str) -> tuple[str, bool, int]:
    """A setting's name as (a name of :data:`SETTINGS`, reseated, workers)."""
    workers = 1
    if m := WORKERS.search(name):
        name, workers = name[: m.start()], int(m.group(1))
    return name.removesuffix(RESEATED), name.endswith(RESEATED), workers


def setting_name(name: str) -> str:
    """``--setting``'s type: a name of :data:`SETTINGS`, with ``, reseated`` and/or ``, N
    workers`` after it."""
    base, _, workers = split_setting(name)
    if base not in SETTINGS:
        raise argparse.ArgumentTypeError(
            f"unknown setting {name!r}: a name of SETTINGS in speed.py, then optionally "
            "', reseated', then ', N workers' (N >= 2)"
        )
    if WORKERS.search(name) and workers < 2:
        raise argparse.ArgumentTypeError(f"{name!r}: a pool needs 2 workers or more")
    return name


def wall_config(setting: str, budget: int | None = None) -> PlannerConfig:
    """The planner's settings of the named setting (:data:`SETTINGS`, :data:`PLANNER_FIELDS`,
    :data:`RESEATED`), with a budget of candidates per placement."""
    base = PlannerConfig()
    setting, reseat, _ = split_setting(setting)
    config = replace(
        base,
        feasible=SETTINGS[setting](base.feasible),
        max_candidates_per_placement=budget,
        reseat=reseat,
        **PLANNER_FIELDS.get(setting, {}),
    )
    if setting == "paper":  # the paper's support polygon: the engine's contact points
        config = replace(config, support=SupportConfig(method="contacts"))
    return config


LONG_WALL = Wall(length_m=1.0, courses=6)
"""The long wall (issue 7's 1 m, 6 courses)."""


def default_stones(wall: Wall, kind: str = "shale") -> int:
    """How many stones the benchmark plans ``wall`` from unless told: 24 for the default wall,
    80 of shale or 120 of another kind for the long one."""
    if wall == Wall():
        return 24
    return 80 if kind == "shale" else 120


def run_folder(
    setting: str,
    seed: int,
    wall: Wall,
    budget: int | None = None,
    runs_dir: Path = RUNS,
    kind: str = "shale",
    n_stones: int | None = None,
) -> Path:
    """Where one wall of ``setting`` is kept: named by a hash of its settings, so that a
    changed default is planned afresh (and by the stones' kind, but for shale, and their
    number, but for :func:`default_stones`)."""
    key = settings_digest(wall_config(setting, budget).to_json())
    name = setting.replace(", ", "-").replace(" ", "-")
    stones = "" if kind == "shale" else f"{kind}-"
    if n_stones is not None and n_stones != default_stones(wall, kind):
        name += f"-{n_stones}-stones"
    return runs_dir / f"{stones}{name}-{wall.length_m:g}m-{wall.courses}c-{key}-seed-{seed}"


def plan_one(
    setting: str,
    seed: int,
    wall: Wall,
    n_stones: int,
    budget: int | None = None,
    runs_dir: Path = RUNS,
    kind: str = "shale",
) -> dict:
    """Plan and verify one wall of ``n_stones`` generated stones of ``kind``; the result is
    kept on disk so that a rerun resumes."""
    config = wall_config(setting, budget)
    folder = run_folder(setting, seed, wall, budget, runs_dir, kind, n_stones)
    done = folder / "result.json"
    stones = [
        stone_from_mesh(generate_mesh(kind, seed, i), f"{kind}-{i:03d}") for i in range(n_stones)
    ]
    stone_hash = stone_set_hash(stones)
    result = json.loads(done.read_text()) if done.exists() else {}
    # (a wall kept without the stones' hash, or of stones the code has changed since, is planned
    # again)
    if result.get("stone_set_sha256") == stone_hash:
        if "verify_max_m" not in result and (folder / "plan.json").exists():
            # kept before walls were verified at their own engine settings (and the largest
            # displacement kept): verified again
            result |= verified(load_plan(folder / "plan.json"))
            atomic_write_json(done, result)
        return result
    workers = split_setting(setting)[2]
    with candidate_pool(workers) as pool:
        # timed from the workers' launch: their start-up (imports, first world) counts, as it
        # does for `drystack wall --workers N`
        t0 = time.perf_counter()
        plan = plan_wall(stones, wall, config=config, seed=seed, pool=pool)
        seconds = time.perf_counter() - t0
    plan = load_plan(save_plan(plan, folder / "plan.json"))
    result = {
        "setting": setting,
        "kind": kind,
        "seed": seed,
        "workers": workers,
        "length_m": wall.length_m,
        "courses": wall.courses,
        "stones_per_course": plan.stones_per_course(),
        "stones": len(plan.steps),
        "candidates": plan.metrics["candidates"],
        "planning_seconds": seconds,
        "seconds_per_stone": seconds / max(1, len(plan.steps)),
        "stone_set_sha256": stone_hash,
    } | verified(plan)
    atomic_write_json(done, result)
    return result


def verified(plan) -> dict:
    """``plan`` verified (5 s, 10 mm) at the engine settings it records, as ``drystack verify``
    rebuilds it, timed; where those are not the default ones, also at the default ones (a
    stricter test where they stop the engine's creep)."""
    t0 = time.perf_counter()
    physics = planned_physics(plan)
    ver = verify(plan, seconds=5.0, tolerance_m=0.01, physics=physics)
    out = {
        "verify_passed": ver.passed,
        "verify_max_m": ver.max_displacement_m,
        "verify_seconds": time.perf_counter() - t0,
    }
    if physics != PhysicsConfig():
        default = verify(plan, seconds=5.0, tolerance_m=0.01)
        out["verify_default_engine_passed"] = default.passed
        out["verify_default_engine_max_m"] = default.max_displacement_m
    return out


def walls_section(seeds, n_stones, settings=tuple(SETTINGS), runs_dir: Path = RUNS):
    rows, payload = [], []
    # seed by seed, each with every setting: the machine's speed drifts (the same wall took
    # 56-88 s here within an hour), and so every setting sees the same drift
    settings = tuple(dict.fromkeys(settings))  # a setting named twice is planned once
    runs = {setting: [] for setting in settings}
    for s in seeds:
        for setting in settings:
            r = plan_one(setting, s, Wall(), n_stones, runs_dir=runs_dir)
            path = run_folder(setting, s, Wall(), runs_dir=runs_dir, n_stones=n_stones)
            path = path / "plan.json"
            if path.exists():  # walls cached before plans were kept have no joints column
                r = r | {"joint_offsets_m": joint_offsets(load_plan(path), Wall())}
            runs[setting].append(r)
    paper = runs.get("paper")

    def seconds(res):
        return sum(r["planning_seconds"] for r in res)

    def per_stone(res):
        return seconds(res) / max(1, sum(r["stones"] for r in res))

    for setting, res in runs.items():
        payload += res
        stones = sum(r["stones"] for r in res)
        n = Wall().courses
        courses = np.mean(
            [r["stones_per_course"] + [0] * (n - len(r["stones_per_course"])) for r in res], axis=0
        )
        rows.append(
            [
                setting,
                len(res),
                " ".join(f"{c:.1f}" for c in courses),
                f"{stones / len(res):.1f}",
                f"{sum(r['verify_passed'] for r in res)}/{len(res)}",
                broken(res),
                f"{sum(r['candidates'] for r in res) / len(res):.0f}",
                f"{seconds(res) / len(res):.0f}",
                f"{per_stone(res):.1f}",
                f"{seconds(paper) / seconds(res):.1f}x" if paper else "",
                f"{per_stone(paper) / per_stone(res):.1f}x" if paper else "",
            ]
        )
    speedups = {
        setting: {
            "per_wall": seconds(paper) / seconds(res),
            "per_stone": per_stone(paper) / per_stone(res),
        }
        for setting, res in runs.items()
        if paper
    }
    table = print_table(
        f"The default wall (0.32 m, 4 courses), seeds {seeds[0]}-{seeds[-1]}: paper-faithful vs "
        "fast settings",
        [
            "settings",
            "walls",
            "mean stones per course",
            "stones/wall",
            "verify",
            "joints broken",
            "candidates/wall",
            "s/wall",
            "s/stone",
            "speed-up / wall",
            "speed-up / stone",
        ],
        rows,
    )
    return table, {"walls": payload, "speedups": speedups}


def verdict(run: dict) -> str:
    """A wall's verify result, and at the default engine settings where it was planned with
    others."""
    out = f"{'passed' if run['verify_passed'] else 'FAILED'} ({run['verify_max_m'] * 1e3:.1f} mm"
    default = run.get("verify_default_engine_passed")
    if default is not None:
        out += (
            f"; {'passed' if default else 'FAILED'} at the default engine, "
            f"{run['verify_default_engine_max_m'] * 1e3:.1f} mm"
        )
    return out + ")"


def long_wall_section(
    seed: int,
    n_stones: int,
    budget: int,
    runs_dir: Path = RUNS,
    kind: str = "shale",
    settings: tuple[str, ...] = (),
):
    """The long wall (1 m, 6 courses) of ``n_stones`` stones of ``kind``, planned with each of
    ``settings`` (none: :data:`LONG_WALL_SETTINGS`)."""
    wall = LONG_WALL
    runs = [
        plan_one(setting, seed, wall, n_stones, budget, runs_dir, kind)
        for setting in dict.fromkeys(settings or LONG_WALL_SETTINGS)
    ]
    table = print_table(
        f"A long wall (1 m, 6 courses, seed {seed}, {n_stones} {kind} stones), a budget of "
        f"{budget} candidates per placement",
        [
            "settings",
            "stones per course",
            "stones",
            "verify",
            "candidates",
            "planning s",
            "s/stone",
            "verify s",
        ],
        [
            [
                r["setting"],
                "-".join(str(n) for n in r["stones_per_course"]),
                r["stones"],
                verdict(r),
                r["candidates"],
                f"{r['planning_seconds']:.0f}",
                f"{r['seconds_per_stone']:.1f}",
                f"{r['verify_seconds']:.0f}",
            ]
            for r in runs
        ],
    )
    return table, runs


LONG_WALL_SETTINGS = (
    "fast",
    "fast" + RESEATED,
    "fast, 3 per position, hull heights, no hold, exit 1x" + RESEATED,
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty" + RESEATED,
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, "
    "first course headers" + RESEATED,
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, frozen"
    + RESEATED,
    "fast, 3 per position, hull heights, no hold, exit 1x, give up after 5 empty, "
    "first course headers, frozen" + RESEATED,
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    # 6: the least that completes the candidates' neighbourhood (three columns of two); at 5
    # the column beside the one they are released on is one stone high
    ap.add_argument("--ks", default="6,10,20,40")
    ap.add_argument("--candidates", type=int, default=96, help="candidates per (K, sampler)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--walls", type=non_negative_int, default=2, help="default walls per setting (0: none)"
    )
    ap.add_argument(
        "--long-wall",
        action="store_true",
        help="also plan the 1 m, 6-course wall (LONG_WALL_SETTINGS)",
    )
    only = ap.add_mutually_exclusive_group()
    only.add_argument(
        "--no-candidates",
        action="store_true",
        help="skip the candidates section: whole walls only, --walls of each setting and with "
        "--long-wall the long wall (results/speed-walls.{md,json})",
    )
    only.add_argument(
        "--only-long-wall",
        action="store_true",
        help="plan only the long wall, seed 1 (results/speed-long-wall.{md,json}; with "
        "--long-wall-kind, speed-long-wall-KIND)",
    )
    ap.add_argument("--stones", type=positive_int, default=24, help="stones per default wall")
    ap.add_argument(
        "--setting",
        action="append",
        type=setting_name,
        help="plan the default walls with this setting (repeatable; default: all of them): a "
        "name of SETTINGS, optionally with ', reseated' and ', N workers' after it",
    )
    ap.add_argument(
        "--runs",
        default=RUNS.name,
        help="the folder under results/ that keeps every wall planned (default: %(default)s); "
        "another one plans (and times) them all again",
    )
    ap.add_argument(
        "--name",
        help="the results' file name under results/ (default: speed, speed-walls or "
        "speed-long-wall)",
    )
    ap.add_argument(
        "--long-wall-budget",
        type=positive_int,
        default=480,
        help="candidates per placement, long wall",
    )
    ap.add_argument(
        "--long-wall-kind",
        choices=KINDS,
        default="shale",
        help="the long wall's stones (default: %(default)s)",
    )
    ap.add_argument(
        "--long-wall-stones",
        type=positive_int,
        default=None,
        help="stones for the long wall (default: 80 shale stones, 120 of another kind)",
    )
    args = ap.parse_args()
    if not re.fullmatch(r"speed-runs[\w.-]*", args.runs):
        ap.error(f"--runs must name a folder speed-runs... under results/, got {args.runs!r}")
    runs_dir = RESULTS / args.runs
    if args.no_candidates and not (args.walls or args.long_wall):
        ap.error("--no-candidates needs --walls 1 or more, or --long-wall")
    ks = [int(k) for k in args.ks.split(",")]
    t0 = time.perf_counter()
    tables, payload = [], {}
    if not (args.only_long_wall or args.no_candidates):
        table, payload["candidates"] = cached_candidates_section(
            ks, args.candidates, args.seed, runs_dir
        )
        tables.append(table)
    if args.walls and not args.only_long_wall:
        seeds = list(range(1, args.walls + 1))
        table, payload["walls"] = walls_section(
            seeds, args.stones, args.setting or tuple(SETTINGS), runs_dir
        )
        tables.append(table)
    if args.long_wall or args.only_long_wall:
        kind = args.long_wall_kind
        n_stones = args.long_wall_stones or default_stones(LONG_WALL, kind)
        # --only-long-wall plans it with --setting's settings where any are named
        settings = tuple(args.setting or ()) if args.only_long_wall else ()
        table, payload["long_wall"] = long_wall_section(
            1, n_stones, args.long_wall_budget, runs_dir, kind, settings
        )
        tables.append(table)
    payload["seconds"] = time.perf_counter() - t0
    name = args.name or (
        (
            "speed-long-wall"
            if args.long_wall_kind == "shale"
            else f"speed-long-wall-{args.long_wall_kind}"
        )
        if args.only_long_wall
        else "speed-walls"
        if args.no_candidates
        else "speed"
    )
    path = write_result(name, payload, "\n\n".join(tables))
    print(f"\nwrote {path} ({payload['seconds']:.0f} s)")


def cached_candidates_section(
    ks: list[int], n: int, seed: int, runs_dir: Path = RUNS
) -> tuple[str, list]:
    """The candidates section, from ``runs_dir`` where it was run with these settings."""
    samplers = settings_digest(SAMPLERS)  # a changed set of samplers is run again
    cached = runs_dir / f"candidates-{','.join(map(str, ks))}-{n}-{seed}-{samplers}.json"
    if cached.exists():
        kept = json.loads(cached.read_text())
        print(kept["table"])
        return kept["table"], kept["runs"]
    stones = [
        stone_from_mesh(generate_mesh("shale", seed, i), f"shale-{i:03d}")
        for i in range(int(max(ks) * (1 + SPARE_STONES)) + 4)
    ]
    structure_stones, candidates = stones[:-4], stones[-4:]
    table, runs = candidates_section(structure_stones, candidates, ks, n, seed)
    atomic_write_json(cached, {"table": table, "runs": runs})
    return table, runs


if __name__ == "__main__":
    main()
