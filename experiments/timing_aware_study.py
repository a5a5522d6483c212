"""The paired study of a timing-aware arm against the fixed-timing filter (issue 17's evidence),
from the folders `experiments.robust_timing` wrote.

    python -m experiments.timing_aware_study --study runs/study17 --arm aware_through \\
        --out results/timing_aware/study

For every cell folder ``STUDY/**/dmax_<d>_alpha_<a>/`` holding ``fixed/`` and ``ARM/`` trial files
(the same seed, so trial i has the same pushes under both filters), each arm is aggregated as
``python -m testbed.run`` does (`testbed.study.compare.aggregate`: the certified, plug-in and
analytic bounds and their verdicts, the reduced-order twin's failure rate under 5000 fresh pushes,
the audit) and summarized as the pilots are (`experiments.timing_aware_pilot.summarize`: unsafe,
falls and McNemar's exact p, residuals, the filter gap). One row per cell, with the issue's targets
beside the numbers. Writes ``study.csv``, ``report.md`` (tables first) and ``study.png``.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from experiments.timing_aware_pilot import load_run, summarize
from testbed.runner.atomic import replacing, save_figure_atomic, write_text_atomic
from testbed.runner.cli import UsageError, cli_main
from testbed.sim.pushes import analytic_delta_sigma
from testbed.study.compare import aggregate
from testbed.study.scenario import SCENARIO
from testbed.study.trial import TrialConfig

VARIANT_OF = {("nominal", True): "nominal", ("nominal", False): "ankle"}  # (model, hold_cop)


def variant(config: dict) -> str:
    model, hold = config["model"], config.get("hold_cop", True)
    return VARIANT_OF.get((model, hold), model)


def cell_row(folder: Path, arm: str, runs: dict | None = None) -> dict:
    """One cell: both arms aggregated and summarized, and the targets checked.

    ``runs`` may hold runs already read (`load_run`'s result by arm name, ``"fixed"`` included),
    so that a caller comparing several arms of one cell reads each ``trials.jsonl`` once."""
    runs = runs or {}
    cfg_f, fixed, seed_f = runs.get("fixed") or load_run(folder / "fixed")
    cfg_a, recs, seed_a = runs.get(arm) or load_run(folder / arm)
    if len(recs) != len(fixed) or any(cfg_f[k] != cfg_a[k] for k in ("dmax", "alpha", "model")):
        raise UsageError(f"{folder}: the two arms are not the same cell or trial count")
    agg = {
        name: aggregate(r, TrialConfig.from_stored(c), seed=seed)["results"]
        for name, r, c, seed in (("fixed", fixed, cfg_f, seed_f), (arm, recs, cfg_a, seed_a))
    }
    h = SCENARIO.hlip
    analytic = analytic_delta_sigma(cfg_f["dmax"], h.lam, h.t_ssp)
    s_f = summarize("fixed", fixed, fixed, analytic.sigma)
    s_a = summarize(arm, recs, fixed, analytic.sigma)
    twin_high = float(agg[arm]["reduced_fresh_ci"][1])
    f_fall = np.array([r["outcome"] == "fall" for r in fixed])
    a_fall = np.array([r["outcome"] == "fall" for r in recs])
    gap = np.concatenate([np.asarray(r["filter_gap"], dtype=float) for r in recs])
    row = {
        "variant": variant(cfg_f),
        "dmax": cfg_f["dmax"],
        "alpha": cfg_f["alpha"],
        "trials": len(recs),
        "unsafe_fixed": s_f["unsafe_own_event"],
        "unsafe_arm": s_a["unsafe_own_event"],
        "unsafe_arm_rate": s_a["unsafe_own_event"] / len(recs),
        "twin_rate_high": twin_high,
        "unsafe_target_met": s_a["unsafe_own_event"] / len(recs) <= twin_high,
        "falls_fixed": s_f["falls"],
        "falls_arm": s_a["falls"],
        "falls_p": s_a["mcnemar_p_falls"],
        "falls_only_fixed": int((f_fall & ~a_fall).sum()),
        "falls_only_arm": int((a_fall & ~f_fall).sum()),
        "falls_target_met": not (s_a["falls"] > s_f["falls"] and s_a["mcnemar_p_falls"] < 0.05),
        "residual_mean_mm": s_a["residual_mean_mm"],
        "residual_sd_mm": s_a["residual_sd_mm"],
        "residual_final_mean_mm": s_a.get("residual_final_mean_mm", np.nan),
        "residual_final_sd_mm": s_a.get("residual_final_sd_mm", np.nan),
        "analytic_sigma_mm": 1e3 * analytic.sigma,
        "delta_upper_mm": 1e3 * agg[arm]["delta_upper"],
        "analytic_delta_mm": 1e3 * analytic.delta,
        "gap_mean_mm": 1e3 * float(gap.mean()),
        "gap_neg_p99_mm": 1e3 * float(np.percentile(np.maximum(-gap, 0.0), 99)),
        "audit_states": agg[arm]["audit"].get("states", 0),
        "audit_below_c_share": agg[arm]["audit"].get("frac_mean_violated_with_c", np.nan),
        "audit_below_share": agg[arm]["audit"].get("frac_mean_violated", np.nan),
        "audit_c_mm": 1e3 * (agg[arm]["audit"].get("c") or 0.0),  # the drift c it allows
        "audit_states_fixed": agg["fixed"]["audit"].get("states", 0),
        "audit_below_c_share_fixed": agg["fixed"]["audit"].get("frac_mean_violated_with_c", np.nan),
        "bound_certified_fixed": agg["fixed"]["bound_certified"],
        "verdict_fixed": agg["fixed"]["verdict"],
        "bound_certified_arm": agg[arm]["bound_certified"],
        "verdict_arm": agg[arm]["verdict"],
        "bound_plugin_arm": agg[arm]["bound_plugin"],
        "verdict_plugin_arm": agg[arm]["verdicts"]["plugin"]["verdict"],
        "bound_analytic": agg[arm]["bound_analytic"],
        "verdict_analytic_arm": agg[arm]["verdicts"]["analytic"]["verdict"],
        "verdict_analytic_fixed": agg["fixed"]["verdicts"]["analytic"]["verdict"],
        "certificate_reason_arm": agg[arm]["certificate"].get("reason", ""),
        "certified_floor": agg[arm]["certificate"]["floor"],
        "any_audit_fixed": agg["fixed"]["certificate"]["any_audit"],
        "any_audit_arm": agg[arm]["certificate"]["any_audit"],
        "certificate_rules": agg[arm]["certificate"]["rules"],  # the deficit rules they had
    }
    return row


def pooled(rows: list[dict]) -> dict:
    """Falls over all cells: the totals and McNemar's exact p on the pooled discordant trials
    (every trial pair is one pair of the same pushes)."""
    only_f = sum(int(r["falls_only_fixed"]) for r in rows)
    only_a = sum(int(r["falls_only_arm"]) for r in rows)
    p = float(binomtest(only_a, only_f + only_a, 0.5).pvalue) if only_f + only_a else 1.0
    return {
        "cells": len(rows),
        "trials": sum(int(r["trials"]) for r in rows),
        "falls_fixed": sum(int(r["falls_fixed"]) for r in rows),
        "falls_arm": sum(int(r["falls_arm"]) for r in rows),
        "falls_only_fixed": only_f,
        "falls_only_arm": only_a,
        "falls_p": p,
        "unsafe_fixed": sum(int(r["unsafe_fixed"]) for r in rows),
        "unsafe_arm": sum(int(r["unsafe_arm"]) for r in rows),
    }


VARIANT_ORDER = {"nominal": 0, "ankle": 1, "light": 2, "heavy": 3}


def sort_cells(rows: list[dict]) -> list[dict]:
    """Rows by variant (nominal, ankle, light, heavy), then dmax and alpha."""
    return sorted(rows, key=lambda r: (VARIANT_ORDER.get(r["variant"], 9), r["dmax"], r["alpha"]))


def write_tables(
    out: Path, csv_name: str, rows: list[dict], text: str, md_name: str = "report.md"
) -> None:
    """``OUT/csv_name`` (one row per entry, the first row's columns) and ``OUT/md_name``, both
    atomically."""
    out.mkdir(parents=True, exist_ok=True)
    with replacing(out / csv_name) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    write_text_atomic(out / md_name, text + "\n")


def cells(study: Path, arm: str) -> list[Path]:
    found = sorted(p.parent for p in study.glob(f"**/dmax_*_alpha_*/{arm}") if p.is_dir())
    return [p for p in found if (p / "fixed" / "trials.jsonl").exists()]


def study_cells(studies: list[str], arm: str) -> list[Path]:
    """`cells` of every ``--study`` folder; a one-line error for one that is not a folder."""
    found = []
    for study in map(Path, studies):
        if not study.is_dir():
            raise UsageError(f"--study: {study} is not a folder")
        found += cells(study, arm)
    return found


def _fmt(v) -> str:
    if isinstance(v, bool | np.bool_):
        return "yes" if v else "**no**"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def report(rows: list[dict], arm: str) -> str:
    """Tables first: the targets per cell, then the bounds and verdicts."""
    targets = [
        ("variant", "variant"), ("dmax", "dmax"), ("alpha", "alpha"), ("trials", "trials"),
        ("unsafe fixed", "unsafe_fixed"), (f"unsafe {arm}", "unsafe_arm"),
        ("twin 95% high", "twin_rate_high"), ("unsafe target", "unsafe_target_met"),
        ("falls fixed", "falls_fixed"), (f"falls {arm}", "falls_arm"), ("McNemar p", "falls_p"),
        ("falls target", "falls_target_met"),
    ]  # fmt: skip
    fit = [
        ("variant", "variant"), ("dmax", "dmax"), ("alpha", "alpha"),
        ("residual mean mm", "residual_mean_mm"), ("residual sd mm", "residual_sd_mm"),
        ("after last decision: mean mm", "residual_final_mean_mm"),
        ("sd mm", "residual_final_sd_mm"), ("analytic sigma mm", "analytic_sigma_mm"),
        ("delta upper mm", "delta_upper_mm"), ("analytic delta mm", "analytic_delta_mm"),
        ("gap mean mm", "gap_mean_mm"), ("gap neg p99 mm", "gap_neg_p99_mm"),
        ("audited states", "audit_states"), ("E[h'|x] < alpha h share", "audit_below_share"),
        ("E[h'|x] < alpha h - c share", "audit_below_c_share"),
        ("fixed: E[h'|x] < alpha h - c share", "audit_below_c_share_fixed"),
    ]  # fmt: skip
    bounds = [
        ("variant", "variant"), ("dmax", "dmax"), ("alpha", "alpha"),
        ("certified fixed", "bound_certified_fixed"), ("verdict fixed", "verdict_fixed"),
        (f"certified {arm}", "bound_certified_arm"), (f"verdict {arm}", "verdict_arm"),
        ("design floor", "certified_floor"), ("any audit: fixed", "any_audit_fixed"),
        (f"any audit: {arm}", "any_audit_arm"),
        ("plug-in", "bound_plugin_arm"), ("verdict", "verdict_plugin_arm"),
        ("analytic", "bound_analytic"), ("verdict fixed", "verdict_analytic_fixed"),
        (f"verdict {arm}", "verdict_analytic_arm"),
    ]  # fmt: skip
    tot = pooled(rows)
    out = [
        "## Pooled over the cells",
        "",
        "| cells | trials | unsafe: fixed -> arm | falls: fixed -> arm | discordant falls: only "
        "fixed / only arm | McNemar p (pooled) |",
        "|---|---|---|---|---|---|",
        f"| {tot['cells']} | {tot['trials']} | {tot['unsafe_fixed']} -> {tot['unsafe_arm']} | "
        f"{tot['falls_fixed']} -> {tot['falls_arm']} | {tot['falls_only_fixed']} / "
        f"{tot['falls_only_arm']} | {tot['falls_p']:.3g} |",
        "",
    ]
    for title, cols in (
        ("Unsafe and falls (paired)", targets),
        ("The step model's fit", fit),
        ("Bounds and verdicts", bounds),
    ):
        out += [f"## {title}", ""]
        if cols is bounds:
            out += [
                "`design floor`: the smallest certified bound these trials x audited states per "
                "trial can give, whatever the data; `any audit`: the smallest the trials' own h "
                "drops and model margins allow with any audit, every state audited and confirmed "
                "(testbed.stats.floors; docs/certified-bound.md, section 5).",
                "",
            ]
        out.append("| " + " | ".join(c for c, _ in cols) + " |")
        out.append("|" + "---|" * len(cols))
        out += ["| " + " | ".join(_fmt(r[k]) for _, k in cols) + " |" for r in rows]
        out.append("")
    return "\n".join(out)


def figure(out: Path, rows: list[dict], arm: str) -> Path:
    import matplotlib  # noqa: PLC0415 (the CLI's start-up stays fast without it)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    labels = [f"{r['variant']}\n{r['dmax']:g}\n{r['alpha']:g}" for r in rows]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(2, 2, figsize=(max(8, 0.9 * len(rows) + 3), 7), sharex=True)
    for ax, key, title in ((axes[0, 0], "unsafe", "unsafe trials"), (axes[0, 1], "falls", "falls")):
        ax.bar(x - 0.2, [r[f"{key}_fixed"] for r in rows], 0.4, label="fixed-timing filter")
        ax.bar(x + 0.2, [r[f"{key}_arm"] for r in rows], 0.4, label=arm)
        top = max(max(r[f"{key}_fixed"], r[f"{key}_arm"]) for r in rows)
        ax.set_ylim(0, 1.1 * max(top, 1))
        ax.set_title(f"{title} of {rows[0]['trials']} (paired)" + (", none" if top == 0 else ""))
    axes[0, 0].legend(fontsize=8)
    ax = axes[1, 0]
    ax.axhspan(-1.5, 1.5, color="0.85", label="+-1.5 mm target")
    ax.bar(x, [r["residual_mean_mm"] for r in rows], 0.5, color="C1", label=arm)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_title("residual mean, mm (every step)")
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    ax.bar(x - 0.2, [100 * r["audit_below_c_share_fixed"] for r in rows], 0.4)
    ax.bar(x + 0.2, [100 * r["audit_below_c_share"] for r in rows], 0.4)
    ax.axhline(5.0, color="k", ls="--", lw=0.8, label="5% target")
    ax.set_title("audited states with E[h'|x] < alpha h - c, %")
    ax.legend(fontsize=8)
    for ax in axes[1]:
        ax.set_xticks(x, labels, fontsize=7)
    fig.tight_layout()
    path = out / "study.png"
    save_figure_atomic(fig, path, dpi=120)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.timing_aware_study")
    p.add_argument("--study", required=True, type=Path, help="folder robust_timing wrote into")
    p.add_argument("--arm", default="aware_through", help="the arm's folder name")
    p.add_argument("--out", required=True, type=Path)
    args = p.parse_args(argv)
    found = cells(args.study, args.arm)
    if not found:
        raise UsageError(f"--study {args.study}: no cell holds both fixed/ and {args.arm}/ trials")
    rows = []
    for c in found:
        try:
            rows.append(cell_row(c, args.arm))
        except UsageError as exc:  # a cell still running, or a mismatch: say so, go on
            print(f"skipped: {exc}", file=sys.stderr)
    if not rows:
        raise UsageError(f"--study {args.study}: no complete cell")
    rows = sort_cells(rows)
    text = report(rows, args.arm)
    write_tables(args.out, "study.csv", rows, text)
    figure(args.out, rows, args.arm)
    print(text)
    return 0


if __name__ == "__main__":
    cli_main(main)
