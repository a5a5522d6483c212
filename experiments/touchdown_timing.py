"""When the foot lands against when the last decision planned it, and the touchdown-time model
(issue 17: the bias after the last decision), re-walking stored timing-aware trials.

    python -m experiments.touchdown_timing \\
        --cells runs/study17/nominal/nominal/dmax_0.2_alpha_0.99 ... \\
        [--arm aware_landing] [--trials 30] [--first 0] [--decays 0,4 [--decays-above 8,25]] \\
        --out results/timing_aware/touchdown_timing

For each cell folder's ``--arm`` trials (``--trials`` of them from trial ``--first``), the walk is
re-run from the stored configuration and seed. Per step that ends in an impact, and whose last
decision came with no push acting or pending: the residual after the last decision,
``h_{k+1} - E[h_{k+1} | F_t]``, three times: with the decision's own remaining time ``r`` and its
predicted landing (the record's residual: checked equal to it, 1e-9 m); with the touchdown-time
model's time and the landing then (`controllers.timing.touchdown`, ``DECAY``: what the arm
``aware_ontime`` takes); and with the time from that decision to the impact that actually came
and the landing then (hindsight). Grouped by the step's measured length: shorter than 0.22 s (the
rescue timing's steps), of nominal length (within 0.3-0.345 s), and all. Writes
``touchdown.csv``, ``report.md`` (the table first) and ``touchdown.png``. With ``--decays`` (the
error's decay rates below the reference, 1/s) and ``--decays-above`` (above it; default the
model's), the model's touchdown time for each pair against the actual one instead
(``calibration.csv`` and ``calibration.md``): how ``DECAY`` and ``DECAY_ABOVE`` were chosen, on
trials the report does not use.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from controllers.timing.expectation import h_hat
from controllers.timing.touchdown import DECAY_ABOVE
from experiments.rewalk import load_cell, rewalk
from experiments.timing_aware_study import sort_cells, variant, write_tables
from testbed.runner.atomic import save_figure_atomic
from testbed.runner.cli import ArgumentParser, UsageError, check_integer, cli_main
from testbed.study.trial import TrialConfig

GROUPS = {  # step classes by the measured length, s
    "short": (0.0, 0.22),
    "nominal": (0.3, 0.345),
    "all": (0.0, np.inf),
}
EARLY = 0.02  # s: a touchdown this much before the last decision's planned one counts as early
COLUMNS = ("duration", "planned", "model", "actual", "early", "model_error", "above")


def steps(config: TrialConfig, seed: int, trial: int, stored: dict, decays=()) -> np.ndarray:
    """Rows (`COLUMNS`: duration s; residual with the planned r, with the model's touchdown time
    and with the actual one, m; planned minus actual time, model minus actual time, s; the foot
    above its reference (1) or not (0); then the model's time minus the actual one for each
    (below, above) pair of ``decays``, s) of one re-walked trial (`experiments.rewalk`)."""
    c, walked = rewalk(config, seed, trial, stored)
    commit, obstacle = c.timing_commit, c.timing_commit.obstacle
    rows = []
    for j, final, sample, y, _ in walked:
        lag = c.final_lags[j]
        left = max(c.touchdown_samples[j].elapsed - sample.elapsed, 0.0)
        tau = lag.descent.contact(final.r)

        def residual(t, r=final.r, y=y, sample=sample, lag=lag, u=final.u):
            return y - h_hat(sample, lag.placed(u, r, t), t, obstacle, commit.model)

        planned = y - h_hat(sample, lag.placed(final.u, final.r), final.r, obstacle, commit.model)
        row = [c.touchdown_samples[j].elapsed, planned, residual(tau), residual(left)]
        row += [final.r - left, tau - left, float(lag.descent.error(final.r) < 0)]
        row += [
            lag.descent._replace(decay=b, decay_above=a).contact(final.r) - left for b, a in decays
        ]
        rows.append(row)
    return np.array(rows, dtype=float).reshape(-1, len(COLUMNS) + len(decays))


def cell_data(folder: Path, arm: str, first: int, trials: int, decays=()):
    cfg, config, recs, seed = load_cell(folder, arm, first, trials)
    if config.timing_lag == "off":
        raise UsageError(f"--cells {folder}: {arm} was walked without the placement model")
    ids = range(first, first + trials)
    return cfg, np.concatenate([steps(config, seed, i, recs[i], decays) for i in ids])


def _head(cfg: dict, arm: str, first: int, trials: int) -> dict:
    row = {"variant": variant(cfg), "dmax": cfg["dmax"], "alpha": cfg["alpha"], "arm": arm}
    row["first_trial"], row["trials"] = first, trials
    return row


def cell_row(folder: Path, arm: str, first: int, trials: int) -> dict:
    cfg, data = cell_data(folder, arm, first, trials)
    dur, planned, model, actual, early, model_error, _ = data.T
    row = _head(cfg, arm, first, trials)
    for name, (lo, hi) in GROUPS.items():
        m = (dur >= lo) & (dur < hi)
        row[f"{name}_steps"] = int(m.sum())
        for kind, values in (("planned", planned), ("model", model), ("actual", actual)):
            row[f"{name}_residual_{kind}_mm"] = 1e3 * float(values[m].mean())
        row[f"{name}_early_ms"] = 1e3 * float(early[m].mean())
        row[f"{name}_early_share"] = float(np.mean(early[m] > EARLY))
        row[f"{name}_model_error_ms"] = 1e3 * float(model_error[m].mean())
        row[f"{name}_model_rms_ms"] = 1e3 * float(np.sqrt(np.mean(model_error[m] ** 2)))
        row[f"{name}_model_worst_ms"] = 1e3 * float(np.max(np.abs(model_error[m]), initial=0.0))
    return row


def calibration_rows(folders, arm: str, first: int, trials: int, decays) -> list[dict]:
    """Per cell and pair of decay rates: the model's touchdown time minus the actual one (mean,
    rms, largest, ms), on short steps, on all, and on those with the foot above its reference."""
    rows = []
    for folder in folders:
        cfg, data = cell_data(folder, arm, first, trials, decays)
        dur, high = data[:, 0], data[:, COLUMNS.index("above")] > 0
        for k, (below, above) in enumerate(decays):
            err = data[:, len(COLUMNS) + k]
            row = {**_head(cfg, arm, first, trials), "decay": below, "decay_above": above}
            for name in ("short", "all", "above"):
                lo, hi = GROUPS.get(name, GROUPS["all"])
                m = (dur >= lo) & (dur < hi) & (high | (name != "above"))
                row[f"{name}_steps"] = int(m.sum())
                row[f"{name}_error_ms"] = 1e3 * float(err[m].mean())
                row[f"{name}_rms_ms"] = 1e3 * float(np.sqrt(np.mean(err[m] ** 2)))
                row[f"{name}_worst_ms"] = 1e3 * float(np.max(np.abs(err[m]))) if m.any() else np.nan
            rows.append(row)
    return rows


def calibration_report(rows: list[dict]) -> str:
    lines = [
        "# The touchdown-time model's decay rate, calibrated",
        "",
        "Re-walked trials; per decay rate of the swing's vertical error (1/s; below the "
        "reference and above it), the model's time from the last decision to the touchdown minus "
        "the actual one (ms): mean, rms and the largest, on steps under 0.22 s, on all steps and "
        "on the steps whose foot was above its reference at the last decision.",
        "",
        "| variant | dmax | alpha | trials | decay below / above, 1/s | short: steps, mean, rms, "
        "largest | all: steps, mean, rms, largest | foot above: steps, mean, rms, largest |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {r['first_trial']}-"
            f"{r['first_trial'] + r['trials'] - 1} | {r['decay']:g} / {r['decay_above']:g} | "
            f"{r['short_steps']}, {r['short_error_ms']:+.1f}, {r['short_rms_ms']:.1f}, "
            f"{r['short_worst_ms']:.0f} | {r['all_steps']}, {r['all_error_ms']:+.1f}, "
            f"{r['all_rms_ms']:.1f}, {r['all_worst_ms']:.0f} | {r['above_steps']}, "
            f"{r['above_error_ms']:+.1f}, {r['above_rms_ms']:.1f}, {r['above_worst_ms']:.0f} |"
        )
    return "\n".join(lines) + "\n"


def report(rows: list[dict]) -> str:
    lines = [
        "# When the foot lands, against when the last decision planned it, and the model",
        "",
        "Re-walked trials (the stored seeds; each residual checked equal to the record's). "
        "Residual after the last decision (mm): with the decision's own remaining time, with the "
        "touchdown-time model's and with the time to the impact that came (hindsight), each with "
        "the landing the placement model gives then. Early: the planned touchdown minus the "
        f"actual one (ms, mean), and the share of steps landing more than {1e3 * EARLY:.0f} ms "
        "early. Model error: the model's touchdown minus the actual one (ms, mean and rms). "
        "Short: steps under 0.22 s; nominal: 0.3-0.345 s.",
        "",
        "| variant | dmax | alpha | arm | trials | steps: short / nominal / all | residual, "
        "planned -> model -> actual time: short | nominal | all | early ms (share): short | "
        "nominal | model error ms (rms): short | all |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | `{r['arm']}` | "
            f"{r['first_trial']}-{r['first_trial'] + r['trials'] - 1} | "
            f"{r['short_steps']} / {r['nominal_steps']} / {r['all_steps']} | "
            f"{residuals_cell(r, 'short')} | {residuals_cell(r, 'nominal')} | "
            f"{residuals_cell(r, 'all')} | {early_cell(r, 'short')} | {early_cell(r, 'nominal')} | "
            f"{model_cell(r, 'short')} | {model_cell(r, 'all')} |"
        )
    return "\n".join(lines) + "\n"


def _f(x, fmt: str) -> str:
    return "-" if x != x else format(x, fmt)  # NaN (a group without steps): "-"


def residuals_cell(r: dict, g: str) -> str:
    """Group ``g``'s residual means, planned -> model -> actual touchdown, mm (a table cell; also
    `experiments.docs_timing_tables`')."""
    return " -> ".join(_f(float(r[f"{g}_residual_{k}_mm"]), "+.1f") for k in KINDS)


def early_cell(r: dict, g: str) -> str:
    """Group ``g``'s planned minus actual touchdown, ms, and its share above `EARLY`."""
    return f"{_f(float(r[f'{g}_early_ms']), '.0f')} ({_f(float(r[f'{g}_early_share']), '.2f')})"


def model_cell(r: dict, g: str) -> str:
    """Group ``g``'s model minus actual touchdown, ms: mean (rms)."""
    mean, rms = float(r[f"{g}_model_error_ms"]), float(r[f"{g}_model_rms_ms"])
    return f"{_f(mean, '+.1f')} ({_f(rms, '.1f')})"


KINDS = ("planned", "model", "actual")


def figure(out: Path, rows: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415 (a CLI's bad input exits before matplotlib loads)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(12, 4.2))
    x = np.arange(len(rows))
    names = {"planned": "planned", "model": "touchdown model's", "actual": "actual"}
    for k, (g, label) in enumerate((("short", "steps < 0.22 s"), ("nominal", "nominal length"))):
        for j, (kind, hatch) in enumerate(zip(KINDS, ("", "..", "//"))):
            ax.bar(
                x - 0.4 + 0.45 * k + 0.14 * j,
                [r[f"{g}_residual_{kind}_mm"] for r in rows],
                0.13,
                color=f"C{k}",
                hatch=hatch,
                label=f"{label}, {names[kind]} time to impact",
            )
    ax.axhspan(-1.5, 1.5, color="0.85", zorder=0, label="target +-1.5 mm")
    ax.set_xticks(x, [f"{r['variant']} {r['dmax']:g}/{r['alpha']:g}" for r in rows])
    ax.set_ylabel("residual mean after the last decision, mm")
    ax.set_title(
        "the last decision's residual with the planned, the modelled and the actual touchdown"
    )
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.tight_layout()
    path = out / "touchdown.png"
    save_figure_atomic(fig, path, dpi=110)
    return path


def _decays(text: str, which: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if not values or not all(np.isfinite(v) and 0 <= v <= 1000 for v in values):
        flag = f"--decays-{which}" if which else "--decays"
        raise UsageError(f"{flag}: comma-separated rates in [0, 1000] 1/s, got {text!r}")
    return values


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.touchdown_timing", description=__doc__.split("\n")[0]
    )
    p.add_argument("--cells", nargs="+", required=True, help="cell folders of a study")
    p.add_argument("--arm", default="aware_landing", help="the timing-aware arm's folder name")
    p.add_argument("--trials", default=30, help="trials re-walked per cell (default 30)")
    p.add_argument("--first", default=0, help="the first trial re-walked (default 0)")
    p.add_argument("--decays", default=None, help="calibrate: decay rates below, 1/s")
    p.add_argument("--decays-above", default=None, help="with --decays: the rates above, 1/s")
    p.add_argument("--out", default="results/timing_aware/touchdown_timing", help="output folder")
    args = p.parse_args(argv)
    trials = check_integer("trials", args.trials, 1, 10_000)
    first = check_integer("first", args.first, 0, 100_000)
    if args.decays_above is not None and args.decays is None:
        raise UsageError("--decays-above goes with --decays")
    decays = None
    if args.decays is not None:
        above = [DECAY_ABOVE] if args.decays_above is None else _decays(args.decays_above, "above")
        decays = [(b, a) for b in _decays(args.decays, "") for a in above]
    folders = [Path(c) for c in args.cells]
    for f in folders:
        if not (f / args.arm / "trials.jsonl").is_file():
            raise UsageError(f"--cells: {f} holds no {args.arm}/ trials")
    out = Path(args.out)
    if decays is not None:
        rows = calibration_rows(folders, args.arm, first, trials, decays)
        text = calibration_report(rows)
        write_tables(out, "calibration.csv", rows, text, "calibration.md")
        print(text)
        return 0
    rows = sort_cells([cell_row(f, args.arm, first, trials) for f in folders])
    text = report(rows)
    write_tables(out, "touchdown.csv", rows, text)
    figure(out, rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
