"""The model's per-state error at the audited states, per cell (issue 17: what decides the audit and
the certified bound), from the folders `experiments.robust_timing` wrote.

    python -m experiments.state_error --study runs/study17_c --arm aware_centroidal \\
        --out results/timing_aware/state_error

For every cell folder with ``ARM/`` trials, the audited states of the stopped process
(testbed.study.certificate_inputs.audit_data) are split as testbed.stats.state_error does: the
pushes' noise about each state's mean, and the states' own errors ``E[h'|x] - h_hat`` (their mean
and between-state sd, with a 90% bootstrap interval). Beside them:

- how much of the states' errors the controller's own information predicts: the cross-validated
  R^2 of a ridge fit on F_k-measurable features (`FEATURES`; testbed.stats.state_error.
  cv_predictions, folds by trial);
- what the certificate needs (docs/certified-bound.md, section 5): the largest ``b*`` of its grid
  at which the trials' own any-audit floor (testbed.stats.floors.any_audit_floors: every state
  confirmed, every state audited) is below 0.5, and the share of states the per-state test may
  leave unconfirmed there for a bound below 0.5 even with every state audited
  (testbed.stats.state_error.share_limit);
- what the audit finds at that ``b*``: the share of audited states its per-state test
  (testbed.stats.certify.state_pass at its level, the best of its sigma grid) does not confirm,
  as audited and with every state's error set to the pooled mean (testbed.stats.state_error.
  common_error: the pushes' noise kept, the per-state spread removed), and the share of states
  whose own error is below ``-b*`` (normal errors with the ANOVA's mean and sd: an audit with
  unlimited pushes).

Writes ``state_error.csv`` (one row per cell), ``profile.csv`` (per cell and grid ``b*``),
``report.md`` (tables first) and ``state_error.png``.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from experiments.timing_aware_pilot import load_run
from experiments.timing_aware_study import sort_cells, study_cells, variant, write_tables
from testbed.runner.atomic import replacing, save_figure_atomic
from testbed.runner.cli import ArgumentParser, UsageError, cli_main
from testbed.sim.pushes import analytic_delta_sigma
from testbed.stats.certify import SIGMA_FACTORS, STATE_LEVEL
from testbed.stats.floors import any_audit_floors
from testbed.stats.state_error import (
    affordable,
    below_share,
    common_error,
    cv_predictions,
    flag_profile,
    needed_sd,
    r_squared,
    share_limit,
    variance_components,
)
from testbed.study.certificate_inputs import audit_data, stopped_gaps, stopped_paths
from testbed.study.scenario import SCENARIO

TARGET = 0.5  # a certificate below it is informative (issue 17)
FOLDS = 5  # cells with fewer than 3 x FOLDS audited states are skipped
FEATURES = (  # what the decision of state k (commit k - 1) knows
    "stance side (k mod 2)",
    "filter active",
    "footstep shift from nominal",
    "duration variable r",
    "residual of step k - 1",
    "residual of step k - 2",
    "placement error of the last step (x, y)",
    "h_k",
    "model margin h_hat - alpha h_k",
)


def features(record: dict, k: int, alpha: float, h_k: float, h_hat: float) -> list[float]:
    """`FEATURES` of state ``k`` of ``record`` (a missing past value counts as 0)."""
    j = k - 1
    res = np.nan_to_num(np.asarray(record["residual"], dtype=float))
    pe = np.nan_to_num(np.asarray(record["timed_placement_error"], dtype=float))
    shift = np.subtract(record["timed_u_cmd"][j], record["timed_u_nom"][j])
    return [
        float(k % 2),
        float(bool(record["timed_active"][j])),
        float(np.linalg.norm(np.nan_to_num(shift))),
        float(record["timed_r"][j]),
        float(res[k - 1]) if k >= 1 else 0.0,
        float(res[k - 2]) if k >= 2 else 0.0,
        *(pe[j - 1] if j >= 1 else (0.0, 0.0)),
        h_k,
        h_hat - alpha * h_k,
    ]


def cv_r2(x: np.ndarray, y: np.ndarray, groups: np.ndarray) -> float:
    """Cross-validated R^2 of ``y`` from ``x`` (testbed.stats.state_error.cv_predictions: ridge,
    folds by ``groups``)."""
    return r_squared(y, cv_predictions(x, y, groups))


def budget(records: list[dict], cfg: dict):
    """The certificate's ``b*`` grid for a run's trials, their any-audit floor at each, the index
    of the largest ``b*`` whose floor is below `TARGET` (None if none) and the analytic delta and
    sigma (testbed.sim.pushes.analytic_delta_sigma)."""
    an = analytic_delta_sigma(cfg["dmax"], SCENARIO.hlip.lam, SCENARIO.hlip.t_ssp)
    biases, floors = any_audit_floors(
        stopped_paths(records), stopped_gaps(records), alpha=cfg["alpha"], K=cfg["steps"],
        delta_ref=an.delta, sigma_ref=an.sigma,
    )  # fmt: skip
    return biases, floors, affordable(floors, TARGET), an


def unconfirmed(samples, h_hat, biases, sigma_ref: float) -> np.ndarray:
    """(B,) share of states the per-state test leaves unconfirmed at each ``b*`` (at the best
    sigma of the certificate's grid about ``sigma_ref``)."""
    return flag_profile(samples, h_hat, biases, sigma_ref * SIGMA_FACTORS, STATE_LEVEL)


def cell(folder: Path, arm: str) -> tuple[dict, list[dict]]:
    """One cell's row and its ``b*`` profile rows."""
    cfg, recs, _ = load_run(folder / arm)
    ok = [r for r in recs if "error" not in r]
    aud = audit_data(ok, cfg.get("audit_states", 0))
    if aud is None or aud.walked.sum() < 3 * FOLDS:
        raise UsageError(f"{folder / arm}: fewer than {3 * FOLDS} audited states walked on")
    walk = aud.walked
    comp = variance_components(aud.samples[walk], aud.h_hat[walk])
    x = np.array(
        [
            features(ok[i], int(k), cfg["alpha"], h, p)
            for i, k, h, p in zip(aud.trial, aud.k, aud.h_now, aud.h_hat)
        ]
    )
    err = aud.samples.mean(axis=1) - aud.h_hat
    biases, floors, i, an = budget(ok, cfg)
    as_is = unconfirmed(aud.samples, aud.h_hat, biases, an.sigma)
    same = aud.samples.copy()  # the walked states at their pooled mean error, the fallen kept
    same[walk] = common_error(aud.samples[walk], aud.h_hat[walk])
    common = unconfirmed(same, aud.h_hat, biases, an.sigma)
    below = np.array([below_share(comp.mean, comp.between_sd, b) for b in biases])
    at = (lambda v: float(v[i])) if i is not None else (lambda v: float("nan"))
    row = {
        "variant": variant(cfg),
        "dmax": cfg["dmax"],
        "alpha": cfg["alpha"],
        "trials": len(ok),
        "states": len(aud.h_hat),
        "states_fall": int((~walk).sum()),  # a re-simulation fell before the next state
        "pushes": comp.pushes,
        "analytic_sigma_mm": 1e3 * an.sigma,
        "error_mean_mm": 1e3 * comp.mean,  # walked states
        "error_sd_means_mm": 1e3 * comp.sd_means,
        "within_sd_mm": 1e3 * comp.within_sd,
        "between_sd_mm": 1e3 * comp.between_sd,
        "between_low_mm": 1e3 * comp.between_ci[0],
        "between_high_mm": 1e3 * comp.between_ci[1],
        "features_cv_r2": cv_r2(x[walk], err[walk], aud.trial[walk]),
        "any_audit_floor": float(floors.min()),
        "afford_bias_mm": 1e3 * at(biases),  # the largest b* with the floor below TARGET
        "afford_floor": at(floors),
        "share_limit": share_limit(at(floors), cfg["steps"], STATE_LEVEL, TARGET)
        if i is not None
        else float("nan"),
        "unconfirmed": at(as_is),  # as audited, at that b*
        "unconfirmed_common": at(common),  # every state at the pooled mean error
        "below_normal": at(below),  # the states' own errors below -b* (normal)
    }
    row["needed_sd_mm"] = (  # the between-state sd at which the own errors would fit
        1e3 * needed_sd(comp.mean, at(biases), row["share_limit"]) if i is not None else np.nan
    )
    prof = [
        {
            "variant": row["variant"],
            "dmax": cfg["dmax"],
            "alpha": cfg["alpha"],
            "bias_mm": 1e3 * float(b),
            "any_audit_floor": float(f),
            "unconfirmed": float(u),
            "unconfirmed_common": float(c),
            "below_normal": float(n),
        }
        for b, f, u, c, n in zip(biases, floors, as_is, common, below)
    ]
    return row, prof


def pct(v) -> str:
    """A share as a percentage, two significant digits; '-' for NaN."""
    return "-" if not np.isfinite(v) else f"{100 * v:.2g}%"


def table(rows: list[dict]) -> str:
    """The cells' table and its counts, from `cell`'s rows or their CSV
    (`experiments.transfer_verdicts.read_rows`); also docs/results.md's."""
    lines = [
        "Errors `E[h'|x] - h_hat` in mm, over the audited states whose re-simulations all walked on"
        " to the next state (`fell`: those where one fell first, stopped at `h_k`). Between-state"
        " sd: the one-way ANOVA's estimate of the states' own errors, with its 90% bootstrap"
        " interval (testbed.stats.state_error); within: the pushes' sd about each state's mean."
        " CV R^2: how much of the states' errors a ridge fit on the controller's own information"
        " predicts out of fold. `b*` afforded: the largest `b*` of the certificate's grid at which"
        " the trials' any-audit floor (every state audited and confirmed) is below"
        f" {TARGET:g}, with that floor; allowed: the share of states left unconfirmed that a"
        f" certificate below {TARGET:g} allows there, every state audited. Unconfirmed at that"
        " `b*`: the audit's per-state test (16 pushes per state) as audited / with every walked"
        " state's error set to their pooled mean (the fallen as audited) / the states' own errors"
        " below `-b*` (normal, the ANOVA's mean and sd: unlimited pushes). sd needed: the"
        " between-state sd at which the own errors (normal, the same mean) would fall below `-b*`"
        " no more often than allowed.",
        "",
        "| variant | dmax / alpha | states (fell) | error mean | between-state sd [90%] |"
        " within sd | analytic sigma | CV R^2 | b* afforded (floor) | allowed |"
        " unconfirmed: as audited / common error / own error | sd needed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        afford = (
            f"{r['afford_bias_mm']:.1f} ({r['afford_floor']:.2f})"
            if np.isfinite(r["afford_bias_mm"])
            else f"none (floor {r['any_audit_floor']:.2f})"
        )
        need = f"{r['needed_sd_mm']:.1f}" if np.isfinite(r["needed_sd_mm"]) else "-"
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} / {r['alpha']:g} | {r['states']:.0f}"
            f" ({r['states_fall']:.0f}) | {r['error_mean_mm']:+.1f} | {r['between_sd_mm']:.1f}"
            f" [{r['between_low_mm']:.1f}, {r['between_high_mm']:.1f}] |"
            f" {r['within_sd_mm']:.1f} | {r['analytic_sigma_mm']:.1f} |"
            f" {r['features_cv_r2']:+.2f} | {afford} | {pct(r['share_limit'])} |"
            f" {pct(r['unconfirmed'])} / {pct(r['unconfirmed_common'])} /"
            f" {pct(r['below_normal'])} | {need} |"
        )
    some = [r for r in rows if np.isfinite(r["afford_bias_mm"])]
    lines += ["", f"Features: {'; '.join(FEATURES)}.", ""]
    if some:
        over_common = sum(r["unconfirmed_common"] > r["share_limit"] for r in some)
        over_own = sum(r["below_normal"] > r["share_limit"] for r in some)
        lines.append(
            f"A `b*` is afforded in {len(some)} of {len(rows)} cells"
            f" ({min(r['afford_bias_mm'] for r in some):.1f}-"
            f"{max(r['afford_bias_mm'] for r in some):.1f} mm). There the certificate allows"
            f" {pct(min(r['share_limit'] for r in some))}-"
            f"{pct(max(r['share_limit'] for r in some))} of states unconfirmed; the audit leaves"
            f" {pct(min(r['unconfirmed'] for r in some))}-"
            f"{pct(max(r['unconfirmed'] for r in some))} (more than allowed in"
            f" {sum(r['unconfirmed'] > r['share_limit'] for r in some)}); with every walked state"
            f" at their pooled mean error, more than allowed in {over_common}; and the states' own"
            f" errors (normal) put more than allowed below `-b*` in {over_own}: their"
            f" between-state sd would have to be {min(r['needed_sd_mm'] for r in some):.1f}-"
            f"{max(r['needed_sd_mm'] for r in some):.1f} mm, and it is"
            f" {min(r['between_sd_mm'] for r in some):.1f}-"
            f"{max(r['between_sd_mm'] for r in some):.1f} mm (each cell's ratio, actual over"
            f" needed: {min(r['between_sd_mm'] / r['needed_sd_mm'] for r in some):.1f}-"
            f"{max(r['between_sd_mm'] / r['needed_sd_mm'] for r in some):.1f})."
        )
    return "\n".join(lines)


def report(rows: list[dict], arm: str) -> str:
    return f"# The model's per-state error at the audited states (`{arm}`)\n\n" + table(rows)


def figure(out: Path, rows: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415 (a CLI's bad input exits before matplotlib loads)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, axes = plt.subplots(1, 2, figsize=(15, 5.5))
    labels = [f"{r['variant']} {r['dmax']:g}/{r['alpha']:g}" for r in rows]
    x = np.arange(len(rows))
    ax = axes[0]
    lo = [r["between_sd_mm"] - r["between_low_mm"] for r in rows]
    hi = [r["between_high_mm"] - r["between_sd_mm"] for r in rows]
    ax.bar(x - 0.2, [r["between_sd_mm"] for r in rows], 0.4, yerr=[lo, hi], label="between states")
    ax.bar(x + 0.2, [r["within_sd_mm"] for r in rows], 0.4, label="within a state (pushes)")
    ax.plot(x, [r["analytic_sigma_mm"] for r in rows], "k_", ms=10, label="analytic sigma")
    ax.plot(x, [r["afford_bias_mm"] for r in rows], "rv", ms=6, label="b* afforded")
    ax.set_xticks(x, labels, fontsize=7, rotation=60, ha="right")
    ax.set_ylabel("mm")
    ax.set_title("the model's per-state error against the pushes' noise", fontsize=9)
    ax.legend(fontsize=7)
    ax = axes[1]
    floor = 1e-4  # where a share of 0 is drawn
    parts = (
        ("unconfirmed", "as audited"),
        ("unconfirmed_common", "every state at the mean error"),
        ("below_normal", "own error below -b* (normal)"),
    )
    for j, (key, name) in enumerate(parts):
        vals = [max(r[key], floor) if np.isfinite(r[key]) else np.nan for r in rows]
        ax.bar(x + (j - 1) * 0.27, vals, 0.27, label=name)
    allowed = [
        max(r["share_limit"], floor) if np.isfinite(r["afford_bias_mm"]) else np.nan for r in rows
    ]
    ax.plot(x, allowed, "k_", ms=14, mew=2, label="allowed for a bound < 0.5")
    ax.set_yscale("log")
    ax.set_ylim(floor, 10.0)
    ax.set_xticks(x, labels, fontsize=7, rotation=60, ha="right")
    ax.set_ylabel("share of states left unconfirmed at the b* afforded (0: no bar)")
    ax.set_title(
        "what the audit finds against what a certificate allows (no marks: no b* afforded)",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="upper center", ncol=4)
    fig.tight_layout()
    path = out / "state_error.png"
    save_figure_atomic(fig, path, dpi=110)
    return path


def main(argv=None) -> int:
    p = ArgumentParser(prog="python -m experiments.state_error", description=__doc__.split("\n")[0])
    p.add_argument("--study", nargs="+", required=True, help="folders robust_timing wrote into")
    p.add_argument("--arm", default="aware_centroidal", help="the arm whose audit is read")
    p.add_argument("--out", default="results/timing_aware/state_error", help="output folder")
    args = p.parse_args(argv)
    folders = [f for f in study_cells(args.study, args.arm)]
    if not folders:
        raise UsageError(f"--study: no cell folder holds {args.arm}/ trials")
    rows, prof = [], []
    for f in folders:
        try:
            row, pr = cell(f, args.arm)
        except UsageError as exc:  # a cell still running, or without an audit: say so, go on
            print(f"skipped: {exc}", file=sys.stderr)
            continue
        rows.append(row)
        prof += pr
    if not rows:
        raise UsageError(f"--study: no cell of {args.arm} has an audit")
    rows = sort_cells(rows)
    text = report(rows, args.arm)
    out = Path(args.out)
    write_tables(out, "state_error.csv", rows, text)
    with replacing(out / "profile.csv") as tmp, open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, list(prof[0]))
        w.writeheader()
        w.writerows(prof)
    figure(out, rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
