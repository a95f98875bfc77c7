"""The tower methods compared across stone sets: for each run folder of ``drystack bench towers``
(its ``towers.csv`` and ``run.json``), each method's mean stones per tower with its 95 % CI,
and the best method's ratio to each baseline with the Welch 95 % CI of the difference; then
all folders of one stone kind pooled. It plans nothing: it reads what the runs wrote.
Writes results/tower-sets.json and results/tower-sets.md.

    python benchmarks/tower_sets.py [--best broad-filter] [--baselines random,weighted]
        [--replace METHOD=DIR ...] [--name tower-sets] DIR...

``--replace weighted=OTHER`` takes the weighted towers of the folder that holds OTHER's stones,
seed and settings from OTHER instead (a baseline rerun with other weights, say), so that a
method need not be rerun beside it; every other setting of the two runs must match.

The pooled line treats the towers of all sets as one sample: its CI leaves out how much the
stone set itself matters (compare the sets' own lines for that).

Issue 8 asks the best method to reach 1.5x random and 1.2x weighted with 95 % CIs that do not
overlap; the table says, set by set and pooled, whether they do.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from common import print_table, write_result

from drystack.bench.towers import read_rows, summarise, welch
from drystack.errors import DrystackError


def stone_kind(run: dict) -> str:
    """The generated kind of a run's stones (their ids are ``KIND-NNN``), else ``scanned``."""
    kinds = {s.rsplit("-", 1)[0] for s in run.get("stones", []) if "-" in s}
    return kinds.pop() if len(kinds) == 1 else "scanned"


def read_run(d: Path) -> tuple[dict, list[dict], str]:
    """A run folder's settings, rows and stone-set label, or a one-line exit."""
    csv, run_json = d / "towers.csv", d / "run.json"
    if not csv.exists() or not run_json.exists():
        sys.exit(f"error: {d} is not a run folder of drystack bench towers (no towers.csv)")
    try:
        run = json.loads(run_json.read_text())
        rows = read_rows(csv)
        label = f"{stone_kind(run)}, seed {run['seed']}"
    except (json.JSONDecodeError, KeyError, DrystackError) as e:
        sys.exit(f"error: {d}: {e}")
    if run.get("ablation"):
        sys.exit(f"error: {d} is an ablation's folder: its methods are variants")
    return run, rows, label


def same_towers(a: dict, b: dict) -> bool:
    """Whether two runs build the same towers from the same stones: settings equal but for
    the weighted cost's weights and the version."""
    skip = {"weighted_cost_weights", "drystack"}
    return {k: v for k, v in a.items() if k not in skip} == {
        k: v for k, v in b.items() if k not in skip
    }


def compare(label: str, rows: list[dict], best: str, baselines: list[str]) -> list[dict]:
    """One line per baseline: both means with their CIs, the ratio of means, the difference
    with its Welch CI, and whether the two CIs overlap."""
    by = {s.method: s for s in summarise(rows)}
    if best not in by:
        return []
    b = by[best]
    out = []
    for name in baselines:
        if name not in by:
            continue
        a = by[name]
        d, half, p = welch(b, a)
        out.append(
            {
                "set": label,
                "best": best,
                "baseline": name,
                "towers": [b.towers, a.towers],
                "best_mean": b.mean,
                "best_ci": [b.low, b.high],
                "baseline_mean": a.mean,
                "baseline_ci": [a.low, a.high],
                "ratio": b.mean / a.mean if a.mean > 0 else None,
                "difference": d,
                "difference_ci": [d - half, d + half],
                "p": p,
                "cis_overlap": not (b.low > a.high or a.low > b.high),
            }
        )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="+", type=Path, help="run folders of drystack bench towers")
    ap.add_argument("--best", default="broad-filter")
    ap.add_argument("--baselines", default="random,weighted")
    ap.add_argument(
        "--replace",
        action="append",
        metavar="METHOD=DIR",
        help="take METHOD's towers from DIR for the folder of the same stones and settings",
    )
    ap.add_argument(
        "--name",
        default="tower-sets",
        help="write results/NAME.{json,md} (default tower-sets)",
    )
    args = ap.parse_args(argv)
    args.replace = args.replace or []
    baselines = [b for b in args.baselines.split(",") if b]

    pooled: dict[str, list[dict]] = {}
    seen: set = set()
    lines: list[dict] = []
    replacements = []
    for spec in args.replace:
        method, _, folder = spec.partition("=")
        if not method or not folder:
            ap.error(f"--replace wants METHOD=DIR, got {spec!r}")
        run, rows, _ = read_run(Path(folder))
        mine = [r for r in rows if r["method"] == method]
        if not mine:
            sys.exit(f"error: {folder} holds no {method} towers")
        replacements.append((method, run, mine, folder))
    used: set = set()
    for d in args.dirs:
        run, rows, label = read_run(d)
        kind = stone_kind(run)
        for method, other, mine, folder in replacements:
            if same_towers(run, other):
                rows = [r for r in rows if r["method"] != method] + mine
                label += f" ({method} from {Path(folder).name})"
                used.add(folder)
        if run.get("stone_set_sha256") in seen:
            sys.exit(f"error: {d} holds the same stone set as another folder given")
        seen.add(run.get("stone_set_sha256"))
        lines += compare(label, rows, args.best, baselines)
        pooled.setdefault(kind, []).append(rows)
    for _method, _run, _rows, folder in replacements:
        if folder not in used:
            sys.exit(
                f"error: {folder} matches none of the folders given (other stones or settings)"
            )
    for kind, runs in pooled.items():
        if len(runs) > 1:  # every tower of every set, each set a new draw of stones
            # one sample of all their towers: the between-set spread is not in its CI
            lines += compare(f"{kind}, sets pooled", sum(runs, []), args.best, baselines)

    def ci(lo_hi):
        return f"{lo_hi[0]:.2f} - {lo_hi[1]:.2f}"

    def p(v):
        return "< 0.001" if v < 0.001 else f"{v:.3f}"

    table = print_table(
        f"{args.best} against the baselines, by stone set (95 % CIs; difference: Welch)",
        [
            "stone set",
            "baseline",
            "towers",
            f"{args.best}",
            "baseline's mean",
            "ratio",
            "difference",
            "p",
            "CIs apart",
        ],
        [
            [
                x["set"],
                x["baseline"],
                f"{x['towers'][0]} / {x['towers'][1]}",
                f"{x['best_mean']:.2f} ({ci(x['best_ci'])})",
                f"{x['baseline_mean']:.2f} ({ci(x['baseline_ci'])})",
                "-" if x["ratio"] is None else f"{x['ratio']:.2f}x",
                f"{x['difference']:+.2f} ({x['difference_ci'][0]:+.2f} to {x['difference_ci'][1]:+.2f})",
                p(x["p"]),
                "no" if x["cis_overlap"] else "yes",
            ]
            for x in lines
        ],
    )
    if not re.fullmatch(r"[\w.-]+", args.name):
        ap.error(f"--name must be a plain file name, got {args.name!r}")
    write_result(
        args.name,
        {"folders": [str(d) for d in args.dirs], "replace": args.replace, "rows": lines},
        table,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
