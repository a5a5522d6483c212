"""The certified bound on full-body cells: a table of the runs' certificates and verdicts.

    python -m experiments.certified_cells RUN_DIR [RUN_DIR ...] [--out results/certified]

Each RUN_DIR is a finished ``python -m testbed.run`` folder (``results.json``, schema 2). Writes
``OUT/certified.csv`` (one row per run: the cell, the counts, the three bounds and their verdicts,
the certificate's parts and chosen grid point) and ``OUT/report.md`` (the table first, then which
part of the certificate dominates in each run), both generated from the runs' files, and copies each
run's ``results.json`` to ``OUT/<name>.results.json``.
"""

from __future__ import annotations

import csv
import io
import json
import math
import shutil
from pathlib import Path

from experiments.timing_arms import ARMS
from experiments.timing_aware_pilot import load_run
from testbed.runner.atomic import write_text_atomic
from testbed.runner.cli import ArgumentParser, UsageError, check_out_dir
from testbed.runner.run_folder import json_default
from testbed.study.compare import aggregate
from testbed.study.trial import TrialConfig

CERT_FIELDS = (  # copied from the certificate (testbed.stats.certify.Certificate)
    "rule",  # the deficit rule chosen (absent from runs made before session 20: floor)
    "floor_rule_bound",  # the certificate with the floor rule alone (absent before session 20)
    "freedman",
    "trial_mass",
    "state_mass",
    "delta",
    "bias",
    "deficit",
    "sigma",
    "flagged_trials",
    "exceeding_trials",
    "deficit_median",
    "gap_deficit_median",
    "threshold",
)
FIELDS = (
    "run",
    "arm",
    "model",
    "variant",
    "dmax",
    "alpha",
    "K",
    "trials",
    "unsafe",
    "falls",
    "audit_states",
    "audit_pushes",
    "audited",
    "bound_certified",
    "verdict_certified",
    *CERT_FIELDS,
    "bound_plugin",
    "verdict_plugin",
    "bound_analytic",
    "verdict_analytic",
    "reason",
    "seconds_per_trial",
)


def arm_of(meta: dict) -> str:
    """The arm a stored trial config walks: ``fixed`` (the fixed-timing filter) or the name in
    `experiments.timing_arms.ARMS` whose options are exactly the config's timing and swing
    options."""
    arm_keys = ("timing_", "robust_", "safe_", "swing_")
    timing = {k: v for k, v in meta.items() if k.startswith(arm_keys)}
    if not any(timing.values()):
        return "fixed"
    for name, arm in ARMS.items():
        if arm.changes == timing:
            return name
    return "other"


def first_trials(run: Path, n: int) -> dict:
    """The run's results for its first ``n`` trials (by index, so runs of one seed compare on the
    same trials): `testbed.study.compare.aggregate` of those records, as ``results.json`` holds."""
    cfg, recs, seed = load_run(run)
    if len(recs) < n:
        raise ValueError(f"{run}: {len(recs)} trials, fewer than --first {n}")
    return aggregate(recs[:n], TrialConfig.from_stored(cfg), seed=seed)["results"]


def row(run: Path, first: int | None = None) -> dict:
    """One CSV row from a run folder's results.json (or its first ``first`` trials re-aggregated)
    and its stored trial config."""
    res = (
        json.loads((run / "results.json").read_text())
        if first is None
        else json.loads(json.dumps(first_trials(run, first), default=json_default))
    )
    if res.get("schema_version", 1) < 2 or res.get("certificate") is None:
        raise ValueError(f"{run}: results.json has no certificate (schema 2 is needed)")
    meta = json.loads((run / "trials.run.json").read_text())["config"]["trial"]
    cert, v = res["certificate"], res["verdicts"]
    return {
        "run": run.name if first is None else f"{run.name} (first {first})",
        "arm": arm_of(meta),
        "model": res["model"],
        "variant": res["model"] if meta.get("hold_cop", True) else "ankle",
        "dmax": res["dmax"],
        "alpha": res["alpha"],
        "K": res["K"],
        "trials": res["trials"],
        "unsafe": res["unsafe"],
        "falls": res["falls"],
        "audit_states": meta["audit_states"],
        "audit_pushes": meta["audit_pushes"],
        "audited": cert["states"],
        "bound_certified": cert["bound"],
        "verdict_certified": v["certified"]["verdict"],
        **{k: cert.get(k) for k in (*CERT_FIELDS, "reason")},
        "bound_plugin": res["bound_plugin"],
        "verdict_plugin": v["plugin"]["verdict"],
        "bound_analytic": res["bound_analytic"],
        "verdict_analytic": v["analytic"]["verdict"],
        "seconds_per_trial": res.get("seconds_per_trial"),
        "profile": cert.get("profile", []),
    }


def _g(x, digits=3) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}g}"


def report(rows: list[dict]) -> str:
    lines = [
        "# The certified bound on full-body cells",
        "",
        "Each row is one `python -m testbed.run` folder. The certified bound holds with 95% "
        "joint confidence (docs/certified-bound.md); it is the sum of the Freedman term at the "
        "chosen grid point, the trial tail (increments above delta or deficit sums above the "
        "budget, under the deficit rule chosen) "
        "and the state tail (trials with a flagged audited state, times (K - 1) / (0.9 S)).",
        "",
        "| run | arm | variant | dmax | alpha | trials | unsafe | falls | S x N | certified = "
        "Freedman + trial + state | verdict | deficit rule (floor rule alone) | plug-in (verdict) "
        "| analytic (verdict) | delta / b* / budget / sigma, m | flagged trials |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['run']} | {r['arm']} | {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | "
            f"{r['trials']} | {r['unsafe']} | {r['falls']} | "
            f"{r['audit_states']} x {r['audit_pushes']} | "
            f"{_g(r['bound_certified'])} = {_g(r['freedman'])} + {_g(r['trial_mass'])} + "
            f"{_g(r['state_mass'])} | {r['verdict_certified']} | {r.get('rule') or 'floor'} "
            f"({_g(r.get('floor_rule_bound')) if r.get('rule') else 'the only rule'}) | "
            f"{_g(r['bound_plugin'])} "
            f"({r['verdict_plugin']}) | {_g(r['bound_analytic'])} ({r['verdict_analytic']}) | "
            f"{_g(r['delta'])} / {_g(r['bias'])} / {_g(r['deficit'])} / {_g(r['sigma'])} | "
            f"{r['flagged_trials']} |"
        )
    lines += ["", "## What dominates", ""]
    for r in rows:
        parts = {
            "the Freedman term": r["freedman"],
            "the trial tail": r["trial_mass"],
            "the state tail": r["state_mass"],
        }
        top = max(parts, key=parts.get)
        lines.append(
            f"- {r['run']}: {top} ({_g(parts[top])} of {_g(r['bound_certified'])})"
            + (f"; {r['reason']}" if r["reason"] else "")
            + (
                f". The median trial's discounted deficit sum is {_g(r['gap_deficit_median'])} m "
                f"from the realized model margins alone (b* = 0) and {_g(r['deficit_median'])} m "
                f"at the chosen b* = {_g(r['bias'])} m, against alpha^K h_0 = "
                f"{_g(r['threshold'])} m"
                if r.get("threshold") is not None
                else ""
            )
        )
    lines += [
        "",
        "## What each model-error allowance b* costs",
        "",
        "The audit confirms the model's mean error is >= -b* at the audited states only for b* "
        "large enough (flagged trials: at the best sigma); the deficit each step then pays is "
        "the chosen rule's (max(0, b* - gap_k) for the floor rule, max(b* - gap_k, -(delta + "
        "(1 - alpha) h_k)) for the credit rule), summed (discounted) per trial, against "
        "alpha^K h_0.",
        "",
    ]
    for r in rows:
        prof = r.get("profile") or []
        if not prof:
            continue
        lines += [
            f"**{r['run']}** (alpha^K h_0 = {_g(r['threshold'])} m)",
            "",
            "| b* (m) | flagged trials | median deficit sum (m) |",
            "|---|---|---|",
        ]
        lines += [
            f"| {_g(p['bias'])} | {p['flagged_trials']} | {_g(p['deficit_median'])} |" for p in prof
        ]
        lines.append("")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.certified_cells", description=__doc__.split("\n")[0]
    )
    p.add_argument("runs", nargs="+", help="finished run folders (python -m testbed.run --out ...)")
    p.add_argument(
        "--out", default="results/certified", help="output folder (default results/certified)"
    )
    p.add_argument(
        "--first",
        type=int,
        default=None,
        help="also tabulate each run re-aggregated on its first N trials (runs of one seed then "
        "compare on the same trials)",
    )
    args = p.parse_args(argv)
    if args.first is not None and args.first < 2:
        raise UsageError(f"--first must be >= 2, got {args.first}")
    runs = [Path(r) for r in args.runs]
    for r in runs:
        if not (r / "results.json").is_file() or not (r / "trials.run.json").is_file():
            raise UsageError(
                f"RUN_DIR: {r} is not a finished run folder (no results.json / trials.run.json)"
            )
    try:
        rows = [row(r) for r in runs]
        if args.first is not None:
            rows += [
                row(r, args.first) for r, full in zip(runs, rows) if full["trials"] > args.first
            ]
    except ValueError as err:
        raise UsageError(f"RUN_DIR: {err}") from None
    out = check_out_dir(Path(args.out))
    out.mkdir(parents=True, exist_ok=True)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=FIELDS, extrasaction="ignore")
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(out / "certified.csv", buf.getvalue())
    text = report(rows)
    write_text_atomic(out / "report.md", text)
    for r in runs:
        shutil.copyfile(r / "results.json", out / f"{r.name}.results.json")
    print(text)
    return 0


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
