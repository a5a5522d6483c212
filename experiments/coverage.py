"""Coverage of the certified, plug-in and analytic bounds on processes whose truth is known.

``python -m experiments.coverage [--reps 200] [--trials 200] [--audit-states S] [--audit-pushes N]
[--truth-trials 1000000] [--out results/coverage] [--quick]``

Processes (testbed.processes): the reduced-order HLIP closed loop under the exact push images
("exact"), the same with a state-dependent bias the model does not know ("biased"), and with heavy-
tailed pushes ("heavy"), each at the cells of `STUDIES`. Per process and cell:

* truth: P(unsafe by K) from ``--truth-trials`` fresh trials (Clopper-Pearson interval);
* per replication (``--reps``, one ``SeedSequence`` each, spawned from the study's): ``--trials`` trials,
  ``--audit-states`` audited states per trial (uniform without replacement from 1..K-1, from their own
  stream) under ``--audit-pushes`` fresh pushes, and three bounds on P(unsafe by K):
  certified (`testbed.certify.certify`), plug-in (testbed.compare.aggregate's: the residual estimates of
  `testbed.estimation.estimate_residual_stats` in Thm. 3) and analytic (Thm. 3 with the nominal push
  distribution's analytic delta and sigma, c = 0);
* coverage: the fraction of replications whose bound is >= the truth's point estimate, with its
  Clopper-Pearson interval.

Outputs in OUT (each written atomically): ``coverage.csv`` (one row per process x cell),
``replications.csv`` (one row per replication), ``coverage.png`` and ``report.md``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import csv  # noqa: E402
import dataclasses  # noqa: E402
import inspect  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from testbed.processes import HlipProcess, ProcessSpec  # noqa: E402
from testbed.validation import UsageError, _integer, check_out_dir, check_trials, cli_main  # noqa: E402

LEVEL = 0.95  # joint level of the certificate, level of every interval
SEED = 20261216  # root of every SeedSequence of the study

# (process, cell, spec), chosen by the scan of `scan_cells` (scan.csv; see report.md, "Cells"):
# A: alpha = 0.999, dmax = 1.2 m/s: the exact truth is moderate (~0.007) and the analytic and plug-in bounds
#    are below 1 (~0.85); the variants raise the truth to ~0.02-0.06.
# B: alpha = 0.999, dmax = 0.05 m/s: the exact truth is ~0, the certified bound is not vacuous (~0.2) and the
#    plug-in bound is ~0; the variants raise the truth to ~0.001-0.05 there.
STUDIES = (
    ("exact", "A", ProcessSpec("exact", 0.999, 1.2)),
    ("exact", "B", ProcessSpec("exact", 0.999, 0.05)),
    ("biased", "A", ProcessSpec("biased", 0.999, 1.2, bias=0.1, bias_below=0.5)),
    ("biased", "B", ProcessSpec("biased", 0.999, 0.05, bias=0.03, bias_below=0.8)),
    ("heavy", "A", ProcessSpec("heavy", 0.999, 1.2, heavy_prob=0.02, heavy_scale=8.0)),
    ("heavy", "B", ProcessSpec("heavy", 0.999, 0.05, heavy_prob=3e-4, heavy_scale=200.0)),
    ("heavy", "B+", ProcessSpec("heavy", 0.999, 0.05, heavy_prob=1.5e-3, heavy_scale=200.0)),
)
SCAN_ALPHAS = (0.9, 0.95, 0.99, 0.999)
SCAN_DMAXS = (0.05, 0.3, 0.5, 1.2, 2.0)
SCAN_TRIALS = 20_000
QUICK = {"reps": 20, "trials": 100, "audit_states": 74, "audit_pushes": 16, "truth_trials": 200_000}


# ---------------------------------------------------------------------------------------------------
# One replication.


def certify_run(proc: HlipProcess, traj, audit, pred: np.ndarray, level: float = LEVEL):
    """`testbed.certify.certify` on one run's stopped paths, model margins and audit.

    Passes the model's margins ``gap_k`` and its prediction ``h_hat(x_0)`` of ``h_1`` where certify's
    signature asks for them (its interface has both forms: with and without the model's mean).
    """
    from testbed.certify import certify

    params = inspect.signature(certify).parameters
    args = [traj.stopped_paths()]
    if "gaps" in params:
        args.append(proc.gaps(traj, pred))
    if "h1_hat" in params:
        args.append(float(pred[0, 0]))
    args.append(audit)
    return certify(*args, alpha=proc.spec.alpha, K=proc.K, delta_ref=proc.delta_ref,
                   sigma_ref=proc.sigma_ref, level=level)


def plugin_bound(proc: HlipProcess, traj, pred: np.ndarray, level: float = LEVEL, seed: int = 0):
    """testbed.compare.aggregate's estimated bound: residual estimates (trials as units) in Thm. 3."""
    from testbed.compare import bound_curve
    from testbed.estimation import estimate_residual_stats

    res, groups = proc.residuals(traj, pred)
    est = estimate_residual_stats(res, level=level, groups=groups, seed=seed)
    bound = bound_curve(proc.h0, proc.K, est.delta_upper, est.sigma_upper, proc.spec.alpha, est.c_upper)
    return float(bound[proc.K]), est


def analytic_bound(proc: HlipProcess) -> float:
    from testbed.compare import bound_curve

    return float(bound_curve(proc.h0, proc.K, proc.delta_ref, proc.sigma_ref, proc.spec.alpha)[proc.K])


def _parts(cert) -> dict:
    d = cert.to_dict()
    jump = d.get("jump_mass", d.get("trial_mass", math.nan))  # renamed trial_mass when deficits came in
    return {"certified": float(d["bound"]), "freedman": float(d["freedman"]), "jump_mass": float(jump),
            "state_mass": float(d["state_mass"]), "cert_delta": float(d["delta"]),
            "cert_c": float(d.get("c", d.get("bias", math.nan))), "cert_sigma": float(d["sigma"]),
            "cert_deficit": float(d.get("deficit", 0.0)), "flagged_trials": int(d["flagged_trials"]),
            "reason": str(d["reason"])}


def deficit_diagnostics(proc: HlipProcess, traj, pred: np.ndarray, b: float) -> dict:
    """How the certificate's deficit budget is spent at its chosen b*: the median over trials of the discounted
    deficit sum ``sum_k alpha^(K-1-k) max(0, b* - gap_k)``, against ``alpha^K h_0``, and the share of steps
    whose model margin ``gap_k`` is below b* (NaN where the certificate has no b*)."""
    if not np.isfinite(b):
        return {"deficit_median": math.nan, "floor": math.nan, "share_gap_below_b": math.nan}
    alpha, K = proc.spec.alpha, proc.K
    gaps = proc.gaps(traj, pred)
    sums = np.array([np.maximum(0.0, b - g) @ alpha ** (K - 1 - np.arange(g.size, dtype=float)) for g in gaps])
    allg = np.concatenate(gaps) if gaps else np.zeros(0)
    return {"deficit_median": float(np.median(sums)), "floor": float(alpha**K * proc.h0),
            "share_gap_below_b": float(np.mean(allg < b)) if allg.size else math.nan}


def replicate(proc: HlipProcess, seed_seq: np.random.SeedSequence, trials: int, draws: int, pushes: int,
              level: float = LEVEL) -> dict:
    """One replication: trials, audit, the three bounds (and the certificate's parts)."""
    s_trials, s_states, s_pushes, s_boot = seed_seq.spawn(4)
    traj = proc.run(trials, np.random.default_rng(s_trials))
    pred = proc.predictions(traj)
    audit = proc.audit(traj, draws, pushes, np.random.default_rng(s_states), np.random.default_rng(s_pushes),
                       pred)
    cert = certify_run(proc, traj, audit, pred, level)
    plug, est = plugin_bound(proc, traj, pred, level, seed=int(s_boot.generate_state(1)[0]))
    parts = _parts(cert)
    return {"unsafe": int(traj.unsafe.sum()), "trials": trials, "audited_states": int(audit.trial.size),
            **parts, **deficit_diagnostics(proc, traj, pred, parts["cert_c"] if "deficit" in cert.to_dict()
                                           else math.nan),
            "plugin": plug, "plugin_c": est.c_upper, "plugin_delta": est.delta_upper,
            "plugin_sigma": est.sigma_upper, "analytic": analytic_bound(proc)}


def true_probability(proc: HlipProcess, n: int, seed_seq: np.random.SeedSequence, level: float = LEVEL):
    """(failures, n, low, high): P(unsafe by K) from ``n`` fresh trials, Clopper-Pearson ``level``."""
    from testbed.stats import clopper_pearson

    f = proc.failure_count(n, np.random.default_rng(seed_seq))
    lo, hi = clopper_pearson(f, n, level)
    return f, n, float(lo), float(hi)


# ---------------------------------------------------------------------------------------------------
# The study.


def study_seed(index: int) -> np.random.SeedSequence:
    """The SeedSequence of study ``index`` of `STUDIES` (keyed, so a subset keeps its seeds)."""
    return np.random.SeedSequence(SEED, spawn_key=(index,))


def coverage(bounds: np.ndarray, truth: float, level: float = LEVEL) -> tuple[float, float, float]:
    """(fraction of bounds >= truth, Clopper-Pearson low, high)."""
    from testbed.stats import clopper_pearson

    ok = int(np.sum(np.asarray(bounds) >= truth))
    lo, hi = clopper_pearson(ok, len(bounds), level)
    return ok / len(bounds), float(lo), float(hi)


def run_study(index: int, reps: int, trials: int, draws: int, pushes: int, truth_trials: int,
              level: float = LEVEL, log=None) -> tuple[dict, list[dict]]:
    """One (process, cell) of `STUDIES`: its summary row and its replications."""
    kind, cell, spec = STUDIES[index]
    proc = HlipProcess(spec)
    root = study_seed(index)
    s_truth, s_reps = root.spawn(2)
    t0 = time.perf_counter()
    f, n, lo, hi = true_probability(proc, truth_trials, s_truth, level)
    truth = f / n
    t1 = time.perf_counter()
    rows = []
    for j, ss in enumerate(s_reps.spawn(reps)):
        r = replicate(proc, ss, trials, draws, pushes, level)
        rows.append({"process": kind, "cell": cell, "rep": j, **r})
    t2 = time.perf_counter()
    summary = {"process": kind, "cell": cell, "alpha": spec.alpha, "dmax": spec.dmax,
               "variant": spec.label, "bias": spec.bias, "bias_below": spec.bias_below,
               "heavy_prob": spec.heavy_prob, "heavy_scale": spec.heavy_scale,
               "truth": truth, "truth_low": lo, "truth_high": hi, "truth_failures": f, "truth_trials": n,
               "reps": reps, "trials": trials, "audit_states": draws, "audit_pushes": pushes, "level": level}
    for name in ("certified", "plugin", "analytic"):
        b = np.array([r[name] for r in rows])
        cov, clo, chi = coverage(b, truth, level)
        summary.update({f"cov_{name}": cov, f"cov_{name}_low": clo, f"cov_{name}_high": chi,
                        f"mean_{name}": float(b.mean()), f"median_{name}": float(np.median(b)),
                        f"vacuous_{name}": float(np.mean(b >= 1.0))})
        # Coverage of the truth's CI upper limit too: a bound below it is not clearly below the truth.
        summary[f"cov_{name}_vs_truth_high"] = float(np.mean(b >= hi))
    for name in ("freedman", "jump_mass", "state_mass", "deficit_median", "floor", "share_gap_below_b", "cert_c",
                 "cert_delta", "cert_sigma", "cert_deficit", "plugin_c", "plugin_delta", "plugin_sigma"):
        summary[f"mean_{name}"] = float(np.mean([r[name] for r in rows]))
    summary["mean_empirical"] = float(np.mean([r["unsafe"] / r["trials"] for r in rows]))
    summary["mean_audited_states"] = float(np.mean([r["audited_states"] for r in rows]))
    summary["certified_reasons"] = "; ".join(sorted({r["reason"] for r in rows if r["reason"]}))
    summary["seconds_truth"] = round(t1 - t0, 2)
    summary["seconds_reps"] = round(t2 - t1, 2)
    if log is not None:
        print(f"{kind} {cell} ({spec.label}): truth {truth:.4g} [{lo:.4g}, {hi:.4g}]; coverage certified "
              f"{summary['cov_certified']:.3f}, plug-in {summary['cov_plugin']:.3f}, analytic "
              f"{summary['cov_analytic']:.3f}; {t1 - t0:.0f} s truth, {t2 - t1:.0f} s reps", file=log,
              flush=True)
    return summary, rows


def scan_cells(trials: int, rep_trials: int, draws: int, pushes: int, level: float = LEVEL) -> list[dict]:
    """The scan the cells were chosen by: per (alpha, dmax) of the exact process, the truth from ``trials``
    trials and one replication's certified and plug-in bounds, with the analytic bound."""
    rows = []
    for i, alpha in enumerate(SCAN_ALPHAS):
        for j, dmax in enumerate(SCAN_DMAXS):
            proc = HlipProcess(ProcessSpec("exact", alpha, dmax))
            ss = np.random.SeedSequence(SEED, spawn_key=(10_000, i, j))
            s_truth, s_rep = ss.spawn(2)
            f, n, lo, hi = true_probability(proc, trials, s_truth, level)
            r = replicate(proc, s_rep, rep_trials, draws, pushes, level)
            rows.append({"alpha": alpha, "dmax": dmax, "truth": f / n, "truth_low": lo, "truth_high": hi,
                         "truth_trials": n, "analytic": r["analytic"], "plugin": r["plugin"],
                         "certified": r["certified"]})
    return rows


def cells_note(scan: list[dict], summaries: list[dict]) -> list[str]:
    """The "Cells" section of report.md, from the scan's numbers."""
    lines = ["Scan of the exact process (scan.csv: truth from "
             f"{scan[0]['truth_trials']} trials per cell; certified and plug-in bounds from one replication):", "",
             "| alpha | dmax | truth | analytic | plug-in | certified |", "|---|---|---|---|---|---|"]
    for r in scan:
        lines.append(f"| {r['alpha']:g} | {r['dmax']:g} | {r['truth']:.4g} | {r['analytic']:.3g} | "
                     f"{r['plugin']:.3g} | {r['certified']:.3g} |")
    moderate = [r for r in scan if 0.005 <= r["truth"] <= 0.3]
    informative = [r for r in moderate if r["analytic"] < 0.95]
    lines += [""]
    if moderate:
        lines.append(
            f"{len(moderate)} of {len(scan)} scanned cells have a moderate truth (0.005-0.3); in "
            f"{len(moderate) - len(informative)} of them even the analytic bound is >= 0.95 (lowest analytic "
            f"bound among them {min(r['analytic'] for r in moderate):.3g}), and the certified bound is "
            f"{'1 in all' if all(r['certified'] >= 1 for r in moderate) else 'below 1 in some'} of them. "
            f"The analytic bound is below 0.5 only where the truth is "
            f"{max((r['truth'] for r in scan if r['analytic'] < 0.5), default=float('nan')):.2g} or less. So no "
            "cell is both moderate in truth and tight in any bound; the study uses two kinds of cell:")
    lines += ["",
              "* A (moderate truth, the bounds below 1 but far above it): alpha 0.999 and a large dmax;",
              "* B (tiny noise: the exact truth ~0, the certified bound not vacuous, the plug-in bound ~0): "
              "there a variant that raises the truth shows whether a bound notices.",
              "",
              "The variants' sizes (bias b metres toward the centre where h < a threshold; a push's image "
              "scaled by a factor with a small probability) were set per cell so that the truth rises above "
              "the exact process's and stays estimable by the truth run: "
              + "; ".join(f"{s['process']} {s['cell']}: {s['variant']}" for s in summaries) + "."]
    return lines


# ---------------------------------------------------------------------------------------------------
# Outputs.


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _csv_text(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def plot(path: Path, summaries: list[dict], reps: list[dict]) -> None:
    """Bounds per replication (strips) against the truth (line and CI band), one panel per process."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    kinds = list(dict.fromkeys(s["process"] for s in summaries))
    fig, axes = plt.subplots(1, len(kinds), figsize=(5.2 * len(kinds), 4.8), squeeze=False, sharey=True)
    names = (("certified", "C3", "certified"), ("plugin", "C0", "plug-in"), ("analytic", "C2", "analytic"))
    rng = np.random.default_rng(0)  # jitter only
    for ax, kind in zip(axes[0], kinds):
        mine = [s for s in summaries if s["process"] == kind]
        for ci, s in enumerate(mine):
            rows = [r for r in reps if r["process"] == kind and r["cell"] == s["cell"]]
            for bi, (name, color, label) in enumerate(names):
                x0 = ci * 4 + bi
                y = np.array([r[name] for r in rows])
                ax.scatter(x0 + rng.uniform(-0.3, 0.3, y.size), np.maximum(y, 1e-6), s=5, color=color,
                           alpha=0.35, lw=0, label=label if ci == 0 else None)
                ax.plot([x0 - 0.4, x0 + 0.4], [max(np.median(y), 1e-6)] * 2, color=color, lw=1.5)
                ax.text(x0, 1.6, f"{s[f'cov_{name}']:.2f}", ha="center", fontsize=7, color=color)
            xs = [ci * 4 - 0.6, ci * 4 + 2.6]
            ax.fill_between(xs, max(s["truth_low"], 1e-6), max(s["truth_high"], 1e-6), color="k", alpha=0.15, lw=0)
            ax.plot(xs, [max(s["truth"], 1e-6)] * 2, color="k", lw=1.2,
                    label="truth (CI)" if ci == 0 else None)
        ax.set_xticks([ci * 4 + 1 for ci in range(len(mine))],
                      [f"cell {s['cell']}\n" + s["variant"].replace(", ", "\n", 1).replace(", ", "\n", 1)
                       for s in mine], fontsize=6.5)
        ax.set_yscale("log")
        ax.set_ylim(1e-6, 3.0)
        ax.set_title(f"{kind}: bound per replication vs truth", fontsize=10)
        ax.grid(axis="y", alpha=0.3)
    axes[0, 0].set_ylabel("P(unsafe by K) (bounds floored at 1e-6)")
    axes[0, 0].legend(fontsize=7, loc="lower left", markerscale=2)
    fig.text(0.5, 0.005, "dots: one replication each (bounds below 1e-6 drawn at 1e-6); bars: medians; numbers: "
             "coverage (fraction of replications with bound >= truth); black line and band: truth and its CI",
             ha="center", fontsize=7)
    fig.tight_layout(rect=(0, 0.03, 1, 1))
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=130)
    plt.close(fig)
    os.replace(tmp, path)


def _fmt_cov(s, name):
    return f"{s[f'cov_{name}']:.3f} [{s[f'cov_{name}_low']:.3f}, {s[f'cov_{name}_high']:.3f}]"


def report(summaries: list[dict], meta: dict, scan: list[dict] | None = None) -> str:
    """report.md: the table, then findings generated from the numbers."""
    level = meta["level"]
    lines = ["# Coverage of the certified, plug-in and analytic bounds", "",
             f"{meta['reps']} replications of {meta['trials']} trials per process and cell, "
             f"{meta['audit_states']} audited states per trial under {meta['audit_pushes']} fresh pushes, "
             f"truth from {meta['truth_trials']} trials; every interval at {level:g} (Clopper-Pearson). "
             f"Coverage: fraction of replications whose bound is >= the truth's point estimate. "
             f"Generated by `python -m experiments.coverage` in {meta['wall_seconds']:.0f} s.", "",
             "| process | cell | truth [CI] | coverage certified [CI] | coverage plug-in [CI] | "
             "coverage analytic [CI] | mean certified | mean plug-in | analytic |",
             "|---|---|---|---|---|---|---|---|---|"]
    for s in summaries:
        lines.append(f"| {s['process']} | {s['cell']}: {s['variant']} | {s['truth']:.4g} "
                     f"[{s['truth_low']:.4g}, {s['truth_high']:.4g}] | {_fmt_cov(s, 'certified')} | "
                     f"{_fmt_cov(s, 'plugin')} | {_fmt_cov(s, 'analytic')} | {s['mean_certified']:.3g} | "
                     f"{s['mean_plugin']:.3g} | {s['mean_analytic']:.3g} |")
    lines += ["", "Certificate parts (means over replications) and plug-in estimates:", "",
              "| process | cell | vacuous certified | freedman | jump/trial mass | state mass | c or b* chosen | "
              "plug-in c | plug-in delta | plug-in sigma | vacuous plug-in |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in summaries:
        lines.append(f"| {s['process']} | {s['cell']} | {s['vacuous_certified']:.2f} | {s['mean_freedman']:.3g} | "
                     f"{s['mean_jump_mass']:.3g} | {s['mean_state_mass']:.3g} | {s['mean_cert_c']:.3g} | "
                     f"{s['mean_plugin_c']:.3g} | {s['mean_plugin_delta']:.3g} | {s['mean_plugin_sigma']:.3g} | "
                     f"{s['vacuous_plugin']:.2f} |")
    lines += ["", "## Findings", ""]
    lines += [f"- {t}" for t in findings(summaries, level)]
    if scan:
        lines += ["", "## Cells", ""] + cells_note(scan, summaries)
    return "\n".join(lines) + "\n"


def findings(summaries: list[dict], level: float) -> list[str]:
    out = []
    under = [s for s in summaries if s["cov_certified_high"] < level]
    worst = min(summaries, key=lambda s: s["cov_certified"])
    if under:
        out.append("The certified bound UNDER-COVERS in " + ", ".join(
            f"{s['process']} {s['cell']} (coverage {_fmt_cov(s, 'certified')})" for s in under)
            + f": its Clopper-Pearson upper limit is below {level:g}, a bug in the certificate or in its data.")
    else:
        out.append(f"The certified bound covers the truth everywhere: its lowest coverage is "
                   f"{worst['cov_certified']:.3f} ({worst['process']} {worst['cell']}), and no cell's "
                   f"Clopper-Pearson upper limit is below {level:g}.")
    vac = [s for s in summaries if s["vacuous_certified"] > 0.5]
    if vac:
        out.append(f"It is vacuous (= 1) in most replications of {len(vac)} of {len(summaries)} process-cells; "
                   "its parts at the best grid point (means): " + "; ".join(
                       f"{s['process']} {s['cell']}: freedman {s['mean_freedman']:.3g}, trial (jump/deficit) mass "
                       f"{s['mean_jump_mass']:.3g}, state mass {s['mean_state_mass']:.3g}" for s in vac) + ".")
        deficit = [s for s in vac if s["mean_jump_mass"] >= 0.5 and np.isfinite(s["mean_deficit_median"])]
        if deficit:
            out.append(
                "Where the trial mass is ~1 (" + ", ".join(f"{s['process']} {s['cell']}" for s in deficit) + "), "
                f"the cause is the deficit budget: the audit's one-sided per-state t test at {deficit[0]['audit_pushes']} "
                "pushes confirms E[h_(k+1)|x_k] >= h_hat - b* only for b* of the order of the per-state standard "
                "deviation (chosen b* " + ", ".join(f"{s['mean_cert_c']:.3g} m" for s in deficit) + "), the deficit "
                "max(0, b* - gap_k) accrues at every step whose model margin gap_k is below b* (the filter-active steps, where "
                "gap_k is only the small Jensen gain; share of such steps: "
                + ", ".join(f"{s['mean_share_gap_below_b']:.2f}" for s in deficit) + "), and the median trial's "
                "discounted deficit sum (" + ", ".join(f"{s['mean_deficit_median']:.3g} m" for s in deficit)
                + f") exceeds alpha^K h_0 = {deficit[0]['mean_floor']:.3g} m, so either the budget eats the whole "
                "Freedman threshold or nearly every trial exceeds it.")
        state = [s for s in vac if s["mean_state_mass"] >= 0.5]
        if state:
            out.append("Where the state mass is >= 0.5 (" + ", ".join(
                f"{s['process']} {s['cell']}: {s['mean_state_mass']:.3g}" for s in state) + "), audited states "
                "are flagged (a large push among the fresh pushes of a state fails its variance test), and each "
                "flagged trial is paid (K - 1) / (S state_level) times.")
    nonvac = [s for s in summaries if s["vacuous_certified"] <= 0.5]
    if nonvac:
        out.append("Where it is not vacuous: " + "; ".join(
            f"{s['process']} {s['cell']} mean {s['mean_certified']:.3g} against truth {s['truth']:.3g}"
            for s in nonvac) + ".")
    for kind in ("biased", "heavy"):
        mine = [s for s in summaries if s["process"] == kind]
        if not mine:
            continue
        parts = []
        for s in mine:
            exact = next((e for e in summaries if e["process"] == "exact" and e["cell"] == s["cell"]), None)
            rise = f" (exact: {exact['truth']:.3g})" if exact else ""
            verdict = ("under-covers" if s["cov_plugin_high"] < level else
                       "covers" if s["cov_plugin_low"] >= level or s["cov_plugin"] >= level else "is inconclusive")
            parts.append(f"cell {s['cell']}: truth {s['truth']:.3g}{rise}, plug-in coverage "
                         f"{_fmt_cov(s, 'plugin')} ({verdict}; mean plug-in bound {s['mean_plugin']:.3g}, "
                         f"its c {s['mean_plugin_c']:.3g} m)")
        out.append(f"{kind}: " + "; ".join(parts) + ".")
    an_under = [s for s in summaries if s["cov_analytic"] < 1.0 - 1e-12]
    out.append("The analytic bound (nominal delta, sigma, c = 0) is fixed before the data: it "
               + ("misses the truth in " + ", ".join(f"{s['process']} {s['cell']} (analytic {s['mean_analytic']:.3g}"
                                                    f" < truth {s['truth']:.3g})" for s in an_under)
                  if an_under else "covers the truth in every process-cell") + ".")
    return out


def write_outputs(out: Path, summaries: list[dict], reps: list[dict], meta: dict,
                  scan: list[dict] | None = None) -> list[Path]:
    paths = [out / "coverage.csv", out / "replications.csv", out / "coverage.png", out / "report.md",
             out / "study.json"]
    if scan:
        paths.append(out / "scan.csv")
        _write_atomic(paths[-1], _csv_text(scan))
    _write_atomic(paths[0], _csv_text(summaries))
    _write_atomic(paths[1], _csv_text(reps))
    plot(paths[2], summaries, reps)
    _write_atomic(paths[3], report(summaries, meta, scan))
    _write_atomic(paths[4], json.dumps(meta, indent=2, sort_keys=True) + "\n")
    return paths


# ---------------------------------------------------------------------------------------------------
# CLI.


def parse_args(argv=None):
    p = argparse.ArgumentParser(prog="python -m experiments.coverage", description=__doc__.split("\n")[0])
    p.add_argument("--reps", default="200", help="replications per process and cell (>= 2)")
    p.add_argument("--trials", default="200", help="trials per replication (>= 2)")
    p.add_argument("--audit-states", default="74", help="audited states per trial, 1..K-1 (K = 75)")
    p.add_argument("--audit-pushes", default="16", help="fresh pushes per audited state (>= 5)")
    p.add_argument("--truth-trials", default="1000000", help="trials of the truth run per process and cell")
    p.add_argument("--out", default="results/coverage", help="output folder")
    p.add_argument("--quick", action="store_true",
                   help="small run: " + ", ".join(f"{k.replace('_', '-')} {v}" for k, v in QUICK.items()))
    p.add_argument("--no-scan", action="store_true", help="skip the exact process's cell scan (scan.csv)")
    p.add_argument("--only", default=None,
                   help="comma-separated process names or process:cell pairs (default: all of STUDIES)")
    return p.parse_args(argv)


def select(only: str | None) -> list[int]:
    if only is None:
        return list(range(len(STUDIES)))
    want = [w.strip() for w in only.split(",") if w.strip()]
    known = {f"{k}:{c}" for k, c, _ in STUDIES} | {k for k, _, _ in STUDIES}
    for w in want:
        if w not in known:
            raise UsageError(f"unknown --only entry {w!r}; choices are {', '.join(sorted(known))}")
    return [i for i, (k, c, _) in enumerate(STUDIES) if k in want or f"{k}:{c}" in want]


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.quick:
        for k, v in QUICK.items():
            setattr(args, k, v)
    reps = _integer("reps", args.reps, 2)
    trials = check_trials(args.trials)
    if trials < 2:
        raise UsageError(f"trials must be >= 2 (the certificate needs two), got {trials}")
    K = HlipProcess(STUDIES[0][2]).K
    draws = _integer("audit-states", args.audit_states, 1)
    if draws > K - 1:
        raise UsageError(f"audit-states must be <= K - 1 = {K - 1}, got {draws}")
    pushes = _integer("audit-pushes", args.audit_pushes, 5)
    truth_trials = _integer("truth-trials", args.truth_trials, 1)
    chosen = select(args.only)
    out = check_out_dir(args.out)
    wall = time.perf_counter()
    summaries, reps_rows = [], []
    for i in chosen:
        s, rows = run_study(i, reps, trials, draws, pushes, truth_trials, LEVEL, log=sys.stderr)
        summaries.append(s)
        reps_rows.extend(rows)
    scan = None
    if not args.no_scan:
        t0 = time.perf_counter()
        scan = scan_cells(SCAN_TRIALS if not args.quick else 2000, trials, draws, pushes, LEVEL)
        print(f"scan of {len(scan)} exact cells: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    meta = {"reps": reps, "trials": trials, "audit_states": draws, "audit_pushes": pushes,
            "truth_trials": truth_trials, "level": LEVEL, "seed": SEED, "K": K,
            "studies": [{"process": STUDIES[i][0], "cell": STUDIES[i][1], **dataclasses.asdict(STUDIES[i][2])}
                        for i in chosen],
            "wall_seconds": round(time.perf_counter() - wall, 1)}
    paths = write_outputs(out, summaries, reps_rows, meta, scan)
    print(json.dumps({"out": str(out), "files": [str(p) for p in paths], "wall_seconds": meta["wall_seconds"]}))
    return 0


if __name__ == "__main__":
    cli_main(main)
