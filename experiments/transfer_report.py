"""Stage 3 of the transfer study: ``report.md``, from the saved CSV rows.

The figures are experiments.transfer_figures.

Reads only what stages 1-2 of experiments.transfer wrote (``transfer.csv`` rows, each cell's
``curves.npz``), so it can be rerun alone; ``python -m experiments.transfer --aggregate-only``
redraws everything.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from experiments import transfer_retiming as retiming
from experiments.transfer_figures import INFORMATIVE, extended_cells
from experiments.transfer_retiming import (
    pct,
    sig,
)  # the report's number formats (defined there: no cycle)
from experiments.transfer_study import Study
from experiments.transfer_verdicts import counts_table, holds_table
from testbed.runner.atomic import write_text_atomic


def projection(rows: list[dict], full: Study, cores: int) -> dict:
    """Wall time of the full default grid from the measured core-seconds per trial (scaled to K
    linearly)."""
    costs = np.array([r["core_seconds_per_trial"] for r in rows])
    ok = np.isfinite(costs)
    if not ok.any():
        return {}
    k = rows[0]["K"]
    # Cells weigh equally, as in the default grid (weighting by trials would let extended cells
    # speak for all).
    per_trial = float(np.mean(costs[ok]))
    per_trial_full = per_trial * full.steps / k
    total = per_trial_full * len(full.cells()) * full.trials
    shape = (
        f"{len(full.variants)} variants x {len(full.dmax) * len(full.alpha)} cells x "
        f"{full.trials} trials x {full.steps} steps"
    )
    return {
        "measured_core_s_per_trial": per_trial,
        "measured_K": k,
        "core_s_per_trial_full_K": per_trial_full,
        "full_K": full.steps,
        "full_grid_shape": shape,
        "full_grid_trials": len(full.cells()) * full.trials,
        "full_grid_core_hours": total / 3600,
        "full_grid_hours_here": total / 3600 / cores,
        "cores_here": cores,
        "full_grid_minutes_on_256_cpus": total / 60 / 256,
    }


def findings(rows: list[dict]) -> list[str]:
    """Plain sentences with the numbers, one paragraph per variant, then comparisons."""
    out = []
    for variant in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == variant]
        n = sum(r["trials"] for r in mine)
        bias = np.array([r["bias_hat"] for r in mine])
        aud = np.array([r["audit_states"] for r in mine])
        viol = np.array([r["expectation_violated"] for r in mine])
        gap = np.array([r["filter_gap_negative"] for r in mine])
        ok = np.isfinite(viol) & (aud > 0)
        pooled = float(np.average(viol[ok], weights=aud[ok])) if ok.any() else math.nan
        falls = sum(r["falls"] for r in mine)
        worst_fall = max(mine, key=lambda r: r["fall_rate"])
        violated = sorted(
            (r["dmax"], r["alpha"]) for r in mine if r["verdict_plugin"] == "violated"
        )
        violated_an = sorted(
            (r["dmax"], r["alpha"]) for r in mine if r["verdict_analytic"] == "violated"
        )
        unsafe = sum(r["unsafe"] for r in mine)
        s = (
            f"**{variant}** ({len(mine)} cells, {n} trials, "
            f"{min(r['trials'] for r in mine)}-{max(r['trials'] for r in mine)} per cell): the "
            "residual bias (mean of h - h_hat; 0 if the HLIP model were exact) ranges from "
            f"{sig(np.nanmin(bias), 3)} to {sig(np.nanmax(bias), 3)} m (median "
            f"{sig(float(np.nanmedian(bias)), 3)} m); the DTCBF expectation condition E[h_k+1 | "
            f"x_k] >= alpha h_k fails in {pct(pooled)} of {int(aud.sum())} audited steps "
            "(re-simulated), and the model-mean version h_hat_k+1 >= alpha h_k fails in "
            f"{pct(float(np.nanmean(gap)))} of recorded steps. "
        )
        s += (
            f"{unsafe} trials went unsafe and {falls} fell ({pct(falls / n)} of all trials; "
            f"worst cell dmax {worst_fall['dmax']:g}, alpha {worst_fall['alpha']:g}: "
            f"{pct(worst_fall['fall_rate'])} of {worst_fall['trials']}). "
        )
        if violated:
            s += (
                f"The bound with estimated parameters is violated in {len(violated)} cells, the "
                f"first at dmax >= {violated[0][0]:g} (cells: "
                f"{', '.join(f'({d:g}, {a:g})' for d, a in violated)}). "
            )
        else:
            s += "The bound with estimated parameters holds in every cell. "
        with_falls = [r for r in mine if r.get("verdict_plugin_falls_as_failures") == "violated"]
        if with_falls:
            s += (
                f"Counting falls as failures, the estimated bound is violated in {len(with_falls)} "
                f"cell{'s' if len(with_falls) > 1 else ''} "
                f"({', '.join(_dmax_alpha(r) for r in with_falls)}): the robot falls more "
                f"often than the bound allows unsafe steps. "
            )
        if violated_an:
            s += (
                f"With the analytic parameters (c = 0) it is violated in {len(violated_an)} "
                f"cells, from dmax >= {violated_an[0][0]:g}."
            )
        else:
            s += "With the analytic parameters (c = 0) and falls apart it holds in every cell."
        out.append(s)
    out += _transfer_sentences(rows)
    out += retiming.sentences(rows)
    return out


def _transfer_sentences(rows: list[dict]) -> list[str]:
    """Full body against the reduced-order model under the same pushes, and the cells run
    longest."""
    out = []
    worse = [r for r in rows if r["failure_ci_low"] > r["reduced_fresh_ci_high"]]
    better = [r for r in rows if r["failure_ci_high"] < r["reduced_fresh_ci_low"]]
    out.append(
        "**Full body vs reduced-order HLIP** (failure at K, 95% intervals apart): the full body "
        f"fails more often in {len(worse)} of {len(rows)} cells"
        + (f" ({', '.join(_cell(r) for r in worse)})" if worse else "")
        + f", less often in {len(better)}"
        + (f" ({', '.join(_cell(r) for r in better)})" if better else "")
        + "; the rest overlap."
    )
    for r in extended_cells(rows):
        verdict = (
            "is VIOLATED" if r["verdict_plugin"] == "violated" else f"is {r['verdict_plugin']}"
        )
        if r.get("verdict_plugin_falls_as_failures") == "violated":
            verdict += (
                f" with falls apart, and is VIOLATED counting the {r['falls']} falls as failures "
                f"(the Clopper-Pearson lower limit of {r['falls']}/{r['trials']} exceeds it)"
            )
        out.append(
            f"**{_cell(r)}, {r['trials']} trials**: {r['unsafe']} unsafe, {r['falls']} falls; "
            f"full-body failure {sig(r['failure_rate'], 2)} [{sig(r['failure_ci_low'], 2)}, "
            f"{sig(r['failure_ci_high'], 2)}], reduced order "
            f"{sig(r['reduced_fresh_failure_rate'], 2)}; plug-in bound {sig(r['bound_plugin'], 2)} "
            f"(delta {sig(r['delta_upper'], 2)} m, sigma {sig(r['sigma_upper'], 2)} m, c "
            f"{sig(r['c'], 2)} m), {sig(r['bound_analytic'], 2)} analytic; the estimated bound "
            f"{verdict}; the expectation condition fails in {pct(r['expectation_violated'])} of "
            f"{int(r['audit_states'])} audited steps."
        )
    return out


def _dmax_alpha(r: dict) -> str:
    return f"({r['dmax']:g}, {r['alpha']:g})"


def _cell(r: dict) -> str:
    return f"{r['variant']} dmax {r['dmax']:g} alpha {r['alpha']:g}"


def report(
    out: Path, rows: list[dict], study: Study, wall: dict | None = None, cores: int | None = None
) -> Path:
    """``report.md``: findings, the projection, the per-cell table, the figures."""
    cores = cores or os.cpu_count() or 1
    proj = projection(rows, Study(), cores)
    total = sum(r["trials"] for r in rows)
    lines = ["# Transfer study: the Freedman bound on the full-body biped", ""]
    lines.append(
        f"{len(rows)} cells (variants {', '.join(dict.fromkeys(r['variant'] for r in rows))}; "
        f"dmax {', '.join(f'{d:g}' for d in sorted({r['dmax'] for r in rows}))} m/s; alpha "
        f"{', '.join(f'{a:g}' for a in sorted({r['alpha'] for r in rows}))}), K = {rows[0]['K']} "
        f"steps, {total} trials in all "
        f"({min(r['trials'] for r in rows)}-{max(r['trials'] for r in rows)} per cell), seed "
        f"{study.seed} in every cell (common push streams). Intervals are 95%: Clopper-Pearson "
        "for rates, one-sided bounds for bias/delta/sigma. Verdicts (testbed.stats.verdict, "
        "docs/certified-bound.md): 'violated' if the Clopper-Pearson lower limit of the unsafe "
        "rate exceeds the bound, 'vacuous' if the bound is >= 0.5, 'untestable' if the trials "
        "have power < 0.8 against twice the bound, else 'holds'. Falls (the walk ended before "
        "any unsafe step) compete with unsafe steps and are counted apart."
    )

    lines += [
        "",
        "## Verdicts",
        "",
        counts_table(rows),
        "",
        "Where the analytic bound holds (tightness = bound / unsafe rate, with its interval):",
        "",
        holds_table(rows, "analytic"),
        "",
    ]
    lines += ["", "## Findings", ""] + [f"- {s}" for s in findings(rows)]
    if proj:
        lines += [
            "",
            "## Time",
            "",
            f"- Measured cost: {proj['measured_core_s_per_trial']:.2f} core-seconds per trial at "
            f"K = {proj['measured_K']} (wall time x workers / trials, incl. audit and pool "
            "start-up, mean over cells)"
            + (
                "."
                if proj["measured_K"] == proj["full_K"]
                else f", i.e. {proj['core_s_per_trial_full_K']:.2f} core-s per trial at K = "
                f"{proj['full_K']} (linear in K)."
            ),
            f"- Full default grid ({proj['full_grid_trials']} trials: {proj['full_grid_shape']}): "
            f"{proj['full_grid_core_hours']:.1f} core-hours = {proj['full_grid_hours_here']:.1f} "
            f"h on {cores} core{'s' if cores != 1 else ''} (this run's workers), about "
            f"{proj['full_grid_minutes_on_256_cpus']:.0f} min on a 256-CPU Ray cluster.",
        ]
    if wall:
        lines.append(
            f"- This run: {wall['seconds'] / 60:.1f} min of wall time for the trials on disk."
        )
    lines += [
        "",
        "## Cells",
        "",
        "| variant | dmax | alpha | n | falls | unsafe | full-body failure [95%] | reduced-order "
        "[95%] | plug-in | analytic | verdict (plug-in/analytic) | bias (lower) m | delta "
        "est/up/an m | sigma est/up/an m | E-cond. fails |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {r['trials']} | {r['falls']} "
            f"({pct(r['fall_rate'])}) | {r['unsafe']} | {sig(r['failure_rate'])} "
            f"[{sig(r['failure_ci_low'])}, {sig(r['failure_ci_high'])}] | "
            f"{sig(r['reduced_fresh_failure_rate'])} [{sig(r['reduced_fresh_ci_low'])}, "
            f"{sig(r['reduced_fresh_ci_high'])}] | {sig(r['bound_plugin'])} | "
            f"{sig(r['bound_analytic'])} | {r['verdict_plugin']}/{r['verdict_analytic']} | "
            f"{sig(r['bias_hat'])} ({sig(r['bias_lower'])}) | "
            f"{sig(r['delta_hat'])}/{sig(r['delta_upper'])}/{sig(r['delta_analytic'])} | "
            f"{sig(r['sigma_hat'])}/{sig(r['sigma_upper'])}/{sig(r['sigma_analytic'])} | "
            f"{pct(r['expectation_violated'])} of {r['audit_states']} |"
        )
    lines += [
        "",
        "## Figures",
        "",
        "- `heatmap.png`: plug-in bound - empirical failure at K per variant, "
        "with the plug-in verdict.",
        "- `failure_vs_k.png`: failure vs k for a few cells (each variant's "
        f"worst cell (among the extended ones, if some were) with an analytic bound below "
        f"{INFORMATIVE:g}, then where the analytic "
        "bound is closest to the failure rate; full body with its interval, reduced order, falls, "
        "both bounds).",
        "- `delta_sigma.png`: delta and sigma, estimated vs analytic.",
        "- `retiming.png`: share of re-timed steps, and the residual's sd and mean on re-timed vs "
        "fixed-time steps.",
        "",
        "Per-cell details: `<variant>/dmax_<d>_alpha_<a>/results.json`; all numbers: "
        "`transfer.csv`.",
        "",
    ]
    path = Path(out) / "report.md"
    write_text_atomic(path, "\n".join(lines))
    return path
