"""When the foot lands against when the last decision planned it (issue 17: the bias after the last
decision), re-walking stored timing-aware trials.

    python -m experiments.touchdown_timing \\
        --cells runs/study17/nominal/nominal/dmax_0.2_alpha_0.99 ... \\
        [--arm aware_landing] [--trials 30] --out results/timing_aware/touchdown_timing

For each cell folder's ``--arm`` trials (the first ``--trials``), the walk is re-run from the stored
configuration and seed. Per step that ends in an impact, and whose last decision came with no push
acting or pending: the residual after the last decision, ``h_{k+1} - E[h_{k+1} | F_t]``, once
with the decision's own remaining time ``r`` (the record's residual: checked equal to it, 1e-9 m)
and once with the time from that decision to the impact that actually came (hindsight: what the
model would have predicted had it known when the foot lands). Both use the decision's own
footstep (its predicted landing with the placement model). Grouped by the step's measured length:
shorter than 0.22 s (the rescue timing's steps), of nominal length (within 0.3-0.345 s), and all.
Writes
``touchdown.csv``, ``report.md`` (the table first) and ``touchdown.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from controllers.timing.expectation import h_hat
from experiments.timing_aware_pilot import load_run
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


def steps(config: TrialConfig, seed: int, trial: int, stored: dict) -> np.ndarray:
    """Rows (duration s, residual with the planned r m, with the actual time m, planned minus
    actual time s) of one re-walked trial; its residuals checked against the stored record's."""
    from testbed.study.trial import make_walker  # noqa: PLC0415 (imports mujoco)

    walker = make_walker(config, np.random.SeedSequence(seed, spawn_key=(trial,)))
    walker.run_until(config.steps)
    c = walker.controller
    commit, obstacle = c.timing_commit, c.timing_commit.obstacle
    recorded = np.asarray(stored["residual"], dtype=float)
    rows = []
    for j, (final, sample) in enumerate(zip(c.finals, c.final_samples)):
        if j + 1 >= min(len(c.commits), config.steps) or j >= len(c.touchdown_samples):
            break
        y = float(obstacle.signed_distance(np.asarray(c.commits[j + 1].point)[None, :])[0])
        planned = y - h_hat(sample, final.landing, final.r, obstacle, commit.model)
        if abs(planned - recorded[j + 1]) > 1e-9:
            raise UsageError(
                f"trial {trial}: the re-walk's residual {planned} at step {j} is not the record's "
                f"{recorded[j + 1]} (not this code's walk)"
            )
        if sample.push_accel is not None or sample.push_pending:
            continue
        left = max(c.touchdown_samples[j].elapsed - sample.elapsed, 0.0)
        actual = y - h_hat(sample, final.landing, left, obstacle, commit.model)
        rows.append((c.touchdown_samples[j].elapsed, planned, actual, final.r - left))
    return np.array(rows, dtype=float).reshape(-1, 4)


def cell_row(folder: Path, arm: str, trials: int) -> dict:
    cfg, recs, seed = load_run(folder / arm)
    if len(recs) < trials:
        raise UsageError(f"--cells {folder}: {arm} holds {len(recs)} trials, fewer than {trials}")
    config = TrialConfig.from_stored(cfg)
    data = np.concatenate([steps(config, seed, i, recs[i]) for i in range(trials)])
    dur, planned, actual, early = data.T
    row = {"variant": variant(cfg), "dmax": cfg["dmax"], "alpha": cfg["alpha"], "arm": arm}
    row["trials"] = trials
    for name, (lo, hi) in GROUPS.items():
        m = (dur >= lo) & (dur < hi)
        row[f"{name}_steps"] = int(m.sum())
        row[f"{name}_residual_planned_mm"] = 1e3 * float(planned[m].mean())
        row[f"{name}_residual_actual_mm"] = 1e3 * float(actual[m].mean())
        row[f"{name}_early_ms"] = 1e3 * float(early[m].mean())
        row[f"{name}_early_share"] = float(np.mean(early[m] > EARLY))
    return row


def report(rows: list[dict]) -> str:
    lines = [
        "# When the foot lands, against when the last decision planned it",
        "",
        "Re-walked trials (the stored seeds; each residual checked equal to the record's). "
        "Residual after the last decision (mm): with the decision's own remaining time, and with "
        "the time to the impact that came (hindsight). Early: the planned touchdown minus the "
        f"actual one (ms, mean), and the share of steps landing more than {1e3 * EARLY:.0f} ms "
        "early. Short: steps under 0.22 s; nominal: 0.3-0.345 s.",
        "",
        "| variant | dmax | alpha | arm | trials | steps: short / nominal / all | residual, "
        "planned -> actual time: short | nominal | all | early ms (share): short | nominal |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:

        def pair(g):
            return f"{r[f'{g}_residual_planned_mm']:+.1f} -> {r[f'{g}_residual_actual_mm']:+.1f}"

        def early(g):
            return f"{r[f'{g}_early_ms']:.0f} ({r[f'{g}_early_share']:.2f})"

        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | `{r['arm']}` | {r['trials']} | "
            f"{r['short_steps']} / {r['nominal_steps']} / {r['all_steps']} | {pair('short')} | "
            f"{pair('nominal')} | {pair('all')} | {early('short')} | {early('nominal')} |"
        )
    return "\n".join(lines) + "\n"


def figure(out: Path, rows: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415 (a CLI's bad input exits before matplotlib loads)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(9, 4))
    x = np.arange(len(rows))
    for k, (g, label) in enumerate((("short", "steps < 0.22 s"), ("nominal", "nominal length"))):
        for off, kind, hatch in ((-0.3, "planned", ""), (-0.1, "actual", "//")):
            ax.bar(
                x + off + 0.4 * k,
                [r[f"{g}_residual_{kind}_mm"] for r in rows],
                0.2,
                color=f"C{k}",
                hatch=hatch,
                label=f"{label}, {kind} time to impact",
            )
    ax.axhspan(-1.5, 1.5, color="0.85", zorder=0, label="target +-1.5 mm")
    ax.set_xticks(x, [f"{r['variant']} {r['dmax']:g}/{r['alpha']:g}" for r in rows])
    ax.set_ylabel("residual mean after the last decision, mm")
    ax.set_title("the last decision's residual with its planned and the actual time to the impact")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / "touchdown.png"
    save_figure_atomic(fig, path, dpi=110)
    return path


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.touchdown_timing", description=__doc__.split("\n")[0]
    )
    p.add_argument("--cells", nargs="+", required=True, help="cell folders of a study")
    p.add_argument("--arm", default="aware_landing", help="the timing-aware arm's folder name")
    p.add_argument("--trials", default=30, help="trials re-walked per cell (default 30)")
    p.add_argument("--out", default="results/timing_aware/touchdown_timing", help="output folder")
    args = p.parse_args(argv)
    trials = check_integer("trials", args.trials, 1, 10_000)
    folders = [Path(c) for c in args.cells]
    for f in folders:
        if not (f / args.arm / "trials.jsonl").is_file():
            raise UsageError(f"--cells: {f} holds no {args.arm}/ trials")
    rows = sort_cells([cell_row(f, args.arm, trials) for f in folders])
    text = report(rows)
    out = Path(args.out)
    write_tables(out, "touchdown.csv", rows, text)
    figure(out, rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
