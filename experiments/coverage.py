"""Coverage of the certified, plug-in and analytic bounds on processes whose truth is known.

``python -m experiments.coverage [--reps 200] [--trials 200] [--audit-states S] [--audit-pushes N]
[--truth-trials 1000000] [--out results/coverage] [--quick]``

Processes (testbed.reduced.processes): the reduced-order HLIP closed loop under the exact push
images ("exact"), the same with a state-dependent bias the model does not know ("biased"), and with
heavy- tailed pushes ("heavy"), each at the cells of `STUDIES`. Per process and cell:

* truth: P(unsafe by K) from ``--truth-trials`` fresh trials (Clopper-Pearson interval);
* per replication (``--reps``, one ``SeedSequence`` each, spawned from the study's): ``--trials``
  trials, ``--audit-states`` audited states per trial (uniform without replacement from 1..K-1, from
  their own stream) under ``--audit-pushes`` fresh pushes, and three bounds on P(unsafe by K):
  certified (`testbed.stats.certify.certify`), plug-in (testbed.study.compare.aggregate's: the
  residual estimates of `testbed.stats.estimation.estimate_residual_stats` in Thm. 3) and analytic
  (Thm. 3 with the nominal push distribution's analytic delta and sigma, c = 0);
* coverage: the fraction of replications whose bound is >= the truth's point estimate, with its
  Clopper-Pearson interval.

Outputs in OUT (each written atomically): ``coverage.csv`` (one row per process x cell),
``replications.csv`` (one row per replication), ``coverage.png`` and ``report.md``.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import csv  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from experiments.coverage_replication import (  # noqa: E402
    premise_check,
    replicate,
    true_probability,
)
from experiments.coverage_report import write_outputs  # noqa: E402
from testbed.reduced.processes import HlipProcess, ProcessSpec  # noqa: E402
from testbed.runner.cli import (  # noqa: E402
    ArgumentParser,
    UsageError,
    check_integer,
    check_out_dir,
    check_trials,
    cli_main,
)
from testbed.stats import LEVEL  # noqa: E402  (joint level of the certificate, level of every interval)
from testbed.stats.binomial import clopper_pearson  # noqa: E402

SEED = 20261216  # root of every SeedSequence of the study

# (process, cell, spec), chosen by the scan of `scan_cells` (scan.csv; see report.md, "Cells"): A:
# alpha = 0.999, dmax = 1.2 m/s: the exact truth is moderate (~0.007) and the analytic and plug-in
# bounds
#    are below 1 (~0.85); the variants raise the truth to ~0.02-0.06.
# B: alpha = 0.999, dmax = 0.05 m/s: the exact truth is ~0, the certified bound is not vacuous
# (~0.2) and the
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


# --------------------------------------------------------------------------------------------------
# The study.


def study_seed(index: int) -> np.random.SeedSequence:
    """The SeedSequence of study ``index`` of `STUDIES` (keyed, so a subset keeps its seeds)."""
    return np.random.SeedSequence(SEED, spawn_key=(index,))


def coverage(bounds: np.ndarray, truth: float, level: float = LEVEL) -> tuple[float, float, float]:
    """(fraction of bounds >= truth, Clopper-Pearson low, high)."""
    ok = int(np.sum(np.asarray(bounds) >= truth))
    lo, hi = clopper_pearson(ok, len(bounds), level)
    return ok / len(bounds), float(lo), float(hi)


def run_study(
    index: int,
    reps: int,
    trials: int,
    draws: int,
    pushes: int,
    truth_trials: int,
    level: float = LEVEL,
    log=None,
) -> tuple[dict, list[dict]]:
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
    summary = {
        "process": kind,
        "cell": cell,
        "alpha": spec.alpha,
        "dmax": spec.dmax,
        "variant": spec.label,
        "bias": spec.bias,
        "bias_below": spec.bias_below,
        "heavy_prob": spec.heavy_prob,
        "heavy_scale": spec.heavy_scale,
        "truth": truth,
        "truth_low": lo,
        "truth_high": hi,
        "truth_failures": f,
        "truth_trials": n,
        "reps": reps,
        "trials": trials,
        "audit_states": draws,
        "audit_pushes": pushes,
        "level": level,
    }
    for name in ("certified", "plugin", "analytic"):
        b = np.array([r[name] for r in rows])
        cov, clo, chi = coverage(b, truth, level)
        summary.update(
            {
                f"cov_{name}": cov,
                f"cov_{name}_low": clo,
                f"cov_{name}_high": chi,
                f"mean_{name}": float(b.mean()),
                f"median_{name}": float(np.median(b)),
                f"vacuous_{name}": float(np.mean(b >= 1.0)),
            }
        )
        # Coverage of the truth's CI upper limit too: a bound below it is not clearly below the
        # truth.
        summary[f"cov_{name}_vs_truth_high"] = float(np.mean(b >= hi))
    for name in (
        "freedman",
        "trial_mass",
        "state_mass",
        "deficit_median",
        "credit_deficit_median",
        "floor",
        "share_gap_below_b",
        "cert_bias",
        "cert_delta",
        "cert_sigma",
        "cert_deficit",
        "cert_credit",
        "plugin_c",
        "plugin_delta",
        "plugin_sigma",
    ):
        summary[f"mean_{name}"] = float(np.mean([r[name] for r in rows]))
    sig = float(np.median([r["cert_sigma"] for r in rows]))
    bst = float(np.median([r["cert_bias"] for r in rows]))
    premise = premise_check(proc, root.spawn(3)[2], sig, bst, audit_pushes=pushes)
    summary.update({f"premise_{k}": v for k, v in premise.items()})
    summary["mean_empirical"] = float(np.mean([r["unsafe"] / r["trials"] for r in rows]))
    summary["mean_audited_states"] = float(np.mean([r["audited_states"] for r in rows]))
    summary["certified_reasons"] = "; ".join(sorted({r["reason"] for r in rows if r["reason"]}))
    summary["seconds_truth"] = round(t1 - t0, 2)
    summary["seconds_reps"] = round(t2 - t1, 2)
    if log is not None:
        print(
            f"{kind} {cell} ({spec.label}): truth {truth:.4g} [{lo:.4g}, {hi:.4g}]; coverage "
            f"certified {summary['cov_certified']:.3f}, plug-in {summary['cov_plugin']:.3f}, "
            f"analytic {summary['cov_analytic']:.3f}; {t1 - t0:.0f} s truth, {t2 - t1:.0f} s reps",
            file=log,
            flush=True,
        )
    return summary, rows


def scan_cells(
    trials: int, rep_trials: int, draws: int, pushes: int, level: float = LEVEL
) -> list[dict]:
    """The scan the cells were chosen by: per (alpha, dmax) of the exact process, the truth from
    ``trials`` trials and one replication's certified and plug-in bounds, with the analytic
    bound."""
    rows = []
    for i, alpha in enumerate(SCAN_ALPHAS):
        for j, dmax in enumerate(SCAN_DMAXS):
            proc = HlipProcess(ProcessSpec("exact", alpha, dmax))
            ss = np.random.SeedSequence(SEED, spawn_key=(10_000, i, j))
            s_truth, s_rep = ss.spawn(2)
            f, n, lo, hi = true_probability(proc, trials, s_truth, level)
            r = replicate(proc, s_rep, rep_trials, draws, pushes, level)
            rows.append(
                {
                    "alpha": alpha,
                    "dmax": dmax,
                    "truth": f / n,
                    "truth_low": lo,
                    "truth_high": hi,
                    "truth_trials": n,
                    "analytic": r["analytic"],
                    "plugin": r["plugin"],
                    "certified": r["certified"],
                }
            )
    return rows


# --------------------------------------------------------------------------------------------------
# CLI.


def _parse_value(v: str):
    for cast in (int, float):
        try:
            return cast(v)
        except ValueError:
            pass
    return {"True": True, "False": False}.get(v, v)


def read_outputs(out: Path):
    """(summaries, replications, meta, scan) as `write_outputs` wrote them (CSV values parsed
    back)."""

    def rows(name):
        path = out / name
        if not path.exists():
            return None
        with open(path, newline="") as f:
            return [{k: _parse_value(v) for k, v in r.items()} for r in csv.DictReader(f)]

    for name in ("coverage.csv", "replications.csv", "study.json"):
        if not (out / name).exists():
            raise UsageError(f"--report-only: {out / name} is missing (run the study first)")
    meta = json.loads((out / "study.json").read_text())
    return rows("coverage.csv"), rows("replications.csv"), meta, rows("scan.csv")


def parse_args(argv=None):
    p = ArgumentParser(prog="python -m experiments.coverage", description=__doc__.split("\n")[0])
    p.add_argument("--reps", default="200", help="replications per process and cell (>= 2)")
    p.add_argument("--trials", default="200", help="trials per replication (>= 2)")
    p.add_argument("--audit-states", default="74", help="audited states per trial, 1..K-1 (K = 75)")
    p.add_argument("--audit-pushes", default="16", help="fresh pushes per audited state (>= 5)")
    p.add_argument(
        "--truth-trials", default="1000000", help="trials of the truth run per process and cell"
    )
    p.add_argument("--out", default="results/coverage", help="output folder")
    p.add_argument(
        "--quick",
        action="store_true",
        help="small run: " + ", ".join(f"{k.replace('_', '-')} {v}" for k, v in QUICK.items()),
    )
    p.add_argument(
        "--report-only",
        action="store_true",
        help="redo report.md, coverage.png and the CSVs from the files in OUT (no simulation)",
    )
    p.add_argument(
        "--no-scan", action="store_true", help="skip the exact process's cell scan (scan.csv)"
    )
    p.add_argument(
        "--only",
        default=None,
        help="comma-separated process names or process:cell pairs (default: all of STUDIES)",
    )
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
    reps = check_integer("reps", args.reps, 2)
    trials = check_trials(args.trials)
    if trials < 2:
        raise UsageError(f"trials must be >= 2 (the certificate needs two), got {trials}")
    K = HlipProcess(STUDIES[0][2]).K
    draws = check_integer("audit-states", args.audit_states, 1)
    if draws > K - 1:
        raise UsageError(f"audit-states must be <= K - 1 = {K - 1}, got {draws}")
    pushes = check_integer("audit-pushes", args.audit_pushes, 5)
    truth_trials = check_integer("truth-trials", args.truth_trials, 1)
    chosen = select(args.only)
    out = check_out_dir(args.out)
    if args.report_only:
        summaries, reps_rows, meta, scan = read_outputs(out)
        paths = write_outputs(out, summaries, reps_rows, meta, scan)
        print(json.dumps({"out": str(out), "files": [str(p) for p in paths]}))
        return 0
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
        print(
            f"scan of {len(scan)} exact cells: {time.perf_counter() - t0:.0f} s",
            file=sys.stderr,
            flush=True,
        )
    meta = {
        "reps": reps,
        "trials": trials,
        "audit_states": draws,
        "audit_pushes": pushes,
        "truth_trials": truth_trials,
        "level": LEVEL,
        "seed": SEED,
        "K": K,
        "studies": [
            {"process": STUDIES[i][0], "cell": STUDIES[i][1], **dataclasses.asdict(STUDIES[i][2])}
            for i in chosen
        ],
        "wall_seconds": round(time.perf_counter() - wall, 1),
    }
    paths = write_outputs(out, summaries, reps_rows, meta, scan)
    print(
        json.dumps(
            {
                "out": str(out),
                "files": [str(p) for p in paths],
                "wall_seconds": meta["wall_seconds"],
            }
        )
    )
    return 0


if __name__ == "__main__":
    cli_main(main)
