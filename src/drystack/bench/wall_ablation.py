"""The ablation of the paper's wall filter (issue 8): which of Filters 1-5 carries the walls.

As :mod:`drystack.bench.ablation` does for towers: every variant plans the same walls (wall
``i`` of every variant from the same seed, on the same stones), each is verified (it must
stand when rebuilt from its poses) and shaken (a lateral base excitation), and the variants are
compared wall by wall. The variants (:func:`wall_variants`): the paper's filter as it is; each
of its five filters removed; the five in reverse order; no filter (a random feasible pose); the
paper's filter with the other support polygon; and the paper's filter with the broadest stones
tried first (the stone order of the tower method ``broad-filter``).

Files in the output folder: ``run.json`` (the settings; a rerun with other settings is refused),
``walls.csv`` (one row per finished wall: a rerun resumes), ``wall-ablation.md`` and
``wall-ablation.png``.
"""

from __future__ import annotations

import io
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from drystack.bench.ablation import paired_difference, planner_label
from drystack.bench.executor import Executor
from drystack.bench.towers import (
    check_run_folder,
    mean_ci95,
    read_csv_rows,
    run_missing,
    stone_set_hash,
    tower_seed,
    write_csv_rows,
)
from drystack.errors import DrystackError
from drystack.fileio import atomic_write_bytes, atomic_write_text
from drystack.planner import PlannerConfig, plan_wall
from drystack.policies import WALL_FILTERS, WallFilter
from drystack.stones import Stone
from drystack.targets import Wall
from drystack.verify import shake, verify

RUN_FORMAT = "drystack.wall-ablation/1"

CSV_FIELDS = (
    "variant",
    "wall",
    "seed",
    "stones",
    "planned",
    "per_course",
    "complete",
    "verified",
    "max_displacement_mm",
    "shake_survived",
    "shake_failure_s",
    "candidates",
    "seconds",
)

INT_FIELDS = (
    "wall",
    "seed",
    "stones",
    "planned",
    "complete",
    "verified",
    "shake_survived",
    "candidates",
)

MIN_COURSE_STONES = 3
"""A wall is complete when every course has at least this many stones (the paper's 3-5)."""


@dataclass(frozen=True)
class WallVariant:
    """The wall filters applied, in order, the support polygon's method, and the planner
    settings the variant changes (``planner``: (field of PlannerConfig, value) pairs)."""

    filters: tuple[str, ...]
    support: str
    label: str = ""
    planner: tuple[tuple[str, object], ...] = ()


def wall_variants(
    config: PlannerConfig,
    shake_m: float = 0.002,
    shake_hz: float = 2.0,
    shake_s: float = 5.0,
    tolerance_m: float = 0.01,
) -> dict[str, WallVariant]:
    """The variants by name, the paper's filter first; the support variant is the method the
    planner's ``config`` does not use, and the stone-order variant the order it does not use
    (``broad-first``, or ``random-order`` where ``config`` tries the broadest first). Unless
    ``config`` already does, ``shake-commit`` keeps a placement only if the wall so far
    survives the shake the walls are judged by (``shake_m`` at ``shake_hz`` for ``shake_s``,
    no stone more than ``tolerance_m`` off)."""
    d = config.support.method
    other = "geometric" if d == "contacts" else "contacts"
    out = {"paper": WallVariant(WALL_FILTERS, d, "the paper's filter (Filters 1-5)")}
    for name in WALL_FILTERS:
        kept = tuple(f for f in WALL_FILTERS if f != name)
        out[f"no-{name}"] = WallVariant(kept, d, f"without the {name} filter")
    out["reversed"] = WallVariant(WALL_FILTERS[::-1], d, "Filters 5 to 1")
    out["no-filter"] = WallVariant((), d, "no filter (a random feasible pose)")
    out[f"support-{other}"] = WallVariant(
        WALL_FILTERS, other, f"the paper's filter, {other} support"
    )
    # the stone order of the tower method broad-filter, or back to Algorithm 3's
    if config.stone_order == "random":
        out["broad-first"] = WallVariant(
            WALL_FILTERS, d, "the broadest stones tried first", (("stone_order", "broad-first"),)
        )
    else:
        out["random-order"] = WallVariant(
            WALL_FILTERS, d, "stones tried in random order", (("stone_order", "random"),)
        )
    if config.shake_commit_m == 0:
        out["shake-commit"] = WallVariant(
            WALL_FILTERS,
            d,
            "placements kept only if the wall so far survives the shake",
            (
                ("shake_commit_m", shake_m),
                ("shake_commit_hz", shake_hz),
                ("shake_commit_s", shake_s),
                ("shake_commit_tolerance_m", tolerance_m),
            ),
        )
    return out


@dataclass(frozen=True)
class WallJob:
    """One wall of the ablation: everything a worker process needs."""

    variant: str
    wall_index: int
    seed: int
    stones: tuple[Stone, ...]
    wall: Wall
    config: PlannerConfig
    filters: tuple[str, ...]
    verify_seconds: float
    verify_tolerance_m: float
    shake_amplitude_m: float
    shake_frequency_hz: float
    shake_seconds: float


def run_wall(job: WallJob) -> dict:
    """Plan one wall, verify it and shake it; its ``walls.csv`` row."""
    t0 = time.perf_counter()
    plan = plan_wall(
        list(job.stones), job.wall, WallFilter(filters=job.filters), job.config, seed=job.seed
    )
    ver = verify(plan, seconds=job.verify_seconds, tolerance_m=job.verify_tolerance_m)
    sh = shake(
        plan,
        amplitude_m=job.shake_amplitude_m,
        frequency_hz=job.shake_frequency_hz,
        seconds=job.shake_seconds,
        tolerance_m=job.verify_tolerance_m,
    )
    per = plan.stones_per_course()
    return {
        "variant": job.variant,
        "wall": job.wall_index,
        "seed": job.seed,
        # as the tower experiment counts its height: the stones that stand rebuilt from the plan
        "stones": sum(d.displacement_m <= job.verify_tolerance_m for d in ver.stones),
        "planned": len(plan.steps),
        "per_course": " ".join(str(n) for n in per),
        "complete": int(len(per) == job.wall.courses and min(per) >= MIN_COURSE_STONES),
        "verified": int(ver.passed),
        "max_displacement_mm": round(1000 * ver.max_displacement_m, 2),
        "shake_survived": int(not sh.failed),
        "shake_failure_s": "" if sh.failure_time_s is None else round(sh.failure_time_s, 2),
        "candidates": plan.metrics["candidates"],
        "seconds": round(time.perf_counter() - t0, 2),
    }


@dataclass(frozen=True)
class WallAblation:
    """The settings of one wall ablation (what ``run.json`` records)."""

    stones: tuple[Stone, ...]
    seed: int = 0
    wall: Wall = Wall()
    config: PlannerConfig = field(default_factory=PlannerConfig)
    verify_seconds: float = 5.0
    verify_tolerance_m: float = 0.01
    shake_amplitude_m: float = 0.002
    shake_frequency_hz: float = 2.0
    shake_seconds: float = 5.0

    def settings(self) -> dict:
        return {
            "format": RUN_FORMAT,
            "seed": self.seed,
            "stones": [s.id for s in self.stones],
            "stone_set_sha256": stone_set_hash(self.stones),
            "wall": self.wall.to_json(),
            "planner": self.config.to_json(),
            "verify_seconds": self.verify_seconds,
            "verify_tolerance_m": self.verify_tolerance_m,
            "shake": {
                "amplitude_m": self.shake_amplitude_m,
                "frequency_hz": self.shake_frequency_hz,
                "seconds": self.shake_seconds,
            },
        }

    def variants(self) -> dict[str, WallVariant]:
        return wall_variants(
            self.config,
            self.shake_amplitude_m,
            self.shake_frequency_hz,
            self.shake_seconds,
            self.verify_tolerance_m,
        )

    def job(self, name: str, index: int) -> WallJob:
        table = self.variants()
        if name not in table:
            raise DrystackError(f"unknown variant '{name}' (choose from all, {', '.join(table)})")
        v = table[name]
        config = self.config
        if v.support != config.support.method:
            config = replace(config, support=replace(config.support, method=v.support))
        config = replace(config, **dict(v.planner))
        return WallJob(
            name,
            index,
            tower_seed(self.seed, "ablation", index, "wall-ablation"),
            self.stones,
            self.wall,
            config,
            v.filters,
            self.verify_seconds,
            self.verify_tolerance_m,
            self.shake_amplitude_m,
            self.shake_frequency_hz,
            self.shake_seconds,
        )


# ---------------------------------------------------------------------------------------------
# walls.csv


def read_wall_rows(path: Path) -> list[dict]:
    """The rows of a ``walls.csv`` (typed); an empty list when there is no file."""
    convert = {k: int for k in INT_FIELDS} | {"max_displacement_mm": float, "seconds": float}
    rows = read_csv_rows(
        path, "walls.csv", CSV_FIELDS, convert | {"shake_failure_s": _optional_float}
    )
    for row in rows:
        if (row["shake_failure_s"] == "") != bool(row["shake_survived"]):
            raise DrystackError(
                f"{path}: a row of walls.csv is malformed (wall {row['wall']} of "
                f"{row['variant']}: shake_failure_s must be set exactly when shake_survived is 0)"
            )
    return rows


def _optional_float(text: str) -> float | str:
    return float(text) if text else ""


def wanted_rows(rows: list[dict], names: list[str], walls: int) -> list[dict]:
    """The rows of the variants ``names``, walls 0 to ``walls`` - 1."""
    keep = set(names)
    return [r for r in rows if r["variant"] in keep and r["wall"] < walls]


def write_wall_rows(path: Path, rows: list[dict], order: list[str]) -> Path:
    """Write ``walls.csv`` atomically, rows in variant order, then by wall."""
    rank = {n: i for i, n in enumerate(order)}
    return write_csv_rows(
        path,
        rows,
        CSV_FIELDS,
        lambda r: (rank.get(r["variant"], len(rank)), r["variant"], r["wall"]),
    )


def run_wall_ablation(
    experiment: WallAblation,
    names: list[str],
    walls: int,
    out: Path,
    executor: Executor | int = 1,
    progress: Callable[[int, int, dict | None], None] | None = None,
) -> list[dict]:
    """Run (or resume) the ablation into ``out``; every finished wall is in ``walls.csv``
    before the next is reported. Returns the rows of ``names``, ``walls`` each."""
    out.mkdir(parents=True, exist_ok=True)
    check_run_folder(out, experiment, "walls.csv")
    csv_path = out / "walls.csv"
    rows = read_wall_rows(csv_path)
    order = list(experiment.variants())
    # wall by wall across the variants, so that a run cut short has as many of each
    run_missing(
        rows,
        [(n, i) for i in range(walls) for n in names],
        lambda r: (r["variant"], r["wall"]),
        experiment.job,
        run_wall,
        lambda rows: write_wall_rows(csv_path, rows, order),
        executor,
        progress,
    )
    return wanted_rows(rows, names, walls)


# ---------------------------------------------------------------------------------------------
# Reports


@dataclass(frozen=True)
class WallSummary:
    variant: str
    walls: int
    mean_stones: float
    ci95: float
    mean_planned: float
    complete: int
    verified: int
    shake_survived: int


def summarise_walls(rows: list[dict], order: list[str]) -> list[WallSummary]:
    """Per variant, in ``order``: mean stones placed with the half-width of a 95 % t CI, and how
    many walls were complete, verified and survived the shake."""
    out = []
    for name in order:
        mine = [r for r in rows if r["variant"] == name]
        if not mine:
            continue
        mean, _, ci = mean_ci95(r["stones"] for r in mine)
        out.append(
            WallSummary(
                name,
                len(mine),
                mean,
                ci,
                float(np.mean([r["planned"] for r in mine])),
                sum(r["complete"] for r in mine),
                sum(r["verified"] for r in mine),
                sum(r["shake_survived"] for r in mine),
            )
        )
    return out


def paired_wall_difference(rows: list[dict], a: str, b: str) -> tuple[int, float, float]:
    """(walls in both, mean stones of a - b over them, half-width of the paired 95 % t CI)."""
    return paired_difference(rows, a, b, group="variant", unit="wall")


def wall_ablation_markdown(rows: list[dict], table: dict[str, WallVariant], note: str = "") -> str:
    """The table: per variant, mean stones (95 % CI), the paired difference from the paper's
    filter, and the walls complete, verified and surviving the shake."""
    lines = [
        "# Ablation of the paper's wall filter",
        "",
        "| variant | filters, in order | support | planner | walls | mean stones that stood | "
        "95 % CI | minus the paper's filter (paired) | 95 % CI | planned | complete | verified | "
        "survived the shake |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for s in summarise_walls(rows, list(table)):
        v = table[s.variant]
        if s.variant == "paper":
            diff = ci = ""
        else:
            _, d, h = paired_wall_difference(rows, s.variant, "paper")
            diff = "" if math.isnan(d) else f"{d:+.2f}"
            ci = "" if math.isnan(h) else f"{d - h:+.2f} to {d + h:+.2f}"
        band = (
            ""
            if math.isnan(s.ci95)
            else f"{s.mean_stones - s.ci95:.2f} - {s.mean_stones + s.ci95:.2f}"
        )
        lines.append(
            f"| {s.variant} | {', '.join(v.filters) or '(none)'} | {v.support} | "
            f"{planner_label(v.planner)} | {s.walls} | "
            f"{s.mean_stones:.2f} | {band} | {diff} | {ci} | {s.mean_planned:.2f} | "
            f"{s.complete}/{s.walls} | "
            f"{s.verified}/{s.walls} | {s.shake_survived}/{s.walls} |"
        )
    if note:
        lines += ["", note.strip()]
    return "\n".join(lines) + "\n"


def wall_ablation_png(rows: list[dict], table: dict[str, WallVariant], path: Path) -> Path:
    """Mean stones per variant (95 % CI) beside the share of its walls that survived the shake."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    summ = summarise_walls(rows, list(table))
    y = np.arange(len(summ))[::-1]
    fig, (ax, bx) = plt.subplots(
        1, 2, figsize=(9.5, 0.45 * len(summ) + 2.0), sharey=True, layout="constrained"
    )
    colours = ["tab:blue" if s.variant == "paper" else "tab:gray" for s in summ]
    err = [0.0 if math.isnan(s.ci95) else s.ci95 for s in summ]
    ax.barh(y, [s.mean_stones for s in summ], xerr=err, color=colours, capsize=3, alpha=0.85)
    ax.set_yticks(y)
    ax.set_yticklabels([f"{s.variant} ({s.walls})" for s in summ])
    ax.set_xlabel("mean stones that stood per wall (95 % CI)")
    bx.barh(y, [s.shake_survived / s.walls for s in summ], color=colours, alpha=0.85)
    bx.set_xlim(0, 1)
    bx.set_xlabel("walls that survived the shake")
    for a in (ax, bx):
        a.grid(axis="x", alpha=0.3)
    fig.suptitle("Ablation of the paper's wall filter (walls per variant)")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def write_wall_ablation_reports(
    rows: list[dict], table: dict[str, WallVariant], out: Path, note: str = ""
) -> tuple[Path, Path]:
    md = atomic_write_text(out / "wall-ablation.md", wall_ablation_markdown(rows, table, note))
    png = wall_ablation_png(rows, table, out / "wall-ablation.png")
    return md, png
