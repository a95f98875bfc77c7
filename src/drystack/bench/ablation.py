"""The ablation of the paper's tower filter (issue 8): which of its filters carries the gain.

Every variant plans the same towers: tower ``i`` of every variant starts from the same seed
(stone order, release orientations, choices drawn from it), on the same stones, so the
variants are compared tower by tower (a paired difference against the paper's filter). The
variants (:data:`VARIANTS`): the paper's filter as it is; each of its three filters removed;
the filters in reverse order; no filter at all (a random feasible pose: the reference); and
the paper's filter with the other support polygon (contact points against geometry).

Files in the output folder, as for ``drystack bench towers`` (resumable the same way):
``run.json``, ``towers.csv`` (one row per finished tower, ``method`` naming the variant),
``ablation.md`` (the table) and ``ablation.png`` (mean stones per variant with its 95 % CI).
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from drystack.bench.towers import (
    Experiment,
    TowerJob,
    mean_ci95,
    summarise,
    tower_seed,
)
from drystack.fileio import atomic_write_bytes, atomic_write_text
from drystack.policies import TOWER_FILTERS
from drystack.towers import TowerConfig


@dataclass(frozen=True)
class Variant:
    """The tower filters applied, in order, and the support polygon's method."""

    filters: tuple[str, ...]
    support: str
    label: str = ""
    planner: tuple[tuple[str, object], ...] = ()


def variants(config: TowerConfig) -> dict[str, Variant]:
    """The ablation's variants by name, the paper's filter first; the support variant is the
    method the experiment's ``config`` does not use, and where the planner tries the broadest
    stones first or verifies each placement (``broad-filter``'s planner), a variant each without
    that."""
    d = config.support.method
    other = "geometric" if d == "contacts" else "contacts"
    out = {"paper": Variant(TOWER_FILTERS, d, "the paper's filter (area, distance, slope)")}
    for name in TOWER_FILTERS:
        kept = tuple(f for f in TOWER_FILTERS if f != name)
        out[f"no-{name}"] = Variant(kept, d, f"without the {name} filter")
    out["reversed"] = Variant(TOWER_FILTERS[::-1], d, "reversed order (slope, distance, area)")
    out["no-filter"] = Variant((), d, "no filter (a random feasible pose)")
    out[f"support-{other}"] = Variant(TOWER_FILTERS, other, f"the paper's filter, {other} support")
    if config.stone_order != "random":
        out["random-order"] = Variant(
            TOWER_FILTERS, d, "stones tried in random order", (("stone_order", "random"),)
        )
    if config.verify_commit_s > 0:
        out["no-verify-commit"] = Variant(
            TOWER_FILTERS, d, "placements not verified as rebuilt", (("verify_commit_s", 0.0),)
        )
    return out


@dataclass(frozen=True)
class AblationExperiment(Experiment):
    """A tower experiment whose "methods" are the ablation's variants (:func:`variants`), every
    variant's tower ``i`` seeded alike."""

    def settings(self) -> dict:
        return {**super().settings(), "ablation": True}

    def variant(self, name: str) -> Variant:
        table = variants(self.config)
        if name not in table:
            raise ValueError(f"unknown ablation variant '{name}' (choose from {', '.join(table)})")
        return table[name]

    def job(self, method: str, index: int, stream: str = "ablation") -> TowerJob:
        v = self.variant(method)
        config = self.config
        if v.support != config.support.method:
            config = replace(config, support=replace(config.support, method=v.support))
        config = replace(config, **dict(v.planner))
        return TowerJob(
            method,
            index,
            tower_seed(self.seed, "ablation", index, stream),
            self.stones,
            self.tower,
            config,
            None,
            self.local_search,
            self.verify_seconds,
            self.verify_tolerance_m,
            filters=v.filters,
        )


def paired_difference(
    rows: list[dict], a: str, b: str, group: str = "method", unit: str = "tower"
) -> tuple[int, float, float]:
    """(towers in both, mean of a - b over the towers both ran, half-width of its 95 % paired
    t confidence interval; nan with fewer than two pairs). ``group`` and ``unit`` name the
    rows' variant and index columns (``variant`` and ``wall`` for the wall ablation)."""
    ha = {r[unit]: r["stones"] for r in rows if r[group] == a}
    hb = {r[unit]: r["stones"] for r in rows if r[group] == b}
    common = sorted(set(ha) & set(hb))
    mean, _, ci = mean_ci95(ha[i] - hb[i] for i in common)
    return len(common), mean, ci


def planner_label(planner: tuple[tuple[str, object], ...]) -> str:
    """A variant's planner settings as a table cell."""
    return ", ".join(f"{k} {x}" for k, x in planner) or "as the experiment"


def ablation_markdown(rows: list[dict], table: dict[str, Variant], note: str = "") -> str:
    """The table: per variant, mean stones (95 % CI), the paired difference from the paper's
    filter, and why its towers stopped."""
    summ = {s.method: s for s in summarise(rows)}
    lines = [
        "# Ablation of the paper's tower filter",
        "",
        "| variant | filters, in order | support | planner | towers | mean stones | 95 % CI | "
        "minus the paper's filter (paired) | 95 % CI | stopped because |",
        "|---|---|---|---|---:|---:|---:|---:|---:|---|",
    ]
    for name, v in table.items():
        s = summ.get(name)
        if s is None:
            continue
        stops = ", ".join(f"{k} {n}" for k, n in sorted(s.stops.items(), key=lambda kv: -kv[1]))
        if name == "paper":
            diff = ci = ""
        else:
            _, d, h = paired_difference(rows, name, "paper")
            diff = f"{d:+.2f}"
            ci = "" if math.isnan(h) else f"{d - h:+.2f} to {d + h:+.2f}"
        lines.append(
            f"| {name} | {', '.join(v.filters) or '(none)'} | {v.support} | "
            f"{planner_label(v.planner)} | "
            f"{s.towers} | {s.mean:.2f} | {s.low:.2f} - {s.high:.2f} | {diff} | {ci} | {stops} |"
        )
    if note:
        lines += ["", note.strip()]
    return "\n".join(lines) + "\n"


def ablation_png(rows: list[dict], table: dict[str, Variant], path: Path, title: str = "") -> Path:
    """Mean stones per variant with its 95 % CI, the paper's filter as a reference line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    summ = {s.method: s for s in summarise(rows)}
    names = [n for n in table if n in summ]
    fig, ax = plt.subplots(figsize=(7.5, 0.45 * len(names) + 1.4))
    y = np.arange(len(names))[::-1]
    means = np.array([summ[n].mean for n in names])
    err = np.array([0.0 if math.isnan(summ[n].ci95) else summ[n].ci95 for n in names])
    colours = ["tab:blue" if n == "paper" else "tab:gray" for n in names]
    ax.barh(y, means, xerr=err, color=colours, capsize=3, alpha=0.85)
    if "paper" in summ:
        ax.axvline(summ["paper"].mean, color="tab:blue", lw=1, ls="--")
    ax.set_yticks(y)
    ax.set_yticklabels([f"{n} ({summ[n].towers})" for n in names])
    ax.set_xlabel("mean stones per tower (95 % CI)")
    ax.grid(axis="x", alpha=0.3)
    ax.set_title(title or "Ablation of the paper's tower filter (towers per variant)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def write_ablation_reports(
    rows: list[dict], table: dict[str, Variant], out: Path, note: str = ""
) -> tuple[Path, Path]:
    md = atomic_write_text(out / "ablation.md", ablation_markdown(rows, table, note))
    png = ablation_png(rows, table, out / "ablation.png")
    return md, png
