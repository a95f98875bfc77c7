"""The tower experiment of the paper (Section 4.2.1, Fig. 5 and Table 1).

For each method (the baselines of Furrer et al. and the paper's tower filter) it plans a number
of towers from the same stone set, each with its own random draws (stone order, release
orientations, choices), seeded by (seed, method, tower index) alone, so that a tower's result
does not depend on which others ran, in what order, or in how many processes. A tower's height
is the number of its stones that stand when the plan is rebuilt in a fresh world
(:func:`drystack.towers.verified_height`).

Files in the output folder:

- ``run.json``: the settings; a later run into the same folder must have the same ones.
- ``towers.csv``: one row per finished tower, rewritten atomically after each, so an interrupted
  run resumes where it stopped (finished (method, tower) pairs are skipped).
- ``table1.md``: mean stones per method with a 95 % confidence interval, beside the paper's.
- ``fig5.png``: per method, the percentage of towers of each height and the cumulative one.
"""

from __future__ import annotations

import csv
import io
import math
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drystack import __version__
from drystack.bench.executor import Executor
from drystack.errors import DrystackError
from drystack.fileio import atomic_write_bytes, atomic_write_json, atomic_write_text, sha256_bytes
from drystack.policies import (
    EXTRA_TOWER_METHODS,
    TOWER_METHODS,
    CostWeights,
    TowerFilter,
    tower_policy,
)
from drystack.stones import Stone
from drystack.targets import Tower
from drystack.towers import TowerConfig, method_config, plan_tower, verified_height

RUN_FORMAT = "drystack.towers/1"
WEIGHTS_FORMAT = "drystack.weights/1"

PAPER_TABLE1 = {
    "random": 3.4565,
    "area": 4.3944,
    "kinetic-energy": 4.0845,
    "distance": 3.9362,
    "deviation-mult": 3.2,
    "deviation-div": 4.0207,
    "weighted": 4.75,
    "proposed": 5.4118,
}
"""Table 1 of the paper: average stones per tower, 150 towers per method."""

LABELS = {
    "random": "random",
    "area": "area",
    "kinetic-energy": "kinetic energy",
    "distance": "distance",
    "deviation-mult": "deviation (m)",
    "deviation-div": "deviation (d)",
    "weighted": "weighted cost",
    "proposed": "proposed (filter)",
    "broad-filter": "broad-first filter (beyond the paper)",
    "broad-lean": "broad-first, lean filter (beyond the paper)",
    "broad-robust": "broad-first filter, firmest in a shake (beyond the paper)",
    "broad-area": "broad-first filter, broadest support (beyond the paper)",
    "broad-lookahead": "broad-first filter, most poses for the next stones (beyond the paper)",
    "broad-lookahead-verified": "broad-first filter, most poses for the next stones, verified",
    "lookahead": "look-ahead (beyond the paper)",
}

CSV_FIELDS = (
    "method",
    "tower",
    "seed",
    "stones",
    "planned",
    "stop_reason",
    "trials",
    "candidates",
    "feasible",
    "unstable_commits",
    "local_search_drops",
    "seconds",
)


@dataclass(frozen=True)
class TowerJob:
    """One tower of the experiment: everything a worker process needs."""

    method: str
    tower_index: int
    seed: int
    stones: tuple[Stone, ...]
    tower: Tower
    config: TowerConfig
    weights: CostWeights | None = None
    local_search: bool = True
    verify_seconds: float = 5.0
    verify_tolerance_m: float = 0.01
    filters: tuple[str, ...] | None = None


def tower_seed(seed: int, method: str, tower_index: int, stream: str = "experiment") -> int:
    """The seed of one tower, from the experiment's seed, the method and the tower's index
    (``stream`` keeps the tuning towers apart from the evaluated ones)."""
    ss = np.random.SeedSequence(
        [seed, zlib.crc32(stream.encode()), zlib.crc32(method.encode()), tower_index]
    )
    return int(ss.generate_state(1, np.uint64)[0] >> np.uint64(1))


def run_tower(job: TowerJob) -> dict:
    """Plan one tower and verify it; its ``towers.csv`` row."""
    import time

    t0 = time.perf_counter()
    if job.filters is not None:  # an ablation variant of the paper's tower filter
        policy = TowerFilter(job.filters)
    else:
        policy = tower_policy(job.method, job.weights, job.local_search)
    plan = plan_tower(list(job.stones), job.tower, policy, job.config, seed=job.seed)
    stood = verified_height(plan, job.verify_seconds, job.verify_tolerance_m, job.config.physics)
    m = plan.metrics
    return {
        "method": job.method,
        "tower": job.tower_index,
        "seed": job.seed,
        "stones": stood,
        "planned": m["stones_placed"],
        "stop_reason": m["stop_reason"] if stood == m["stones_placed"] else "verify_failed",
        "trials": m["trials"],
        "candidates": m["candidates"],
        "feasible": m["feasible"],
        "unstable_commits": m["unstable_commits"],
        "local_search_drops": m["local_search_drops"],
        "seconds": round(time.perf_counter() - t0, 2),
    }


def run_jobs(
    jobs: list[TowerJob],
    executor: Executor | int = 1,
    on_result: Callable[[dict], None] | None = None,
) -> list[dict]:
    """Run towers on ``executor`` (an int: that many local processes; 1: this process); results
    in the order of ``jobs`` (each is independent of the others, so the numbers are the same
    either way). ``on_result`` is called as each finishes."""
    if isinstance(executor, int):
        executor = Executor(workers=executor)
    return executor.map(run_tower, jobs, on_result)


# ---------------------------------------------------------------------------------------------
# towers.csv


def read_csv_rows(
    path: Path, kind: str, fields: Iterable[str], convert: dict[str, Callable]
) -> list[dict]:
    """The rows of a results CSV of ``kind`` (e.g. ``towers.csv``; ``fields`` its columns,
    ``convert`` the typed ones by column; the others stay strings); an empty list when there
    is no file. A file without those columns, or a row that is short or that a converter
    refuses (``ValueError``, ``TypeError``), is a one-line :class:`DrystackError`."""
    if not path.exists():
        return []
    fields = tuple(fields)
    try:
        reader = csv.DictReader(io.StringIO(path.read_text(encoding="utf-8")))
        if reader.fieldnames is None or set(fields) - set(reader.fieldnames):
            raise DrystackError(f"{path}: not a {kind} (its columns are {reader.fieldnames})")
        return [{k: convert[k](r[k]) if k in convert else r[k] for k in fields} for r in reader]
    except (ValueError, KeyError, TypeError, UnicodeDecodeError, csv.Error) as e:
        raise DrystackError(f"{path}: a row of {kind} is malformed ({e})") from None


def write_csv_rows(path: Path, rows: Iterable[dict], fields: Iterable[str], key: Callable) -> Path:
    """Write a results CSV atomically, its rows sorted by ``key``."""
    fields = tuple(fields)
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    w.writeheader()
    for r in sorted(rows, key=key):
        w.writerow({k: r[k] for k in fields})
    return atomic_write_text(path, buf.getvalue())


def read_rows(path: Path) -> list[dict]:
    """The rows of a ``towers.csv`` (typed); an empty list when there is no file."""
    convert = {k: int for k in CSV_FIELDS if k not in ("method", "stop_reason", "seconds")}
    return read_csv_rows(path, "towers.csv", CSV_FIELDS, {**convert, "seconds": float})


def write_rows(path: Path, rows: Iterable[dict]) -> Path:
    """Write ``towers.csv`` atomically, rows in method order, then by tower."""
    order = {m: i for i, m in enumerate((*TOWER_METHODS, *EXTRA_TOWER_METHODS))}
    return write_csv_rows(
        path, rows, CSV_FIELDS, lambda r: (order.get(r["method"], 99), r["method"], r["tower"])
    )


# ---------------------------------------------------------------------------------------------
# Statistics, Table 1, Fig. 5


def t_quantile_975(dof: int) -> float:
    """The 97.5 % quantile of Student's t with ``dof`` degrees of freedom."""
    from scipy.stats import t

    return float(t.ppf(0.975, dof))


def mean_ci95(values: Iterable[float]) -> tuple[float, float, float]:
    """(mean, sample s.d., half-width of the 95 % t confidence interval of the mean); the s.d.
    and half-width are nan with fewer than two values, the mean with none."""
    h = np.asarray(list(values), dtype=float)
    if len(h) < 2:
        return (float(h.mean()) if len(h) else math.nan), math.nan, math.nan
    sd = float(h.std(ddof=1))
    return float(h.mean()), sd, t_quantile_975(len(h) - 1) * sd / math.sqrt(len(h))


@dataclass(frozen=True)
class MethodSummary:
    method: str
    towers: int
    mean: float
    sd: float
    ci95: float
    heights: tuple[int, ...] = field(default=())
    stops: dict[str, int] = field(default_factory=dict)

    @property
    def low(self) -> float:
        return self.mean - self.ci95

    @property
    def high(self) -> float:
        return self.mean + self.ci95


def summarise(rows: list[dict]) -> list[MethodSummary]:
    """Mean stones per method with the half-width of a 95 % t confidence interval, methods in
    the paper's order."""
    out = []
    known = (*TOWER_METHODS, *EXTRA_TOWER_METHODS)
    for m in [*known, *sorted({r["method"] for r in rows} - set(known))]:
        h = np.array([r["stones"] for r in rows if r["method"] == m], dtype=float)
        if len(h) == 0:
            continue
        mean, sd, ci = mean_ci95(h)
        stops: dict[str, int] = {}
        for r in rows:
            if r["method"] == m:
                stops[r["stop_reason"]] = stops.get(r["stop_reason"], 0) + 1
        out.append(MethodSummary(m, len(h), mean, sd, ci, tuple(int(x) for x in h), stops))
    return out


def welch(a: MethodSummary, b: MethodSummary) -> tuple[float, float, float]:
    """(difference of means a - b, half-width of its 95 % Welch CI, two-sided p-value)."""
    from scipy.stats import ttest_ind

    x, y = np.array(a.heights, float), np.array(b.heights, float)
    d = float(x.mean() - y.mean())
    va, vb = x.var(ddof=1) / len(x), y.var(ddof=1) / len(y)
    se = math.sqrt(va + vb)
    dof = (va + vb) ** 2 / (va**2 / (len(x) - 1) + vb**2 / (len(y) - 1)) if se > 0 else 1.0
    p = float(ttest_ind(x, y, equal_var=False).pvalue) if se > 0 else 1.0
    return d, t_quantile_975(int(max(1, round(dof)))) * se, p


def table1_markdown(rows: list[dict], note: str = "") -> str:
    """Table 1: average stones per tower per method (95 % CI), beside the paper's numbers."""
    summ = summarise(rows)
    ranked = sorted(summ, key=lambda s: -s.mean)
    rank = {s.method: i + 1 for i, s in enumerate(ranked)}
    paper_rank = {
        m: i + 1 for i, m in enumerate(sorted(PAPER_TABLE1, key=lambda m: -PAPER_TABLE1[m]))
    }
    lines = [
        "# Table 1: average stones per tower",
        "",
        "| method | towers | ours: mean stones | 95 % CI | s.d. | rank | paper | paper rank | stopped because |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for s in summ:
        stops = ", ".join(f"{k} {v}" for k, v in sorted(s.stops.items(), key=lambda kv: -kv[1]))
        paper = PAPER_TABLE1.get(s.method)
        lines.append(
            f"| {LABELS.get(s.method, s.method)} | {s.towers} | {s.mean:.2f} | "
            f"{s.low:.2f} - {s.high:.2f} | {s.sd:.2f} | {rank[s.method]} | "
            f"{'' if paper is None else f'{paper:.2f}'} | {paper_rank.get(s.method, '')} | {stops} |"
        )
    by = {s.method: s for s in summ}
    pairs = [
        (a, b)
        for a, b in (
            ("broad-filter", "weighted"),
            ("broad-filter", "random"),
            ("broad-filter", "proposed"),
            ("broad-lean", "weighted"),
            ("broad-lean", "random"),
            ("broad-lean", "broad-filter"),
            ("broad-robust", "weighted"),
            ("broad-robust", "random"),
            ("broad-robust", "broad-filter"),
            ("broad-area", "weighted"),
            ("broad-area", "random"),
            ("broad-area", "broad-filter"),
            ("broad-lookahead", "weighted"),
            ("broad-lookahead", "random"),
            ("broad-lookahead", "broad-filter"),
            ("broad-lookahead-verified", "weighted"),
            ("broad-lookahead-verified", "random"),
            ("broad-lookahead-verified", "broad-lookahead"),
            ("lookahead", "weighted"),
            ("lookahead", "random"),
            ("lookahead", "proposed"),
            ("proposed", "weighted"),
            ("proposed", "random"),
            ("weighted", "random"),
            ("area", "random"),
        )
        if a in by and b in by and by[a].towers > 1 and by[b].towers > 1
    ]
    if pairs:
        lines += [
            "",
            "Differences of means (Welch's t, 95 % CI):",
            "",
            "| comparison | difference (stones) | 95 % CI | p |",
            "|---|---:|---:|---:|",
        ]
        for a, b in pairs:
            d, ci, p = welch(by[a], by[b])
            lines.append(
                f"| {LABELS[a]} - {LABELS[b]} | {d:+.2f} | {d - ci:+.2f} to {d + ci:+.2f} | "
                f"{'< 0.001' if p < 0.001 else f'{p:.3f}'} |"
            )
    if note:
        lines += ["", note.strip()]
    return "\n".join(lines) + "\n"


def fig5_png(rows: list[dict], path: Path, title: str = "") -> Path:
    """Fig. 5: per method, the percentage of towers of each height (left) and the cumulative
    percentage, towers with at most k stones (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    summ = summarise(rows)
    top = max((max(s.heights) for s in summ if s.heights), default=1)
    ks = np.arange(0, top + 1)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, 4.8))
    width = 0.8 / max(1, len(summ))
    colours = plt.get_cmap("tab10")
    for i, s in enumerate(summ):
        h = np.array(s.heights)
        pct = np.array([100.0 * np.mean(h == k) for k in ks])
        cum = np.cumsum(pct)
        label = f"{LABELS.get(s.method, s.method)} ({s.mean:.2f})"
        ax1.bar(ks - 0.4 + (i + 0.5) * width, pct, width, label=label, color=colours(i % 10))
        ax2.plot(ks, cum, marker="o", ms=3, label=label, color=colours(i % 10))
    ax1.set_xlabel("stones in the tower")
    ax1.set_ylabel("towers of this height (%)")
    ax1.set_xticks(ks)
    ax2.set_xlabel("stones in the tower")
    ax2.set_ylabel("cumulative: towers with at most this many stones (%)")
    ax2.set_xticks(ks)
    ax2.set_ylim(0, 101)
    ax2.grid(alpha=0.3)
    ax1.legend(fontsize=8, title="method (mean stones)", title_fontsize=8)
    n = sorted({s.towers for s in summ})
    fig.suptitle(title or f"Vertical towers, {'/'.join(map(str, n))} towers per method")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


# ---------------------------------------------------------------------------------------------
# The experiment


def stone_set_hash(stones: Iterable[Stone]) -> str:
    return sha256_bytes(*(f"{s.id}:{s.content_hash};".encode() for s in stones))


@dataclass(frozen=True)
class Experiment:
    """The settings of one tower experiment (what ``run.json`` records)."""

    stones: tuple[Stone, ...]
    seed: int = 0
    tower: Tower = Tower()
    config: TowerConfig = TowerConfig()
    weights: CostWeights | None = None
    local_search: bool = True
    verify_seconds: float = 5.0
    verify_tolerance_m: float = 0.01

    def settings(self) -> dict:
        return {
            "format": RUN_FORMAT,
            "seed": self.seed,
            "stones": [s.id for s in self.stones],
            "stone_set_sha256": stone_set_hash(self.stones),
            "tower": self.tower.to_json(),
            "planner": self.config.to_json(),
            "weighted_cost_weights": None if self.weights is None else self.weights.to_json(),
            "local_search": self.local_search,
            "verify_seconds": self.verify_seconds,
            "verify_tolerance_m": self.verify_tolerance_m,
        }

    def job(self, method: str, index: int, stream: str = "experiment") -> TowerJob:
        return TowerJob(
            method,
            index,
            tower_seed(self.seed, method, index, stream),
            self.stones,
            self.tower,
            method_config(method, self.config),
            self.weights if method == "weighted" else None,
            self.local_search,
            self.verify_seconds,
            self.verify_tolerance_m,
        )


def _comparable(settings: dict) -> dict:
    import json

    return json.loads(json.dumps(settings))  # tuples -> lists, as read back from the file


def _expanded(record, cls) -> dict:
    """A recorded planner's settings with every field, as a plan of ``cls`` reads them back
    (:func:`~drystack.records.from_json` over the defaults): a record of the fields that
    differ (format 2) and one of every field (older, the fields added since at their defaults,
    the retired ones at their values off) compare equal where they plan the same."""
    from dataclasses import asdict

    from drystack.records import from_json

    record = {k: v for k, v in record.items() if k not in ("planner", "format")}
    return _comparable(asdict(from_json(cls, record, "run.json: planner")))


def check_run_folder(out: Path, experiment: Experiment, results: str = "towers.csv") -> None:
    """Record the settings in ``out/run.json``, or check that they match the ones there
    (``results``: the file of the run's rows, named in the error)."""
    import json

    path = out / "run.json"
    settings = _comparable(experiment.settings())
    if path.exists():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as e:
            raise DrystackError(f"{path}: not valid JSON ({e})") from None
        old.pop("drystack", None)
        now = settings
        if isinstance(old.get("planner"), dict) and isinstance(settings.get("planner"), dict):
            cls = type(experiment.config)
            old["planner"] = _expanded(old["planner"], cls)
            now = {**settings, "planner": _expanded(settings["planner"], cls)}
        diff = sorted(k for k in set(old) | set(now) if old.get(k) != now.get(k))
        if diff == ["weighted_cost_weights"] and old[diff[0]] is None and results == "towers.csv":
            # a tower run recorded without weights takes them while none of its rows is the
            # weighted cost's: that method added to the run later
            if not any(r["method"] == "weighted" for r in read_rows(out / results)):
                atomic_write_json(path, {**settings, "drystack": __version__})
                return
        if diff:
            raise DrystackError(
                f"{out} holds the results of a run with other settings ({', '.join(diff)} differ); "
                f"use another --out folder, or delete {results} and run.json there"
            )
        return
    atomic_write_json(path, {**settings, "drystack": __version__})


def run_missing(
    rows: list[dict],
    wanted: list[tuple[str, int]],
    key: Callable[[dict], tuple[str, int]],
    make_job: Callable[[str, int], object],
    run: Callable[[object], dict],
    save: Callable[[list[dict]], object],
    executor: Executor | int = 1,
    progress: Callable[[int, int, dict | None], None] | None = None,
) -> None:
    """Resume a run: the jobs of the ``wanted`` (variant, index) pairs, in that order, that
    ``rows`` lacks (``key``: a row's pair). Each finished row is appended to ``rows`` and the
    rows ``save``d before it is reported as ``progress(finished, total, row)`` (first
    ``progress(finished, total, None)``), so that nothing finished is lost."""
    done = {key(r) for r in rows}
    jobs = [make_job(g, i) for g, i in wanted if (g, i) not in done]
    total = len(wanted)
    finished = total - len(jobs)
    if progress is not None:
        progress(finished, total, None)

    def keep(row: dict) -> None:
        nonlocal finished
        rows.append(row)
        save(rows)
        finished += 1
        if progress is not None:
            progress(finished, total, row)

    if isinstance(executor, int):
        executor = Executor(workers=executor)
    executor.map(run, jobs, keep)


def run_experiment(
    experiment: Experiment,
    methods: list[str],
    towers: int,
    out: Path,
    executor: Executor | int = 1,
    progress: Callable[[int, int, dict | None], None] | None = None,
) -> list[dict]:
    """Run (or resume) the experiment into ``out``; every finished tower is in ``towers.csv``
    before the next one is reported. Returns all rows for ``methods``, ``towers`` each."""
    out.mkdir(parents=True, exist_ok=True)
    check_run_folder(out, experiment)
    csv_path = out / "towers.csv"
    rows = read_rows(csv_path)
    # Tower by tower across the methods, so that a run cut short has as many of each method.
    run_missing(
        rows,
        [(m, i) for i in range(towers) for m in methods],
        lambda r: (r["method"], r["tower"]),
        experiment.job,
        run_tower,
        lambda rows: write_rows(csv_path, rows),
        executor,
        progress,
    )
    wanted = set(methods)
    return [r for r in rows if r["method"] in wanted and r["tower"] < towers]


def write_reports(rows: list[dict], out: Path, note: str = "") -> tuple[Path, Path]:
    """``table1.md`` and ``fig5.png`` from the rows."""
    table = atomic_write_text(out / "table1.md", table1_markdown(rows, note))
    fig = fig5_png(rows, out / "fig5.png")
    return table, fig


# ---------------------------------------------------------------------------------------------
# Tuning the weighted cost


def weights_from_log10(x: dict[str, float], start: CostWeights) -> CostWeights:
    """Weights ``start * 10**x`` (x by field name)."""
    s = start.to_json()
    return CostWeights.from_json({k: s[k] * 10.0 ** float(x[k]) for k in s})


def bayes_tune(
    objective: Callable[[CostWeights], float],
    start: CostWeights,
    calls: int = 12,
    span_log10: float = 2.0,
    seed: int = 0,
    noise: float = 0.1,
    on_call: Callable[[int, CostWeights, float], None] | None = None,
) -> dict:
    """Maximise ``objective`` over the weights by Gaussian-process Bayesian optimisation
    (``bayes_opt``, expected improvement), in log space: each weight ``start_k * 10**x_k`` with
    ``x_k`` in ``[-span_log10, span_log10]``. The first call is ``start`` itself.

    ``noise`` is the GP's observation noise variance (the objective is normalised by the GP).
    Returns the best observed weights, their objective, the start's, and every call.
    """
    from bayes_opt import BayesianOptimization, acquisition

    names = list(start.to_json())
    opt = BayesianOptimization(
        f=None,
        pbounds={k: (-span_log10, span_log10) for k in names},
        acquisition_function=acquisition.ExpectedImprovement(xi=0.01),
        random_state=seed,
        verbose=0,
        allow_duplicate_points=True,
    )
    opt.set_gp_params(alpha=noise, normalize_y=True)
    history = []
    for i in range(calls):
        x = {k: 0.0 for k in names} if i == 0 else opt.suggest()
        x = {k: float(x[k]) for k in names}
        w = weights_from_log10(x, start)
        y = float(objective(w))
        opt.register(params=x, target=y)
        history.append({"log10": x, "weights": w.to_json(), "objective": y})
        if on_call is not None:
            on_call(i + 1, w, y)
    best = max(history, key=lambda h: h["objective"])
    return {
        "weights": best["weights"],
        "objective": best["objective"],
        "start_weights": start.to_json(),
        "start_objective": history[0]["objective"],
        "calls": history,
    }


def tune_weighted(
    experiment: Experiment,
    towers: int = 3,
    calls: int = 10,
    executor: Executor | int = 1,
    on_call: Callable[[int, CostWeights, float], None] | None = None,
) -> dict:
    """Tune the weighted cost's weights: the objective is the mean height of ``towers`` towers
    from the tuning seeds (a stream disjoint from the experiment's), the same towers for every
    call. The local pose search is off while tuning (it costs as much again and refines
    the same cost)."""
    from dataclasses import replace

    from drystack.policies import unit_weights

    def objective(w: CostWeights) -> float:
        tuning = replace(experiment, weights=w, local_search=False)
        jobs = [tuning.job("weighted", i, stream="tuning") for i in range(towers)]
        return float(np.mean([r["stones"] for r in run_jobs(jobs, executor)]))

    result = bayes_tune(
        objective, unit_weights(), calls=calls, seed=experiment.seed, on_call=on_call
    )
    return {
        "format": WEIGHTS_FORMAT,
        **result,
        "objective_is": f"mean verified stones of {towers} tuning towers (local search off)",
        "tuning_towers": towers,
        "stone_set_sha256": stone_set_hash(experiment.stones),
        "seed": experiment.seed,
        "drystack": __version__,
    }


def load_weights(path: Path) -> CostWeights:
    """The tuned weights of a ``weighted_weights.json``."""
    import json

    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        if data.get("format") != WEIGHTS_FORMAT:
            raise DrystackError(
                f"{path}: not a drystack weights file (format {data.get('format')!r})"
            )
        return CostWeights.from_json(data["weights"])
    except FileNotFoundError:
        raise DrystackError(f"{path}: no such file") from None
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as e:
        raise DrystackError(f"{path}: not a valid weights file ({e})") from None
