"""What the whole robot state predicts of the model's per-state error (issue 17), from a run of a
timing-aware arm whose audit recorded the audited states (testbed.study.commit_audit.
audited_state; runs made after it did, with several audited states per trial).

    python -m testbed.run --model light --dmax 0.2 --alpha 0.999 <aware_centroidal's options> \\
        --audit-states 12 --trials 100 --seed 1701 --out runs/feat_light_d0.2_a0.999
    python -m experiments.state_features runs/feat_light_d0.2_a0.999 \\
        --out results/timing_aware/state_features

For each run folder: the audited states whose re-simulations all walked on, their errors
``E[h'|x] - h_hat`` split as testbed.stats.state_error does (the pushes' noise and the states'
own errors), and three regressions of the errors, each with out-of-fold predictions (ridge,
folds by trial, the penalty chosen by an inner cross-validation; testbed.stats.state_error.
cv_predictions):

- ``summary``: the per-step record's features (experiments.state_error.FEATURES, as there);
- ``state``: the whole state (testbed.study.state_features.NAMES: the sample, the pelvis, every
  joint's angle and rate, the swing foot, the disk's normal);
- ``state x normal``: those and the state's features times each component of the normal.

Per regression: the cross-validated R^2 and the share of the between-state variance it removes
(`explained_share`; also from the first half of the trials alone), the between-state sd left;
and at the ``b*`` the run's trials afford (experiments.state_error.budget) the share of states
the certificate's per-state test leaves unconfirmed with each state's out-of-fold prediction
taken off (as a calibrated model correction would) and the share whose own error is then below
``-b*`` (normal), beside what a bound below 0.5 allows and the between-state sd that would need
(testbed.stats.state_error.share_limit, needed_sd). Writes ``state_features.csv`` (one row per
run and regression), ``report.md`` and ``state_features.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from experiments.state_error import TARGET, budget, features, pct, unconfirmed
from experiments.timing_aware_pilot import load_run
from experiments.timing_aware_study import variant, write_tables
from testbed.runner.atomic import save_figure_atomic
from testbed.runner.cli import ArgumentParser, UsageError, cli_main
from testbed.stats.certify import STATE_LEVEL
from testbed.stats.state_error import (
    below_share,
    cv_predictions,
    explained_share,
    intra_class_correlation,
    needed_sd,
    r_squared,
    share_limit,
    variance_components,
)
from testbed.study.certificate_inputs import audit_data
from testbed.study.scenario import obstacle_for
from testbed.study.state_features import StateFeatures, design

MIN_STATES = 50


def columns(folder: Path):
    """The run's audited states that walked on and have a recorded state: (config, the trial
    records, their `VarianceComponents`, the trial of each state (M,), {regression: (M, F)
    columns}, samples (M, N), h_hat (M,))."""
    from testbed.study.scenario import physics_model  # noqa: PLC0415 (mujoco after the checks)

    cfg, recs, _ = load_run(folder)
    ok = [r for r in recs if "error" not in r]
    aud = audit_data(ok, cfg.get("audit_states", 0))
    if aud is None or not cfg.get("timing_aware"):
        raise UsageError(f"{folder}: not a timing-aware run with an audit")
    entries = {(i, a["k"]): a for i, r in enumerate(ok) for a in r.get("audit", [])}
    keep = [
        m
        for m in range(len(aud.h_hat))
        if aud.walked[m] and "state" in entries[(int(aud.trial[m]), int(aud.k[m]))]
    ]
    if len(keep) < MIN_STATES:
        raise UsageError(
            f"{folder}: {len(keep)} audited states with a recorded state (need {MIN_STATES}; "
            "runs made before the audit recorded them have none)"
        )
    whole = StateFeatures(physics_model(cfg["model"]))
    center = obstacle_for(cfg["model"]).center
    summary, state = [], []
    for m in keep:
        i, k = int(aud.trial[m]), int(aud.k[m])
        r = ok[i]
        summary.append(features(r, k, cfg["alpha"], aud.h_now[m], aud.h_hat[m]))
        state.append(whole(entries[(i, k)]["state"], center, r["x_pred"][k][:2], aud.h_now[m]))
    samples, h_hat = aud.samples[keep], aud.h_hat[keep]
    comp = variance_components(samples, h_hat, resamples=0)  # its interval is not reported
    state = np.array(state)
    regs = {"summary": np.array(summary), "state": state, "state x normal": design(state)}
    return cfg, ok, comp, aud.trial[keep], regs, samples, h_hat


def run_rows(folder: Path) -> list[dict]:
    cfg, ok, comp, trial, regs, samples, h_hat = columns(folder)
    err = samples.mean(axis=1) - h_hat
    noise_var, between_var = comp.within_sd**2 / comp.pushes, comp.between_sd**2
    biases, floors, i, an = budget(ok, cfg)
    b = float(biases[i]) if i is not None else float("nan")

    def shares(corrected, left_sd):  # at the b* afforded: the audit's test, the own errors
        if i is None:
            return float("nan"), float("nan")
        u = unconfirmed(corrected, h_hat, biases[i : i + 1], an.sigma)[0]
        return float(u), below_share(comp.mean, left_sd, b)

    base = {
        "run": folder.name,
        "variant": variant(cfg),
        "dmax": cfg["dmax"],
        "alpha": cfg["alpha"],
        "states": comp.states,
        "trials": len(np.unique(trial)),
        "error_mean_mm": 1e3 * comp.mean,
        "between_sd_mm": 1e3 * comp.between_sd,
        "noise_sd_mm": 1e3 * np.sqrt(noise_var),
        "afford_bias_mm": 1e3 * b,  # experiments.state_error.budget, on this run's trials
        "share_limit": share_limit(float(floors[i]), cfg["steps"], STATE_LEVEL, TARGET)
        if i is not None
        else float("nan"),  # what a bound below TARGET allows unconfirmed there
    }
    base["trial_icc"] = intra_class_correlation(err, trial)  # errors shared within a trial
    base["needed_sd_mm"] = (  # the between-state sd at which the own errors would fit
        1e3 * needed_sd(comp.mean, b, base["share_limit"]) if i is not None else float("nan")
    )
    u, below = shares(samples, comp.between_sd)
    rows = [
        {
            **base,
            "regression": "none",
            "columns": 0,
            "cv_r2": 0.0,
            "explained_share": 0.0,
            "explained_half": 0.0,
            "between_left_mm": 1e3 * comp.between_sd,
            "unconfirmed": u,
            "below_normal": below,
        }
    ]
    for name, x in regs.items():
        pred = cv_predictions(x, err, trial)
        r2 = r_squared(err, pred)
        ex = explained_share(err, pred, noise_var, between_var)
        half = trial < np.median(np.unique(trial))  # the learning curve's middle point
        c_half = variance_components(samples[half], h_hat[half], resamples=0)
        ex_half = explained_share(
            err[half],
            cv_predictions(x[half], err[half], trial[half]),
            c_half.within_sd**2 / c_half.pushes,
            c_half.between_sd**2,
        )
        corrected = samples - (pred - pred.mean())[:, None]  # the mean error kept
        left = np.sqrt(max(0.0, (1.0 - ex) * between_var))
        u, below = shares(corrected, left)
        rows.append(
            {
                **base,
                "regression": name,
                "columns": x.shape[1],
                "cv_r2": float(r2),
                "explained_share": ex,
                "explained_half": ex_half,  # the same from half the trials
                "between_left_mm": 1e3 * left,
                "unconfirmed": u,
                "below_normal": below,
            }
        )
    return rows


def table(rows: list[dict]) -> str:
    """The runs' table (`run_rows`' rows or their CSV)."""
    lines = [
        "Errors `E[h'|x] - h_hat` of the audited states that walked on, in mm. Between-state sd:"
        " the states' own errors (one-way ANOVA); ICC: the share of the errors' variance the"
        " states of one trial share (near 0: they err independently, as the allowed share takes"
        " them to); noise: the pushes' part of each state's mean"
        " (within sd / sqrt(N)). Per regression (ridge, out of fold, folds by trial): the"
        " cross-validated R^2 of the errors, the share of the between-state variance it removes"
        " (and the same from the first half of the trials alone: whether more data would help)"
        " and the between-state sd left. At the `b*` the run's trials afford (the largest with"
        " an any-audit floor below 0.5, experiments.state_error), with each state's out-of-fold"
        " prediction taken off (as a calibrated correction of the model would): the share of"
        " states the audit's per-state test leaves unconfirmed, and of states whose own error"
        " is below `-b*` (normal, with the sd left); allowed: what a bound below 0.5 allows"
        " there, every state audited; sd needed: the between-state sd at which the own errors"
        " would fall below `-b*` no more often than that (experiments.state_error).",
        "",
        "| run | variant | dmax / alpha | states (trials) | error mean | between sd (ICC) | noise |"
        " b* afforded (allowed) | regression (columns) | CV R^2 | between explained |"
        " (half the trials) | between left (needed) | unconfirmed: audit / own error |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['run']} | {r['variant']} | {r['dmax']:g} / {r['alpha']:g} |"
            f" {r['states']:.0f} ({r['trials']:.0f}) | {r['error_mean_mm']:+.1f} |"
            f" {r['between_sd_mm']:.1f} ({r['trial_icc']:+.2f}) | {r['noise_sd_mm']:.1f} |"
            f" {r['afford_bias_mm']:.1f}"
            f" ({pct(r['share_limit'])}) |"
            f" {r['regression']} ({r['columns']:.0f}) | {r['cv_r2']:+.2f} |"
            f" {r['explained_share']:.0%} ({r['explained_half']:.0%}) |"
            f" {r['between_left_mm']:.1f} ({r['needed_sd_mm']:.1f}) |"
            f" {pct(r['unconfirmed'])} / {pct(r['below_normal'])} |"
        )
    return "\n".join(lines)


def figure(out: Path, rows: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415 (a CLI's bad input exits before matplotlib loads)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    runs = list(dict.fromkeys(r["run"] for r in rows))
    regs = list(dict.fromkeys(r["regression"] for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    x = np.arange(len(runs))
    width = 0.8 / len(regs)
    for j, reg in enumerate(regs):
        got = [next(r for r in rows if r["run"] == run and r["regression"] == reg) for run in runs]
        off = (j - (len(regs) - 1) / 2) * width
        axes[0].bar(x + off, [r["between_left_mm"] for r in got], width, label=reg)
        axes[0].set_ylim(0, 1.3 * max(r["between_sd_mm"] for r in rows))
        axes[1].bar(x + off, [max(r["unconfirmed"], 1e-4) for r in got], width, label=reg)
    need = [next(r for r in rows if r["run"] == run)["needed_sd_mm"] for run in runs]
    axes[0].plot(x, need, "k_", ms=40, mew=2, label="needed for a bound < 0.5")
    limit = [next(r for r in rows if r["run"] == run)["share_limit"] for run in runs]
    axes[1].plot(x, limit, "k_", ms=40, mew=2, label="allowed for a bound < 0.5")
    axes[1].set_yscale("log")
    axes[1].set_ylim(1e-4, 10.0)
    for ax, title in zip(
        axes,
        (
            "between-state sd of the model's error left, mm",
            "states the audit leaves unconfirmed at the b* afforded",
        ),
    ):
        ax.set_xticks(x, runs, fontsize=7, rotation=20, ha="right")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7, loc="upper center", ncol=3)
    fig.suptitle("the model's per-state error after out-of-fold regressions on the state")
    fig.tight_layout()
    path = out / "state_features.png"
    save_figure_atomic(fig, path, dpi=110)
    return path


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.state_features", description=__doc__.split("\n")[0]
    )
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="run folders of a timing-aware arm")
    p.add_argument("--out", default="results/timing_aware/state_features", help="output folder")
    args = p.parse_args(argv)
    for run in map(Path, args.runs):
        if not (run / "trials.jsonl").is_file():
            raise UsageError(f"RUN_DIR: {run} is not a finished run folder (no trials.jsonl)")
    rows = [row for run in map(Path, args.runs) for row in run_rows(run)]
    text = "# What the whole robot state predicts of the model's per-state error\n\n" + table(rows)
    out = Path(args.out)
    write_tables(out, "state_features.csv", rows, text)
    figure(out, rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
