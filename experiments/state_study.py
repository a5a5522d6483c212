"""The timing-aware arm on the ALIP state against the COM velocity's (issue 17: the residual's bias
from the limbs' angular momentum), paired, from the folders `experiments.robust_timing` wrote.

    python -m experiments.state_study --study runs/study17_005 runs/study17 \\
        --out results/timing_aware/state_study

For every cell folder holding ``fixed/``, ``aware_ontime/`` and ``aware_alip/`` trials with the
same seed (trial i has the same pushes in all three): each timing-aware arm as
`experiments.timing_aware_study.cell_row` gives it against the fixed-timing filter, and the two
arms against each other: unsafe and falls with McNemar's exact p on the trials where they
disagree. ``aware_alip`` is ``aware_ontime`` with every decision, sample and touchdown state
taking the ALIP's velocity (controllers/timing/alip.py), so the two are different walks under the
same pushes; ``h`` is sampled at each arm's own predicted end of single support. Per cell: the
residual mean and sd against the analytic sigma, the estimated delta against the analytic one,
the realized condition (the filter gap's mean and its negative part's 99th percentile), the
audit's share of states with ``E[h'|x] < alpha h - c``, the certified bound and its verdict, each
with the issue's target. Writes ``state_study.csv``, ``report.md`` (tables first) and
``state_study.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from experiments.docs_timing_tables import step_targets
from experiments.timing_aware_pilot import load_run, mcnemar
from experiments.timing_aware_study import cell_row, sort_cells, study_cells, write_tables
from testbed.runner.atomic import save_figure_atomic
from testbed.runner.cli import ArgumentParser, UsageError, cli_main

ARMS = ("aware_ontime", "aware_alip")  # the COM velocity's state, the ALIP's
KEYS = (  # per arm: cell_row's columns kept
    "unsafe_arm", "unsafe_target_met", "falls_arm", "residual_mean_mm", "residual_sd_mm",
    "delta_upper_mm", "gap_mean_mm", "gap_neg_p99_mm", "audit_below_c_share", "audit_below_share",
    "audit_c_mm",
    "bound_certified_arm", "verdict_arm",
)  # fmt: skip


def outcomes(run: tuple[dict, list[dict], int], n: int, seed: int, name: str):
    """Per trial of one arm's run (`load_run`'s result): unsafe (its own event), fell (competing
    with unsafe)."""
    _, recs, s = run
    if s != seed or len(recs) != n:
        raise UsageError(f"{name}/ is not the same trials (seed {s}, {len(recs)} trials)")
    return (
        np.array([r["outcome"] == "unsafe" for r in recs]),
        np.array([r["outcome"] == "fall" for r in recs]),
    )


def state_row(folder: Path) -> dict:
    """One cell: both arms' `cell_row` columns (`KEYS`, prefixed by the state) and the paired
    comparison of the two. Each arm's ``trials.jsonl`` is read once."""
    runs = {name: load_run(folder / name) for name in ("fixed", *ARMS)}
    per = {arm: cell_row(folder, arm, runs) for arm in ARMS}
    base = per[ARMS[0]]
    row = {k: base[k] for k in ("variant", "dmax", "alpha", "trials", "twin_rate_high")}
    row |= {k: base[k] for k in ("analytic_sigma_mm", "analytic_delta_mm", "unsafe_fixed")}
    row["falls_fixed"] = base["falls_fixed"]
    for arm, state in zip(ARMS, ("com", "alip")):
        row |= {f"{state}_{k}": per[arm][k] for k in KEYS}
    seed = runs[ARMS[0]][2]
    (u0, f0), (u1, f1) = (
        outcomes(runs[arm], row["trials"], seed, str(folder / arm)) for arm in ARMS
    )
    row["unsafe_p"], row["falls_p"] = mcnemar(u1, u0), mcnemar(f1, f0)
    for arm, state in zip(ARMS, ("com", "alip")):  # issue 17's targets, as the README counts them
        met = {k: v[0] for k, v in step_targets([per[arm]]).items()}
        row[f"{state}_mean_met"] = met["residual mean within 1.5 mm"]
        row[f"{state}_sd_met"] = met["residual sd within 1.2x"]
        row[f"{state}_delta_met"] = met["delta within 2x"]
        row[f"{state}_realized_met"] = met["realized condition"]
    return row


def is_true(v) -> bool:
    """A target's flag, from a row or from its CSV (``"True"``)."""
    return v is True or v == "True" or (isinstance(v, np.bool_) and bool(v))


def _mark(ok) -> str:
    return "" if is_true(ok) else " (no)"


def report(rows: list[dict]) -> str:
    return "# The timing-aware arm on the ALIP state against the COM velocity's\n\n" + table(rows)


def table(rows: list[dict]) -> str:
    """The cells' table and the count of targets met per state, from `state_row`'s rows or
    their CSV (`experiments.transfer_verdicts.read_rows`); also docs/results.md's."""
    lines = [
        "`aware_ontime` (the COM velocity) -> `aware_alip` (the ALIP's: the angular momentum "
        "about the stance sole centre over m z0), the same trials and pushes, each a walk of its "
        "own. Unsafe (h at the arm's samples) and falls, with McNemar's exact p between the two "
        "arms; the twin: the reduced-order HLIP's 95% upper limit. Residual in mm, sd over the "
        "analytic sigma, delta: the estimated delta's upper limit over the analytic delta; gap: "
        "the realized condition's mean and negative part's p99, mm (target: mean >= 0, p99 "
        "within the analytic delta); audit: the share of audited states with E[h'|x] < alpha h "
        "- c (target 5%), c being the drift the estimate allows (the general condition E[h'|x] >= "
        "alpha h - c, which the certified bound pays for), and without c. (no): the issue's "
        "target is not met.",
        "",
        "| variant | dmax | alpha | trials | unsafe (fixed) com -> alip, p | twin limit | falls "
        "(fixed) com -> alip, p | residual mean | sd / sigma | delta / analytic | gap mean / neg "
        "p99 | audit share | audit's c mm, share below alpha h (no c) | certified (alip) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s, d = r["analytic_sigma_mm"], r["analytic_delta_mm"]

        def pair(key, fmt, scale=1.0, met=None, r=r):
            c, a = r[f"com_{key}"] / scale, r[f"alip_{key}"] / scale
            m = (lambda st: _mark(r[f"{st}_{met}"])) if met else (lambda st: "")
            return f"{c:{fmt}}{m('com')} -> {a:{fmt}}{m('alip')}"

        gap = " -> ".join(
            f"{r[f'{st}_gap_mean_mm']:+.1f} / {r[f'{st}_gap_neg_p99_mm']:.1f}"
            f"{_mark(r[f'{st}_realized_met'])}"
            for st in ("com", "alip")
        )
        audit = " -> ".join(
            f"{r[f'{st}_audit_below_c_share']:.3f}{_mark(r[f'{st}_audit_below_c_share'] <= 0.05)}"
            for st in ("com", "alip")
        )
        drift = " -> ".join(
            f"{r[f'{st}_audit_c_mm']:.1f}, {r[f'{st}_audit_below_share']:.3f}"
            for st in ("com", "alip")
        )
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {int(r['trials'])} | "
            f"({int(r['unsafe_fixed'])}) {pair('unsafe_arm', '.0f')}, {r['unsafe_p']:.2g} | "
            f"{r['twin_rate_high']:.3f} | ({int(r['falls_fixed'])}) {pair('falls_arm', '.0f')}, "
            f"{r['falls_p']:.2g} | {pair('residual_mean_mm', '+.2f', met='mean_met')} | "
            f"{pair('residual_sd_mm', '.2f', s, 'sd_met')} | "
            f"{pair('delta_upper_mm', '.1f', d, 'delta_met')} | {gap} | {audit} | {drift} | "
            f"{r['alip_bound_certified_arm']:.3g} ({r['alip_verdict_arm']}) |"
        )
    lines += ["", "| targets met, cells of " + str(len(rows)) + " | com | alip |", "|---|---|---|"]
    for name, key in (
        ("unsafe within the twin's limit", "unsafe_target_met"),
        ("residual mean within +-1.5 mm", "mean_met"),
        ("sd within 1.2x sigma", "sd_met"),
        ("delta within 2x", "delta_met"),
        ("realized condition", "realized_met"),
    ):
        counts = [sum(is_true(r[f"{st}_{key}"]) for r in rows) for st in ("com", "alip")]
        lines.append(f"| {name} | {counts[0]} | {counts[1]} |")
    audit = [
        sum(float(r[f"{st}_audit_below_c_share"]) <= 0.05 for r in rows) for st in ("com", "alip")
    ]
    lines.append(f"| audit share within 5% | {audit[0]} | {audit[1]} |")
    return "\n".join(lines) + "\n"


def figure(out: Path, rows: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415 (a CLI's bad input exits before matplotlib loads)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    labels = [f"{r['variant']} {r['dmax']:g}/{r['alpha']:g}" for r in rows]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(2, 2, figsize=(13, 8))
    panels = (
        ("residual_mean_mm", None, "residual mean, mm (grey: +-1.5 mm)", None),
        ("residual_sd_mm", "analytic_sigma_mm", "residual sd / analytic sigma", 1.2),
        ("delta_upper_mm", "analytic_delta_mm", "estimated delta / analytic delta", 2.0),
        ("audit_below_c_share", None, "audit: share of states below alpha h - c", 0.05),
    )
    for ax, (key, ref, title, line) in zip(axes.flat, panels):
        for off, state, name in ((-0.2, "com", "COM velocity"), (0.2, "alip", "ALIP")):
            vals = [r[f"{state}_{key}"] / (r[ref] if ref else 1.0) for r in rows]
            ax.bar(x + off, vals, 0.4, label=name)
        if key == "residual_mean_mm":
            ax.axhspan(-1.5, 1.5, color="0.85", zorder=0)
            ax.axhline(0.0, color="k", lw=0.6)
        if line is not None:
            ax.axhline(line, color="k", lw=0.8, ls="--")
        ax.set_xticks(x, labels, fontsize=7, rotation=60, ha="right")
        ax.set_title(title, fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle("aware_ontime on the COM velocity's state against the ALIP's (same pushes)")
    fig.tight_layout()
    path = out / "state_study.png"
    save_figure_atomic(fig, path, dpi=110)
    return path


def main(argv=None) -> int:
    p = ArgumentParser(prog="python -m experiments.state_study", description=__doc__.split("\n")[0])
    p.add_argument("--study", nargs="+", required=True, help="folders robust_timing wrote into")
    p.add_argument("--out", default="results/timing_aware/state_study", help="output folder")
    args = p.parse_args(argv)
    folders = study_cells(args.study, ARMS[1])
    folders = [f for f in folders if (f / ARMS[0] / "trials.jsonl").is_file()]
    if not folders:
        raise UsageError("--study: no cell folder holds fixed/, aware_ontime/ and aware_alip/")
    rows = []
    for f in folders:
        try:
            rows.append(state_row(f))
        except UsageError as exc:  # a cell still running, or a mismatch: say so, go on
            print(f"skipped: {exc}", file=sys.stderr)
    if not rows:
        raise UsageError("--study: no complete cell")
    rows = sort_cells(rows)
    text = report(rows)
    out = Path(args.out)
    write_tables(out, "state_study.csv", rows, text)
    figure(out, rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
