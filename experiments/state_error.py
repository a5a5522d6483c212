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
- the certificate's per-state test (testbed.stats.certify.state_pass at its level, the best of
  its sigma grid) over ``b*`` from 0 to 80 mm: the share of states it does not confirm, as the
  samples are and with every state's error set to the pooled mean (testbed.stats.state_error.
  common_error); the smallest ``b*`` at which that share is at most 2%; and there, the trials'
  median deficit sum under each deficit rule (testbed.stats.deficits, at the analytic delta)
  against the budget ``alpha^K h_0``.

Writes ``state_error.csv`` (one row per cell), ``profile.csv`` (per cell and ``b*``),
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
from testbed.stats.deficits import credit_terms, deficit_sums
from testbed.stats.state_error import (
    common_error,
    cv_predictions,
    flag_profile,
    smallest_bias,
    variance_components,
)
from testbed.study.certificate_inputs import audit_data, stopped_gaps, stopped_paths
from testbed.study.scenario import SCENARIO

BIASES_MM = np.arange(0.0, 81.0, 2.0)  # b* grid, mm
FLAG_TARGET = 0.02  # share of audited states left unconfirmed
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
    pred = cv_predictions(x, y, groups)
    return float(1.0 - np.sum((y - pred) ** 2) / np.sum((y - y.mean()) ** 2))


def cell(folder: Path, arm: str) -> tuple[dict, list[dict]]:
    """One cell's row and its ``b*`` profile rows."""
    cfg, recs, _ = load_run(folder / arm)
    ok = [r for r in recs if "error" not in r]
    alpha, K, dmax = cfg["alpha"], cfg["steps"], cfg["dmax"]
    aud = audit_data(ok, cfg.get("audit_states", 0))
    if aud is None or len(aud.h_hat) < 3 * FOLDS:
        raise UsageError(f"{folder / arm}: fewer than {3 * FOLDS} audited states")
    an = analytic_delta_sigma(dmax, SCENARIO.hlip.lam, SCENARIO.hlip.t_ssp)
    walk = aud.walked
    if walk.sum() < 3 * FOLDS:
        raise UsageError(f"{folder / arm}: fewer than {3 * FOLDS} audited states walked on")
    comp = variance_components(aud.samples[walk], aud.h_hat[walk])
    x = np.array(
        [
            features(ok[i], int(k), alpha, h, p)
            for i, k, h, p in zip(aud.trial, aud.k, aud.h_now, aud.h_hat)
        ]
    )
    err = aud.samples.mean(axis=1) - aud.h_hat
    biases, sigmas = 1e-3 * BIASES_MM, an.sigma * SIGMA_FACTORS
    as_is = flag_profile(aud.samples, aud.h_hat, biases, sigmas, STATE_LEVEL)
    same = common_error(aud.samples, aud.h_hat)
    common = flag_profile(same, aud.h_hat, biases, sigmas, STATE_LEVEL)
    paths, gaps = stopped_paths(ok), stopped_gaps(ok)
    budget = alpha**K * max(float(paths[0][0]), 0.0)
    floor_med = np.median(deficit_sums(gaps, alpha, K, biases), axis=1)
    credit_med = np.median(credit_terms(paths, gaps, alpha, K, [an.delta], biases)[0][0], axis=1)
    deficit = np.minimum(floor_med, credit_med)  # the better rule's median trial

    def at(shares):
        b = smallest_bias(biases, shares, FLAG_TARGET)
        hit = np.flatnonzero(biases == b)
        return 1e3 * b, float(deficit[hit[0]]) if hit.size else float("inf")

    b_need, d_need = at(as_is)
    b_common, d_common = at(common)
    row = {
        "variant": variant(cfg),
        "dmax": dmax,
        "alpha": alpha,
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
        "b_needed_mm": b_need,  # stopped process, as the certificate tests it
        "deficit_median_m": d_need,
        "b_needed_common_mm": b_common,
        "deficit_median_common_m": d_common,
        "budget_m": budget,
    }
    prof = [
        {
            "variant": row["variant"],
            "dmax": dmax,
            "alpha": alpha,
            "bias_mm": float(b),
            "unconfirmed_share": float(s),
            "unconfirmed_share_common": float(c),
            "floor_deficit_median_m": float(f),
            "credit_deficit_median_m": float(d),
        }
        for b, s, c, f, d in zip(BIASES_MM, as_is, common, floor_med, credit_med)
    ]
    return row, prof


def table(rows: list[dict]) -> str:
    """The cells' table and the budget counts, from `cell`'s rows or their CSV
    (`experiments.transfer_verdicts.read_rows`); also docs/results.md's."""

    def mm(v):
        return "none <= 80" if not np.isfinite(v) else f"{v:.0f}"

    lines = [
        "Errors `E[h'|x] - h_hat` in mm, over the audited states whose re-simulations all walked on"
        " to the next state (`fell`: those where one fell first, stopped at `h_k`). Between-state"
        " sd: the one-way ANOVA's estimate of the states' own errors, with its 90% bootstrap"
        " interval (testbed.stats.state_error); within: the pushes' sd about each state's mean."
        " CV R^2: how much of the states' errors a least-squares fit on the controller's own"
        " information predicts out of fold. `b*` needed: the smallest `b*` at which at most"
        f" {FLAG_TARGET:.0%} of all audited states (the stopped process, as the certificate tests"
        " them) are left unconfirmed by its per-state test; `common`: the same with every state's"
        " error set to the pooled mean. Deficit: the median trial's deficit sum at that `b*` (the"
        " better of the two deficit rules), against the budget `alpha^K h_0`.",
        "",
        "| variant | dmax / alpha | states (fell) | error mean | between-state sd [90%] |"
        " within sd | analytic sigma | CV R^2 | b* needed: as is / common |"
        " deficit: as is / common | budget |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} / {r['alpha']:g} | {r['states']:.0f}"
            f" ({r['states_fall']:.0f}) | {r['error_mean_mm']:+.1f} | {r['between_sd_mm']:.1f}"
            f" [{r['between_low_mm']:.1f}, {r['between_high_mm']:.1f}] |"
            f" {r['within_sd_mm']:.1f} | {r['analytic_sigma_mm']:.1f} |"
            f" {r['features_cv_r2']:+.2f} | {mm(r['b_needed_mm'])} / {mm(r['b_needed_common_mm'])}"
            f" | {r['deficit_median_m']:.2f} / {r['deficit_median_common_m']:.2f} m |"
            f" {r['budget_m']:.2f} m |"
        )
    over = sum(r["deficit_median_m"] > r["budget_m"] for r in rows)
    over_common = sum(r["deficit_median_common_m"] > r["budget_m"] for r in rows)
    lines += [
        "",
        f"Features: {'; '.join(FEATURES)}.",
        "",
        f"The median trial's deficit sum at the `b*` needed is above the budget in {over} of"
        f" {len(rows)} cells as audited, and in {over_common} with every state's error set to the"
        " pooled mean.",
    ]
    return "\n".join(lines)


def report(rows: list[dict], arm: str) -> str:
    return f"# The model's per-state error at the audited states (`{arm}`)\n\n" + table(rows)


def figure(out: Path, rows: list[dict], prof: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415 (a CLI's bad input exits before matplotlib loads)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig = plt.figure(figsize=(15, 7))
    grid = fig.add_gridspec(2, 3)
    labels = [f"{r['variant']} {r['dmax']:g}/{r['alpha']:g}" for r in rows]
    x = np.arange(len(rows))
    ax = fig.add_subplot(grid[:, 0])
    lo = [r["between_sd_mm"] - r["between_low_mm"] for r in rows]
    hi = [r["between_high_mm"] - r["between_sd_mm"] for r in rows]
    ax.bar(x - 0.2, [r["between_sd_mm"] for r in rows], 0.4, yerr=[lo, hi], label="between states")
    ax.bar(x + 0.2, [r["within_sd_mm"] for r in rows], 0.4, label="within a state (pushes)")
    ax.plot(x, [r["analytic_sigma_mm"] for r in rows], "k_", ms=10, label="analytic sigma")
    ax.set_xticks(x, labels, fontsize=7, rotation=60, ha="right")
    ax.set_ylabel("sd of h', mm")
    ax.set_title("the model's per-state error against the pushes' noise", fontsize=9)
    ax.legend(fontsize=7)
    names = list(dict.fromkeys(r["variant"] for r in rows))
    for n, name in enumerate(names[:4]):
        ax = fig.add_subplot(grid[n // 2, 1 + n % 2])
        for r in (r for r in rows if r["variant"] == name):
            key = (r["variant"], r["dmax"], r["alpha"])
            p = [q for q in prof if (q["variant"], q["dmax"], q["alpha"]) == key]
            b = [q["bias_mm"] for q in p]
            lab = f"{r['dmax']:g}/{r['alpha']:g}"
            (line,) = ax.plot(b, [q["unconfirmed_share"] for q in p], lw=1.2, label=lab)
            c = line.get_color()
            ax.plot(b, [q["unconfirmed_share_common"] for q in p], lw=1, ls=":", color=c)
        ax.axhline(FLAG_TARGET, color="k", lw=0.8, ls="--")
        ax.set_yscale("log")
        ax.set_ylim(3e-3, 1.0)
        ax.set_xlabel("b*, mm", fontsize=8)
        ax.set_ylabel("audited states not confirmed", fontsize=8)
        ax.set_title(f"{name}: solid as audited, dotted every state's error the mean", fontsize=8)
        ax.legend(fontsize=7)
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
    figure(out, rows, prof)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
