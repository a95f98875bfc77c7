"""The statistics behind every tower ratio and interval the docs quote
(``benchmarks/tower_sets.py`` on :mod:`drystack.bench.towers`): means with t intervals, the
Welch difference and its interval, the ratio of means, whether the intervals overlap, and the
pooled line; checked on small samples worked by hand (and against SciPy where it has the
same statistic)."""

from __future__ import annotations

import importlib
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from drystack.bench.towers import (
    CSV_FIELDS,
    mean_ci95,
    summarise,
    t_quantile_975,
    welch,
    write_rows,
)

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture(scope="module")
def tower_sets():
    sys.path.insert(0, str(BENCHMARKS))  # tower_sets imports its neighbour common
    try:
        yield importlib.import_module("tower_sets")
    finally:
        sys.path.remove(str(BENCHMARKS))


def rows(method: str, heights: list[int]) -> list[dict]:
    return [
        {k: 0 for k in CSV_FIELDS}
        | {"method": method, "tower": i, "stones": h, "stop_reason": "max_trials"}
        for i, h in enumerate(heights)
    ]


# t(0.975, dof), from a table of Student's t
T975 = {2: 4.302653, 3: 3.182446, 4: 2.776445}


def test_t_quantiles_are_students():
    for dof, q in T975.items():
        assert t_quantile_975(dof) == pytest.approx(q, abs=1e-6)
    assert t_quantile_975(10_000) == pytest.approx(1.96, abs=1e-3)


def test_mean_and_its_t_interval():
    mean, sd, half = mean_ci95([1, 2, 3, 4, 5])
    # mean 3, s.d. sqrt(10 / 4), half-width t(0.975, 4) s.d. / sqrt(5)
    assert mean == 3.0 and sd == pytest.approx(math.sqrt(2.5))
    assert half == pytest.approx(2.776445 * math.sqrt(2.5) / math.sqrt(5), rel=1e-6)
    assert half == pytest.approx(1.963243, abs=1e-6)
    lo, hi = stats.t.interval(0.95, 4, loc=3.0, scale=stats.sem([1, 2, 3, 4, 5]))
    assert (mean - half, mean + half) == pytest.approx((lo, hi))
    one = mean_ci95([7])
    assert one[0] == 7.0 and math.isnan(one[1]) and math.isnan(one[2])
    assert all(math.isnan(v) for v in mean_ci95([]))


def test_welch_difference_interval_and_p():
    by = {
        s.method: s
        for s in summarise(rows("broad-filter", [3, 4, 5]) + rows("random", [1, 2, 3, 2]))
    }
    b, a = by["broad-filter"], by["random"]
    assert (b.mean, b.sd, a.mean) == (4.0, 1.0, 2.0)
    assert a.sd == pytest.approx(math.sqrt(2 / 3))
    assert b.ci95 == pytest.approx(4.302653 / math.sqrt(3), rel=1e-6)  # 2.484138
    assert a.ci95 == pytest.approx(3.182446 * math.sqrt(2 / 3) / 2, rel=1e-6)  # 1.299228
    d, half, p = welch(b, a)
    # variances of the means 1/3 and (2/3)/4 = 1/6: s.e. sqrt(1/2); Welch-Satterthwaite
    # dof = (1/2)^2 / ((1/3)^2 / 2 + (1/6)^2 / 3) = 27/7 = 3.857, rounded to 4
    assert d == 2.0
    assert half == pytest.approx(2.776445 * math.sqrt(0.5), rel=1e-6)  # 1.963243
    welch_test = stats.ttest_ind([3, 4, 5], [1, 2, 3, 2], equal_var=False)
    assert p == pytest.approx(welch_test.pvalue) and p == pytest.approx(0.049461, abs=1e-6)
    # the rounded dof makes the interval a little narrower than the exact Welch interval
    # (dof 3.857: half-width 1.992), by under 2 % here and less with more towers
    exact = welch_test.confidence_interval()
    assert half == pytest.approx((exact.high - exact.low) / 2, rel=0.02)
    assert welch(a, b)[:2] == (-2.0, half)  # the other way round: the same interval, negated


def test_compare_gives_ratio_difference_and_overlap(tower_sets):
    data = (
        rows("broad-filter", [3, 4, 5]) + rows("random", [1, 2, 3, 2]) + rows("weighted", [0, 0, 0])
    )
    out = tower_sets.compare("shale, seed 1", data, "broad-filter", ["random", "weighted", "area"])
    assert [x["baseline"] for x in out] == ["random", "weighted"]  # area ran no towers: no line
    r, w = out
    assert r["set"] == "shale, seed 1" and r["best"] == "broad-filter"
    assert r["towers"] == [3, 4] and r["best_mean"] == 4.0 and r["baseline_mean"] == 2.0
    assert r["ratio"] == 2.0
    assert r["best_ci"] == pytest.approx([4 - 2.484138, 4 + 2.484138], abs=1e-6)
    assert r["baseline_ci"] == pytest.approx([2 - 1.299228, 2 + 1.299228], abs=1e-6)
    assert r["difference"] == 2.0
    assert r["difference_ci"] == pytest.approx([2 - 1.963243, 2 + 1.963243], abs=1e-6)
    assert r["p"] == pytest.approx(0.049461, abs=1e-6)
    assert r["cis_overlap"]  # 1.52 - 6.48 and 0.70 - 3.30
    # a baseline that never placed a stone: no ratio; its interval is the point 0, below
    # the best's, so they do not overlap; the Welch dof are then those of the best alone (2)
    assert w["ratio"] is None and w["baseline_ci"] == [0.0, 0.0]
    assert not w["cis_overlap"]
    assert w["difference_ci"] == pytest.approx(
        [4 - 4.302653 / math.sqrt(3), 4 + 4.302653 / math.sqrt(3)], abs=1e-6
    )
    assert tower_sets.compare("x", data, "proposed", ["random"]) == []  # no best: no lines


def _run_folder(path: Path, seed: int, sha: str, data: list[dict]) -> Path:
    path.mkdir()
    write_rows(path / "towers.csv", data)
    stones = [f"shale-{i:03d}" for i in range(23)]
    run = {"stones": stones, "seed": seed, "stone_set_sha256": sha, "max_stones": 12}
    (path / "run.json").write_text(json.dumps(run))
    return path


def test_sets_and_their_pooled_line(tower_sets, tmp_path, monkeypatch):
    import common

    monkeypatch.setattr(common, "RESULTS", tmp_path / "results")
    one = rows("broad-filter", [3, 4, 5]) + rows("random", [1, 2, 3, 2])
    two = rows("broad-filter", [6, 6, 7, 5]) + rows("random", [2, 4, 3])
    a = _run_folder(tmp_path / "a", 1, "aaa", one)
    b = _run_folder(tmp_path / "b", 2, "bbb", two)
    assert tower_sets.main([str(a), str(b), "--baselines", "random", "--name", "t"]) == 0
    lines = json.loads((tmp_path / "results" / "t.json").read_text())["rows"]
    assert [x["set"] for x in lines] == ["shale, seed 1", "shale, seed 2", "shale, sets pooled"]
    assert lines[0]["ratio"] == 2.0 and lines[1]["ratio"] == 2.0
    # pooled: every tower of both sets as one sample
    pooled = lines[2]
    best, base = [3, 4, 5, 6, 6, 7, 5], [1, 2, 3, 2, 2, 4, 3]
    assert pooled["towers"] == [7, 7]
    assert pooled["ratio"] == pytest.approx(np.mean(best) / np.mean(base))
    assert pooled["best_ci"] == pytest.approx(
        list(stats.t.interval(0.95, 6, loc=np.mean(best), scale=stats.sem(best)))
    )
    assert pooled["p"] == pytest.approx(stats.ttest_ind(best, base, equal_var=False).pvalue)
    assert not pooled["cis_overlap"]
    assert "shale, sets pooled" in (tmp_path / "results" / "t.md").read_text()
    # one stone set given twice would count its towers twice
    c = _run_folder(tmp_path / "c", 3, "aaa", one)
    with pytest.raises(SystemExit, match="the same stone set"):
        tower_sets.main([str(a), str(c), "--name", "t"])
