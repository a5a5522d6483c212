"""The certificate with the touchdown-time model (issue 17: the early touchdown of the
rescue-shortened steps), from the folders `experiments.robust_timing` wrote.

    python -m experiments.touchdown_study --study runs/study17 \\
        --out results/timing_aware/touchdown_study

For every cell folder holding ``aware_landing/`` and ``aware_ontime/`` trials: one walk (checked:
the same ``h`` in every trial), with ``h_hat`` of each decision taken at the predicted landing and
the planned touchdown (``aware_landing``) or at the landing and time the touchdown-time model
predicts (``aware_ontime``, controllers/timing/touchdown.py), ``F_k`` at the last decision in
both. Per cell, for both versions: the residual mean and sd, the residual mean on the steps the
rescue timing shortened and on the others (`testbed.study.retiming.residual_by_timing`), the
estimated delta's upper limit, the filter gap (mean, negative part's 99th percentile: the
realized condition), the audit's share of states with ``E[h'|x] < alpha h - c`` and the plug-in
and certified bounds with their verdicts, aggregated as ``python -m testbed.run`` does; beside
them the fixed-timing filter's verdicts on the same trials. Writes ``touchdown_study.csv``,
``report.md`` (tables first) and ``touchdown_study.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from experiments.swing_landing import one_walk, version_stats
from experiments.timing_aware_pilot import load_run
from experiments.timing_aware_study import sort_cells, study_cells, write_tables
from experiments.timing_filtration import _stats, _targets
from testbed.runner.atomic import save_figure_atomic
from testbed.runner.cli import ArgumentParser, UsageError, cli_main
from testbed.study.trial import TrialConfig

VERSIONS = {"planned": "aware_landing", "modelled": "aware_ontime"}


def cell_row(folder: Path) -> dict:
    """One cell: both versions' statistics and the fixed filter's verdicts."""
    loaded, row = one_walk(folder, VERSIONS)
    row = version_stats(row, loaded)
    seed, n = loaded["planned"][2], row["trials"]
    fixed = folder / "fixed"
    if (fixed / "trials.jsonl").is_file():
        c, recs, s = load_run(fixed)
        if s != seed or len(recs) < n:
            raise UsageError(f"{folder}: fixed/ is not these trials (seed {s}, {len(recs)})")
        stats = _stats(recs[:n], TrialConfig.from_stored(c), s)
        for k in ("bound_plugin", "verdict_plugin", "bound_certified", "verdict_certified"):
            row[f"fixed_{k}"] = stats[k]
    return row


def report(rows: list[dict]) -> str:
    lines = [
        "# The certificate with the touchdown-time model",
        "",
        "One walk (`aware_landing`'s); `h_hat` at the predicted landing and the planned "
        "touchdown (planned) or at the landing and time the touchdown-time model predicts "
        "(modelled, `aware_ontime`); `F_k` at the last decision. Residuals in mm; sd over the "
        "analytic sigma; delta: the estimated delta's upper limit over the analytic delta; "
        "targets: residual mean within +-1.5 mm / sd within 1.2x / gap mean >= 0 and its "
        "negative part's p99 within the analytic delta.",
        "",
        "| variant | dmax | alpha | unsafe / falls | residual mean: planned -> modelled | on "
        "re-timed steps (share) | on the others | sd | delta | gap mean / neg p99: modelled | "
        "targets: planned | modelled | audit share: planned / modelled | plug-in / certified "
        "(modelled) | fixed filter: plug-in / certified |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s, d = r["analytic_sigma_mm"], r["analytic_delta_mm"]
        p, m = "planned", "modelled"

        def pair(key, fmt, scale=1.0, r=r):
            return f"{r[f'{p}_{key}'] / scale:{fmt}} -> {r[f'{m}_{key}'] / scale:{fmt}}"

        fixed = "-"
        if "fixed_bound_plugin" in r:
            fixed = (
                f"{r['fixed_bound_plugin']:.3g} ({r['fixed_verdict_plugin']}) / "
                f"{r['fixed_bound_certified']:.3g} ({r['fixed_verdict_certified']})"
            )
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {r['unsafe']} / {r['falls']} | "
            f"{pair('residual_mean_mm', '+.2f')} | {pair('residual_mean_retimed_mm', '+.1f')} "
            f"({r['retimed_share']:.2f}) | {pair('residual_mean_fixed_mm', '+.1f')} | "
            f"{pair('residual_sd_mm', '.2f', s)}x | {pair('delta_upper_mm', '.1f', d)}x | "
            f"{r[f'{m}_gap_mean_mm']:.1f} / {r[f'{m}_gap_neg_p99_mm']:.1f} | "
            f"{_targets(r, p)} | {_targets(r, m)} | {r[f'{p}_audit_below_c_share']:.3f} / "
            f"{r[f'{m}_audit_below_c_share']:.3f} | {r[f'{m}_bound_plugin']:.3g} "
            f"({r[f'{m}_verdict_plugin']}) / {r[f'{m}_bound_certified']:.3g} "
            f"({r[f'{m}_verdict_certified']}) | {fixed} |"
        )
    return "\n".join(lines) + "\n"


def figure(out: Path, rows: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415 (a CLI's bad input exits before matplotlib loads)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    labels = [f"{r['variant']} {r['dmax']:g}/{r['alpha']:g}" for r in rows]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(1, 3, figsize=(15, 5.0))
    panels = (
        ("residual_mean_mm", None, "residual mean, mm (grey: the +-1.5 mm target)"),
        ("residual_mean_retimed_mm", None, "residual mean on the re-timed steps, mm"),
        ("residual_sd_mm", "analytic_sigma_mm", "residual sd / analytic sigma (line: 1.2)"),
    )
    for ax, (key, ref, title) in zip(axes, panels):
        for off, name in ((-0.2, "planned"), (0.2, "modelled")):
            vals = [r[f"{name}_{key}"] / (r[ref] if ref else 1.0) for r in rows]
            ax.bar(x + off, vals, 0.4, label=f"{name} touchdown")
        if key == "residual_mean_mm":
            ax.axhspan(-1.5, 1.5, color="0.85", zorder=0)
        if ref:
            ax.axhline(1.2, color="k", lw=0.8)
        ax.set_xticks(x, labels, fontsize=7, rotation=60, ha="right")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / "touchdown_study.png"
    save_figure_atomic(fig, path, dpi=110)
    return path


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.touchdown_study", description=__doc__.split("\n")[0]
    )
    p.add_argument("--study", nargs="+", required=True, help="folders robust_timing wrote into")
    p.add_argument("--out", default="results/timing_aware/touchdown_study", help="output folder")
    args = p.parse_args(argv)
    folders = study_cells(args.study, VERSIONS["modelled"])
    folders = [f for f in folders if (f / VERSIONS["planned"] / "trials.jsonl").is_file()]
    if not folders:
        raise UsageError("--study: no cell folder holds aware_landing/ and aware_ontime/ trials")
    rows = sort_cells([cell_row(f) for f in folders])
    text = report(rows)
    out = Path(args.out)
    write_tables(out, "touchdown_study.csv", rows, text)
    figure(out, rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
