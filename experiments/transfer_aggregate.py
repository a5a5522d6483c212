"""Stage 2 of the transfer study: each cell's trials on disk aggregated (testbed.study.compare).

Writes the cell's ``results.json`` and ``curves.npz`` and one row of ``OUT/transfer.csv``, with the
verdict columns of experiments.transfer_verdicts; ``read_csv`` reads the rows back for stage 3.
"""

from __future__ import annotations

import csv
import io
import json
import math
import sys
from pathlib import Path

from experiments.transfer_study import VARIANTS, Study, cell_dir
from experiments.transfer_verdicts import KINDS, verdict_columns
from testbed.runner.atomic import write_text_atomic
from testbed.runner.run_folder import read_trials
from testbed.stats import LEVEL
from testbed.stats.binomial import clopper_pearson
from testbed.study.compare import aggregate
from testbed.study.results_files import write_curves, write_results

VERDICT_COLUMNS = (
    "verdict",
    *(
        f"{c}_{k}"
        for k in KINDS
        for c in (
            "verdict",
            "trials_to_test",
            "core_hours",
            "tightness",
            "tightness_low",
            "tightness_high",
        )
    ),
    *(f"verdict_{k}_falls_as_failures" for k in KINDS),
)


COLUMNS = (
    "variant",
    "model",
    "hold_cop",
    "dmax",
    "alpha",
    "K",
    "trials",
    "errors",
    "safe",
    "unsafe",
    "falls",
    "diverged",
    "fall_rate",
    "fall_ci_low",
    "fall_ci_high",
    "failure_rate",
    "failure_ci_low",
    "failure_ci_high",
    "failure_rate_falls_as_failures",
    "reduced_same_failure_rate",
    "reduced_fresh_failure_rate",
    "reduced_fresh_ci_low",
    "reduced_fresh_ci_high",
    "bias_hat",
    "bias_lower",
    "bias_analytic",
    "c",
    "delta_hat",
    "delta_upper",
    "delta_analytic",
    "sigma_hat",
    "sigma_upper",
    "sigma_analytic",
    "audit_states",
    "expectation_violated",
    "expectation_violated_confident",
    "filter_gap_negative",
    "bound_certified",
    "bound_plugin",
    "bound_plugin_point",
    "bound_analytic",
    "steps_recorded",
    "retimed_share",
    "steps_retimed",
    "residual_mean_retimed",
    "residual_sd_retimed",
    "residual_mean_fixed",
    "residual_sd_fixed",
    "residual_mean_retimed_measured",
    "residual_sd_retimed_measured",
    "residual_mean_fixed_measured",
    "residual_sd_fixed_measured",
    "core_seconds_per_trial",
    *VERDICT_COLUMNS,
)


def aggregate_cell(study: Study, out: Path, variant: str, dmax: float, alpha: float) -> dict | None:
    """One CSV row from the cell's trials on disk (None if it has none); writes results.json,
    curves.npz."""

    folder = cell_dir(out, variant, dmax, alpha)
    records = [r for _, r in sorted(read_trials(folder / "trials.jsonl").items())]
    if not any("error" not in r for r in records):
        return None
    cfg = study.trial_config(variant, dmax, alpha)
    agg = aggregate(records, cfg, study.seed, level=LEVEL, reduced_trials=study.reduced_trials)
    res, curves = agg["results"], agg["curves"]
    write_results(folder, res)
    write_curves(folder, curves)
    n = res["trials"]
    fall_lo, fall_hi = clopper_pearson(res["falls"], n, LEVEL)
    audit = res["audit"]
    model, hold_cop = VARIANTS[variant]
    row = {
        "variant": variant,
        "model": model,
        "hold_cop": hold_cop,
        "dmax": dmax,
        "alpha": alpha,
        "K": res["K"],
        "trials": n,
        "errors": res["errors"],
        "safe": res["safe"],
        "unsafe": res["unsafe"],
        "falls": res["falls"],
        "diverged": res["diverged"],
        "fall_rate": res["falls"] / n,
        "fall_ci_low": float(fall_lo),
        "fall_ci_high": float(fall_hi),
        "failure_rate": res["failure_rate"],
        "failure_ci_low": res["failure_ci"][0],
        "failure_ci_high": res["failure_ci"][1],
        "failure_rate_falls_as_failures": res["failure_rate_falls_as_failures"],
        "reduced_same_failure_rate": res["reduced_failure_rate"],
        "reduced_fresh_failure_rate": res.get("reduced_fresh_failure_rate", math.nan),
        "reduced_fresh_ci_low": res.get("reduced_fresh_ci", [math.nan] * 2)[0],
        "reduced_fresh_ci_high": res.get("reduced_fresh_ci", [math.nan] * 2)[1],
        "bias_hat": res["bias_hat"],
        "bias_lower": res.get("bias_lower", math.nan),
        "bias_analytic": 0.0,
        "c": res["c"],
        "delta_hat": res["delta_hat"],
        "delta_upper": res.get("delta_upper", math.nan),
        "delta_analytic": res["delta_analytic"],
        "sigma_hat": res["sigma_hat"],
        "sigma_upper": res.get("sigma_upper", math.nan),
        "sigma_analytic": res["sigma_analytic"],
        "audit_states": audit.get("states", 0),
        "expectation_violated": audit.get("frac_mean_violated_point", math.nan),
        "expectation_violated_confident": audit.get("frac_mean_violated", math.nan),
        "filter_gap_negative": res["filter_gap"]["frac_negative"],
        "bound_certified": res["bound_certified"],
        "bound_plugin": res["bound_plugin"],
        "bound_plugin_point": res["bound_plugin_point"],
        "bound_analytic": res["bound_analytic"],
        "steps_recorded": res["steps_recorded"],
        "core_seconds_per_trial": _cost_per_trial(folder),
    }
    timing = res["residual_by_timing"]
    row.update({"retimed_share": timing["share"], "steps_retimed": timing["retimed"]["n"]})
    for key in (
        "retimed",
        "fixed",
        "retimed_measured",
        "fixed_measured",
    ):  # measured: the step's own duration
        row[f"residual_mean_{key}"], row[f"residual_sd_{key}"] = (
            timing[key]["mean"],
            timing[key]["sd"],
        )
    row.update(verdict_columns(row, LEVEL))
    return row


def _cost_per_trial(folder: Path) -> float:
    """Measured core-seconds per trial (wall time x workers / trials) over the cell's local runs."""
    path = folder / "timing.jsonl"
    if not path.exists():
        return math.nan
    rows = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    rows = [r for r in rows if not r.get("cluster") and r["trials_run"] > 0]
    trials = sum(r["trials_run"] for r in rows)
    return sum(r["seconds"] * r["workers"] for r in rows) / trials if trials else math.nan


def aggregate_all(study: Study, out: Path) -> list[dict]:
    rows = []
    for variant, dmax, alpha in study.cells():
        row = aggregate_cell(study, out, variant, dmax, alpha)
        if row is None:
            print(
                f"[transfer] no trials yet: {variant}, dmax {dmax:g}, alpha {alpha:g}",
                file=sys.stderr,
            )
            continue
        rows.append(row)
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    write_text_atomic(Path(out) / "transfer.csv", text.getvalue())
    return rows


def read_csv(path) -> list[dict]:
    """The rows of ``transfer.csv`` with numbers and booleans parsed."""
    out = []
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            parsed = {}
            for k, v in row.items():
                if k in ("variant", "model", "certified_from") or k.startswith("verdict"):
                    parsed[k] = v
                elif v in ("True", "False"):
                    parsed[k] = v == "True"
                else:
                    parsed[k] = float(v) if v not in ("", "nan") else math.nan
            for k in (
                "K",
                "trials",
                "errors",
                "safe",
                "unsafe",
                "falls",
                "diverged",
                "audit_states",
                "steps_recorded",
                "steps_retimed",
            ):
                if k in parsed:
                    parsed[k] = int(parsed[k])
            out.append(parsed)
    return out
