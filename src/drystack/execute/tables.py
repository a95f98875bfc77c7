"""An execution's tables, in the layouts of the paper's Tables 2 and 3, its Markdown report, and
the paired differences between two modes on the same trials."""

from __future__ import annotations

import numpy as np

from drystack.execute.error_models import ErrorModel
from drystack.execute.results import OUTCOMES, ExecutionReport, TrialResult, summary

# ---------------------------------------------------------------------------------------------
# Tables (the layouts of the paper's Tables 2 and 3)

PAPER_TABLE3 = {
    "poor_placement": (0.14, 0.18, 0.29, 0.48),
    "collapse": (0.0, 0.04, 0.07, 0.05),
    "walls_without_collapse": (7, 13),
}
LABELS = {
    "success": "Success",
    "poor_placement": "Poor placement",
    "collapse": "Structure collapse",
    "set_aside": "Set aside",
}


def _pct(rate: float, ci=None) -> str:
    if ci is None:
        return f"{rate:.2f}"
    return f"{rate:.2f} ({ci[0]:.2f}-{ci[1]:.2f})"


def course_table(groups: list[dict], paper: bool = True, label: str = "") -> list[str]:
    """Table 3's layout: a column per course, a row per outcome (rate and Wilson 95 % CI), and
    the paper's rows beside ours."""
    n = len(groups)
    head = (
        "| "
        + (label or "rate")
        + " | "
        + " | ".join(f"Course {g['course']}" for g in groups)
        + " |"
    )
    lines = [head, "|---" * (n + 1) + "|"]
    lines.append("| placements | " + " | ".join(str(g["placements"]) for g in groups) + " |")
    shown = ("poor_placement", "collapse", "success")
    if any(g["set_aside"] for g in groups):
        shown += ("set_aside",)
    for o in shown:
        lines.append(
            f"| {LABELS[o]} | " + " | ".join(_pct(g[o], g[f"{o}_ci95"]) for g in groups) + " |"
        )
        if paper and o in PAPER_TABLE3:
            ref = PAPER_TABLE3[o]
            lines.append(
                f"| {LABELS[o]}, paper | "
                + " | ".join(
                    f"{ref[g['course'] - 1]:.2f}" if g["course"] <= 4 else "-" for g in groups
                )
                + " |"
            )
    return lines


def stone_table(groups: list[dict], label: str = "") -> list[str]:
    """Per stone of a tower: placements and outcome rates (Table 2's rows)."""
    shown = OUTCOMES if any(g["set_aside"] for g in groups) else OUTCOMES[:3]
    head = ["success", "poor placement (drops)", "collapse", "set aside"][: len(shown)]
    lines = [
        f"| {label or 'stone'} | placements | " + " | ".join(head) + " |",
        "|---" * (len(shown) + 2) + "|",
    ]
    for g in groups:
        lines.append(
            f"| {_ordinal(g['stone'])} | {g['placements']} | "
            + " | ".join(_pct(g[o], g[f"{o}_ci95"]) for o in shown)
            + " |"
        )
    return lines


def trial_grid(report: ExecutionReport, limit: int = 12) -> list[str]:
    """Table 2's grid: a column per trial, a row per stone; ✓ success, × poor placement (the
    stone drops or is off its pose), C structure collapse, - set aside (closed loop)."""
    trials = report.trials[:limit]
    mark = {"success": "✓", "poor_placement": "×", "collapse": "C", "set_aside": "-"}
    n = max((len(t.steps) for t in trials), default=0)
    lines = [
        "| stone | " + " | ".join(f"trial {t.trial + 1}" for t in trials) + " |",
        "|---" * (len(trials) + 1) + "|",
    ]
    for k in range(n):
        cells = [mark[t.steps[k].outcome] if k < len(t.steps) else "∅" for t in trials]
        lines.append(f"| {_ordinal(k + 1)} | " + " | ".join(cells) + " |")
    return lines


def _ordinal(n: int) -> str:
    return f"{n}{'th' if 10 <= n % 100 <= 20 else {1: 'st', 2: 'nd', 3: 'rd'}.get(n % 10, 'th')}"


def markdown(report: ExecutionReport, command: str = "") -> str:
    """The Markdown report of one ``drystack execute`` run."""
    s = summary(report.trials)
    e = report.errors
    lines = [
        f"### Execution of {report.plan} ({report.target}, {report.mode}, {s['trials']} trials, seed {report.seed})",
        "",
    ]
    if report.by == "course":
        lines += course_table(report.groups())
    else:
        lines += stone_table(report.groups())
        lines += ["", *trial_grid(report)]
    lines += [
        "",
        f"{s['trials_without_collapse']} of {s['trials']} executions without collapse"
        + (
            f" (the paper: {PAPER_TABLE3['walls_without_collapse'][0]} of {PAPER_TABLE3['walls_without_collapse'][1]} walls)."
            if report.target != "tower"
            else "."
        ),
        "",
        "Errors: " + describe_errors(e) + f". Tolerance {report.config.tolerance_m * 1000:g} mm / "
        f"{report.config.tolerance_deg:g} deg; collapse: {report.config.collapse_min_moved} or more placed stones moved. "
        "Rates with Wilson 95 % intervals.",
    ]
    if report.arm:
        lines += [
            "",
            f"Arm (simulated Panda): it touched placed stones in {s['arm_touched_placements']} of "
            f"{s['placements']} placements; deepest arm-stone penetration "
            f"{s['arm_max_penetration_m'] * 1000:.2f} mm.",
        ]
    if command:
        lines += ["", f"Command: `{command}`"]
    return "\n".join(lines) + "\n"


def describe_errors(e: ErrorModel) -> str:
    if e.is_zero:
        return "none"
    det = {
        "none": "no detection error",
        "gaussian": f"detection {e.detection_translation_sd_m * 1000:g} mm / {e.detection_rotation_sd_deg:g} deg s.d. per axis",
        "empirical": f"detection errors drawn from {len(e.detection_samples)} perception-benchmark detections",
    }[e.detection]
    return (
        f"{det}; grasp/placement {e.placement_translation_sd_m * 1000:g} mm / {e.placement_rotation_sd_deg:g} deg s.d. per axis; "
        f"release {e.release_height_m * 1000:g} mm up; friction and mass s.d. {100 * e.friction_sd:g} % / {100 * e.mass_sd:g} %; "
        f"mesh noise {e.mesh_noise_m * 1000:g} mm r.m.s."
    )


def paired_mean_difference(
    a: list[float], b: list[float], resamples: int = 4000, seed: int = 0
) -> dict:
    """Mean of ``a`` minus mean of ``b``, paired by index, with a 95 % percentile bootstrap
    interval."""
    if len(a) != len(b) or not a:
        raise ValueError("paired values needed")
    d = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    idx = np.random.default_rng(seed).integers(0, len(d), size=(resamples, len(d)))
    lo, hi = np.percentile(d[idx].mean(1), [2.5, 97.5])
    return {
        "mean_a": float(np.mean(a)),
        "mean_b": float(np.mean(b)),
        "difference": float(d.mean()),
        "ci95": [float(lo), float(hi)],
        "trials": len(d),
    }


def paired_difference(
    a: list[TrialResult],
    b: list[TrialResult],
    outcome: str = "collapse",
    resamples: int = 4000,
    seed: int = 0,
) -> dict:
    """Rate of ``outcome`` in ``a`` minus in ``b``, trials paired (same index, same error draws),
    with a 95 % percentile bootstrap interval over trials."""
    if len(a) != len(b) or not a:
        raise ValueError("paired trials needed")
    ka = np.array([sum(s.outcome == outcome for s in t.steps) for t in a], dtype=float)
    kb = np.array([sum(s.outcome == outcome for s in t.steps) for t in b], dtype=float)
    na = np.array([len(t.steps) for t in a], dtype=float)
    nb = np.array([len(t.steps) for t in b], dtype=float)
    diff = ka.sum() / na.sum() - kb.sum() / nb.sum()
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(a), size=(resamples, len(a)))
    boot = ka[idx].sum(1) / na[idx].sum(1) - kb[idx].sum(1) / nb[idx].sum(1)
    lo, hi = np.percentile(boot, [2.5, 97.5])
    return {
        "outcome": outcome,
        "rate_a": ka.sum() / na.sum(),
        "rate_b": kb.sum() / nb.sum(),
        "difference": float(diff),
        "ci95": [float(lo), float(hi)],
        "trials": len(a),
    }
