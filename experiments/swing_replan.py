"""What re-planning the swing foot's path changes (issue 17: the foot lags a late-moved target),
from the folders `experiments.robust_timing` wrote.

    python -m experiments.swing_replan --study runs/study17 runs/study17_005 \\
        --out results/timing_aware/swing_replan

For every cell folder holding ``aware_compensate/`` and ``aware_replan/`` trials (the same seed, so
trial i has the same pushes in both): the same filter and re-decisions, the swing path moved to a
new target at once (``aware_compensate``) or re-planned from its reference's current state
(``aware_replan``, controllers/swing.py). Per walk: unsafe and falls (McNemar's exact p between
the walks, paired), the placement error (landed minus the last commanded footstep: median and 95th
percentile), the lag slope and its R^2 (`experiments.timing_noise_budget.lag_fit`: placement error
on the footstep's move after the commit) and, with ``F_k`` at the last decision and at the
touchdown (each walk's records re-expressed, `experiments.timing_filtration.as_final`), the
residual mean and sd, the estimated delta's upper limit and the filter gap (mean, negative part's
99th percentile), aggregated as ``python -m testbed.run`` does. Where the cell also has
``fixed_replan/`` trials, the fixed-timing filter's placement error, residual, gap, unsafe and falls
with the path moved and re-planned. Writes ``swing.csv``, ``report.md`` (tables first) and
``swing.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from experiments.timing_aware_pilot import _placement, load_run, mcnemar
from experiments.timing_aware_study import sort_cells, study_cells, variant, write_tables
from experiments.timing_filtration import _stats, as_final, check_same_walk
from experiments.timing_noise_budget import lag_fit
from testbed.runner.atomic import save_figure_atomic
from testbed.runner.cli import ArgumentParser, UsageError, cli_main
from testbed.sim.pushes import analytic_delta_sigma
from testbed.study.scenario import SCENARIO
from testbed.study.trial import TrialConfig

WALKS = {"moved": "aware_compensate", "replan": "aware_replan"}  # the timing-aware walks
FIXED = {"fixed_moved": "fixed", "fixed_replan": "fixed_replan"}  # the fixed filter's
SAME_WALK = "aware_touchdown"  # aware_compensate's walk with F_k at the touchdown
FILTRATIONS = ("final", "touchdown")
STATS = ("residual_mean_mm", "residual_sd_mm", "delta_upper_mm", "gap_mean_mm", "gap_neg_p99_mm")


def placement_and_move(recs: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """A timing-aware walk's placement errors (n, 2) of every step, m, and the footstep's move
    after the commit (n, 2)."""
    err, move = [], []
    for r in recs:
        e = np.asarray(r["timed_placement_error"], dtype=float).reshape(-1, 2)
        u_cmd = np.asarray(r["timed_u_cmd"], dtype=float).reshape(-1, 2)
        u_final = np.asarray(r["timed_u_final"], dtype=float).reshape(-1, 2)
        err.append(e)
        move.append((u_final - u_cmd)[: e.shape[0]])
    return np.concatenate(err), np.concatenate(move)


def _walk_stats(recs: list[dict], cfg: dict, seed: int, timed: bool, same: list | None) -> dict:
    dist = np.concatenate([_placement(r) for r in recs])
    out = {
        "unsafe": sum(r["outcome"] == "unsafe" for r in recs),
        "falls": sum(r["outcome"] == "fall" for r in recs),
        "placement_median_mm": 1e3 * float(np.median(dist)),
        "placement_p95_mm": 1e3 * float(np.percentile(dist, 95)),
    }
    config = TrialConfig.from_stored(cfg)
    if timed:
        err, move = placement_and_move(recs)
        out["lag_slope"], out["lag_r2"] = lag_fit(move, err)
        for at in FILTRATIONS:
            # records stored before timed_h_hat_touchdown existed: the same walk's other folder
            have = next((rs for rs in (recs, same) if rs and f"timed_h_hat_{at}" in rs[0]), None)
            if have is None:
                out.update({f"{at}_{k}": np.nan for k in STATS})
                continue
            stats = _stats([as_final(r, config.alpha, at) for r in have], config, seed)
            out.update({f"{at}_{k}": stats[k] for k in STATS})
    else:
        stats = _stats(recs, config, seed)
        out.update({k: stats[k] for k in STATS})
    return out


def _same_walk(folder: Path, arm: str, recs: list[dict]) -> list[dict] | None:
    """``aware_touchdown``'s records where the cell has them for ``aware_compensate`` (the same
    walk, checked: the same ``h`` in every trial); None otherwise."""
    if arm != WALKS["moved"] or not (folder / SAME_WALK / "trials.jsonl").is_file():
        return None
    _, other, _ = load_run(folder / SAME_WALK)
    if len(other) != len(recs):
        return None
    check_same_walk(folder, recs, other)
    return other


def _pair(folder: Path, names: dict, timed: bool, row: dict) -> bool:
    """Both walks of ``names`` into ``row`` (keys prefixed by the walk); False if one is missing
    or not finished."""
    runs = {}
    for key, arm in names.items():
        if not (folder / arm / "trials.jsonl").is_file():
            return False
        runs[key] = load_run(folder / arm)
    (cfg_a, a, seed_a), (cfg_b, b, seed_b) = runs.values()
    if seed_a != seed_b or any(cfg_a[k] != cfg_b[k] for k in ("dmax", "alpha", "model")):
        raise UsageError(f"{folder}: {' and '.join(names.values())} are not the same trials")
    if len(a) != len(b):  # one still running: left out, and said
        print(f"{folder}: {len(a)} and {len(b)} trials, left out", file=sys.stderr)
        return False
    for key, (cfg, recs, seed) in runs.items():
        same = _same_walk(folder, names[key], recs)
        stats = _walk_stats(recs, cfg, seed, timed, same)
        row.update({f"{key}_{k}": v for k, v in stats.items()})
    fall = [np.array([r["outcome"] == "fall" for r in recs]) for _, recs, _ in runs.values()]
    first = next(iter(names))
    row[f"{first}_trials"] = len(a)
    row[f"{first}_falls_p"] = mcnemar(fall[1], fall[0])
    return True


def cell_row(folder: Path) -> dict | None:
    cfg, _, _ = load_run(folder / WALKS["moved"])
    h = SCENARIO.hlip
    an = analytic_delta_sigma(cfg["dmax"], h.lam, h.t_ssp)
    row = {"variant": variant(cfg), "dmax": cfg["dmax"], "alpha": cfg["alpha"]}
    row["analytic_sigma_mm"], row["analytic_delta_mm"] = 1e3 * an.sigma, 1e3 * an.delta
    if not _pair(folder, WALKS, True, row):
        return None
    row["fixed_walked"] = _pair(folder, FIXED, False, row)
    return row


def _targets(r: dict, key: str) -> str:
    """Issue 17's residual mean / sd / realized-condition targets for ``key``'s statistics."""
    mean_ok = abs(r[f"{key}_residual_mean_mm"]) <= 1.5
    sd_ok = r[f"{key}_residual_sd_mm"] <= 1.2 * r["analytic_sigma_mm"]
    delta_ok = r[f"{key}_delta_upper_mm"] <= 2 * r["analytic_delta_mm"]
    gap_ok = r[f"{key}_gap_mean_mm"] >= 0 and r[f"{key}_gap_neg_p99_mm"] <= r["analytic_delta_mm"]
    return "/".join("yes" if ok else "no" for ok in (mean_ok, sd_ok, delta_ok, gap_ok))


def _columns(r: dict, key: str) -> tuple[str, ...]:
    """Residual mean, sd / sigma, delta / analytic, gap mean / negative p99 and the targets of
    ``key``'s statistics ("-" each where the walk's records cannot give them)."""
    if np.isnan(r[f"{key}_residual_mean_mm"]):
        return ("-",) * 5
    s, d = r["analytic_sigma_mm"], r["analytic_delta_mm"]
    return (
        f"{r[f'{key}_residual_mean_mm']:+.1f}",
        f"{r[f'{key}_residual_sd_mm'] / s:.2f}x",
        f"{r[f'{key}_delta_upper_mm'] / d:.1f}x",
        f"{r[f'{key}_gap_mean_mm']:.1f} / {r[f'{key}_gap_neg_p99_mm']:.0f}",
        _targets(r, key),
    )


def report(rows: list[dict]) -> str:
    lines = [
        "# Swing path moved at once against re-planned (timing-aware arm, paired)",
        "",
        "`aware_compensate` (the path moved to a new target at once) and `aware_replan` (the same "
        "filter, re-planned from the reference's current state) on the same trials' pushes. "
        "Placement: landed minus the last commanded footstep, mm (median / p95); lag: its slope "
        "on the footstep's move after the commit (R^2). Residual mean (mm), sd over the analytic "
        "sigma, the estimated delta's upper limit over the analytic delta, gap mean / negative "
        "p99 (mm). Targets: residual mean within +-1.5 mm / sd within 1.2x / delta within 2x / "
        "gap mean >= 0 and its negative p99 within the analytic delta.",
        "",
        "| variant | dmax | alpha | trials | unsafe: moved -> re-planned | falls (McNemar p) | "
        "placement mm | lag slope (R^2) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {r['moved_trials']} | "
            f"{r['moved_unsafe']} -> {r['replan_unsafe']} | {r['moved_falls']} -> "
            f"{r['replan_falls']} ({r['moved_falls_p']:.2g}) | "
            f"{r['moved_placement_median_mm']:.1f} / {r['moved_placement_p95_mm']:.0f} -> "
            f"{r['replan_placement_median_mm']:.1f} / {r['replan_placement_p95_mm']:.0f} | "
            f"{r['moved_lag_slope']:.3f} ({r['moved_lag_r2']:.2f}) -> "
            f"{r['replan_lag_slope']:.3f} ({r['replan_lag_r2']:.2f}) |"
        )
    for at, what in (("final", "the last decision"), ("touchdown", "the touchdown")):
        lines += [
            "",
            f"## F_k at {what}: moved -> re-planned",
            "",
            "| variant | dmax | alpha | residual mean | sd / sigma | delta / analytic | gap mean "
            "/ neg p99 | targets |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            moved, replan = _columns(r, f"moved_{at}"), _columns(r, f"replan_{at}")
            cols = " | ".join(f"{m} -> {p}" for m, p in zip(moved, replan))
            lines.append(f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {cols} |")
    fixed = [r for r in rows if r["fixed_walked"]]
    if fixed:
        lines += [
            "",
            "## The fixed-timing filter: moved -> re-planned",
            "",
            "| variant | dmax | alpha | trials | unsafe | falls (McNemar p) | placement mm | "
            "residual mean | sd / sigma | gap mean / neg p99 |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in fixed:
            s = r["analytic_sigma_mm"]
            a, b = "fixed_moved", "fixed_replan"
            lines.append(
                f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {r[f'{a}_trials']} | "
                f"{r[f'{a}_unsafe']} -> {r[f'{b}_unsafe']} | {r[f'{a}_falls']} -> "
                f"{r[f'{b}_falls']} ({r[f'{a}_falls_p']:.2g}) | "
                f"{r[f'{a}_placement_median_mm']:.1f} / {r[f'{a}_placement_p95_mm']:.0f} -> "
                f"{r[f'{b}_placement_median_mm']:.1f} / {r[f'{b}_placement_p95_mm']:.0f} | "
                f"{r[f'{a}_residual_mean_mm']:+.1f} -> {r[f'{b}_residual_mean_mm']:+.1f} | "
                f"{r[f'{a}_residual_sd_mm'] / s:.2f}x -> {r[f'{b}_residual_sd_mm'] / s:.2f}x | "
                f"{r[f'{a}_gap_mean_mm']:.1f} / {r[f'{a}_gap_neg_p99_mm']:.0f} -> "
                f"{r[f'{b}_gap_mean_mm']:.1f} / {r[f'{b}_gap_neg_p99_mm']:.0f} |"
            )
    lines += ["", "How each column is made: `experiments/swing_replan.py` (module doc)."]
    return "\n".join(lines)


def figure(out: Path, rows: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415 (the CLI's start-up stays fast without it)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    x = np.arange(len(rows))
    labels = [f"{r['variant']}\n{r['dmax']:g}/{r['alpha']:g}" for r in rows]
    fig, axes = plt.subplots(4, 1, figsize=(max(8, 0.8 * len(rows) + 3), 10.5), sharex=True)
    panels = (
        (axes[0], lambda r, w: r[f"{w}_placement_median_mm"], None, "placement error median, mm"),
        (
            axes[1],
            lambda r, w: r[f"{w}_final_residual_sd_mm"] / r["analytic_sigma_mm"],
            1.2,
            "residual sd / analytic sigma, F_k at the last decision",
        ),
        (
            axes[2],
            lambda r, w: r[f"{w}_touchdown_gap_neg_p99_mm"] / r["analytic_delta_mm"],
            1.0,
            "filter gap's negative p99 / analytic delta, F_k at the touchdown",
        ),
        (axes[3], lambda r, w: r[f"{w}_falls"], None, "falls (of the cell's paired trials)"),
    )
    for ax, value, limit, title in panels:
        for j, (w, label) in enumerate((("moved", "path moved at once"), ("replan", "re-planned"))):
            ax.bar(x + (j - 0.5) * 0.38, [value(r, w) for r in rows], 0.38, label=label)
        if limit is not None:
            ax.axhline(limit, color="k", lw=0.8, ls="--", label=f"issue 17's target ({limit:g}x)")
        ax.set_title(title, fontsize=9)
    axes[0].legend(fontsize=7)
    axes[1].legend(fontsize=7)
    axes[3].set_xticks(x, labels, fontsize=7)
    fig.suptitle("Timing-aware arm: swing path moved at once vs re-planned (paired trials)")
    fig.tight_layout()
    path = out / "swing.png"
    save_figure_atomic(fig, path, dpi=120)
    return path


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.swing_replan", description=__doc__.split("\n")[0]
    )
    p.add_argument("--study", nargs="+", required=True, help="folders robust_timing wrote into")
    p.add_argument("--out", default="results/timing_aware/swing_replan", help="output folder")
    args = p.parse_args(argv)
    found = [c for c in study_cells(args.study, WALKS["replan"]) if (c / WALKS["moved"]).is_dir()]
    rows = sort_cells([r for r in map(cell_row, found) if r is not None])
    if not rows:
        raise UsageError(
            "--study: no cell folder holds finished aware_compensate/ and aware_replan/ trials"
        )
    text = report(rows)
    write_tables(Path(args.out), "swing.csv", rows, text)
    figure(Path(args.out), rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
