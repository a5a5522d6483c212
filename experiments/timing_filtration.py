"""The timing-aware arm's statistics under its two filtrations, from the stored study trials
(docs/timing-aware.md, "The filtration at the last decision").

    python -m experiments.timing_filtration --study runs/study17 runs/study17_005 \\
        --out results/timing_aware/filtration

``aware_final`` walks exactly as ``aware_through`` (the same trials, pushes and decisions); only
``h_hat``, the residuals, the filter gap and the audit differ. For every cell folder of the studies
holding ``aware_through/`` trials, its records are re-expressed with ``F_k`` at each step's last
decision (`as_final`: ``h_hat = [h_hat[0]] + timed_h_hat_final``) and both versions are aggregated
as ``python -m testbed.run`` does (`testbed.study.compare.aggregate`): residual mean and sd, the
estimated delta's upper limit, the filter gap (mean, 99th percentile of its negative part), the
any-audit floor of the certificate and the plug-in bound. The audit cannot be re-expressed (its
states were saved at the commits), so the certificate of the re-expressed records is not computed.
Where a cell also has an ``aware_final/`` folder (walked with its own audit at the last decisions),
its records are checked equal to the re-expressed ones (``h``, ``h_hat``, residual, gap) and its
audit's share of states with ``E[h'|x] < alpha h - c`` is added. Where a cell has an
``aware_compensate/`` folder (re-decisions against the unshifted row, ``F_k`` at the last decision:
a different walk on the same trials' pushes) or an ``aware_touchdown/`` one (the same walk as
``aware_compensate``, ``F_k`` at each impact; checked), their statistics are added beside. Writes
``filtration.csv``, ``report.md`` (the table first) and ``filtration.png`` (residual sd and the
estimated delta over their analytic values, per cell and version).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from experiments.timing_aware_pilot import load_run
from experiments.timing_aware_study import sort_cells, study_cells, variant, write_tables
from testbed.runner.atomic import save_figure_atomic
from testbed.runner.cli import ArgumentParser, UsageError, cli_main
from testbed.sim.pushes import analytic_delta_sigma
from testbed.study.compare import aggregate
from testbed.study.scenario import SCENARIO
from testbed.study.trial import TrialConfig

ARM, FINAL = "aware_through", "aware_final"
WALKED = {  # versions walked by their own arm: (folder, what F_k is)
    "compensate": ("aware_compensate", "compensating re-decisions, F_k at the last decision"),
    "touchdown": ("aware_touchdown", "compensating re-decisions, F_k at the touchdown"),
}
VERSIONS = ("commit", "final", *WALKED)
SAME = ("h", "h_hat", "residual", "filter_gap")  # what the two arms' records must share


def as_final(record: dict, alpha: float, at: str = "final") -> dict:
    """``record`` (a timing-aware trial) with ``F_k`` at each step's last decision (``at``
    "final") or at its impact ("touchdown"): ``h_hat``, ``residual`` and ``filter_gap`` from
    ``timed_h_hat_final`` (or ``timed_h_hat_touchdown``), and no audit (its states are the
    record's own filtration's)."""
    h = np.asarray(record["h"], dtype=float)
    h_hat = np.concatenate([np.asarray(record["h_hat"], float)[:1], record[f"timed_h_hat_{at}"]])
    return {
        **record,
        "h_hat": h_hat,
        "residual": h[1:] - h_hat,
        "filter_gap": h_hat - alpha * h[: h_hat.size],
        "audit": [],
        "audit_draws": [],
    }


def _stats(recs: list[dict], config: TrialConfig, seed: int) -> dict:
    res = aggregate(recs, config, seed=seed)["results"]
    resid = np.concatenate([np.asarray(r["residual"], dtype=float) for r in recs])
    gap = np.concatenate([np.asarray(r["filter_gap"], dtype=float) for r in recs])
    resid, gap = resid[np.isfinite(resid)], gap[np.isfinite(gap)]
    return {
        "residual_mean_mm": 1e3 * float(resid.mean()),
        "residual_sd_mm": 1e3 * float(resid.std(ddof=1)),
        "delta_upper_mm": 1e3 * res["delta_upper"],
        "gap_mean_mm": 1e3 * float(gap.mean()),
        "gap_neg_p99_mm": 1e3 * float(np.percentile(np.maximum(-gap, 0.0), 99)),
        "any_audit": res["certificate"]["any_audit"],
        "certificate_rules": res["certificate"]["rules"],  # the deficit rules it had
        "bound_plugin": res["bound_plugin"],
        "verdict_plugin": res["verdicts"]["plugin"]["verdict"],
        "audit_below_c_share": res["audit"].get("frac_mean_violated_with_c", np.nan),
        "bound_certified": res["bound_certified"],
        "verdict_certified": res["verdicts"]["certified"]["verdict"],
    }


def cell_row(folder: Path) -> dict:
    """One cell: the arm under the commit's and the last decision's filtration."""
    cfg, recs, seed = load_run(folder / ARM)
    config = TrialConfig.from_stored(cfg)
    final = [as_final(r, config.alpha) for r in recs]
    h = SCENARIO.hlip
    an = analytic_delta_sigma(cfg["dmax"], h.lam, h.t_ssp)
    row = {"variant": variant(cfg), "dmax": cfg["dmax"], "alpha": cfg["alpha"], "trials": len(recs)}
    row["analytic_sigma_mm"], row["analytic_delta_mm"] = 1e3 * an.sigma, 1e3 * an.delta
    for name, rs in (("commit", recs), ("final", final)):
        row.update({f"{name}_{k}": v for k, v in _stats(rs, config, seed).items()})
    row["through_falls"] = sum(r["outcome"] == "fall" for r in recs)
    row["through_unsafe"] = sum(r["outcome"] == "unsafe" for r in recs)
    row["final_walked"] = (folder / FINAL / "trials.jsonl").is_file()
    if row["final_walked"]:
        cfg_w, walked, seed_w = load_run(folder / FINAL)
        if len(walked) != len(recs) or seed_w != seed:
            raise UsageError(f"{folder}: {FINAL} is not {ARM}'s trials")
        for a, b in zip(walked, final):
            for key in SAME:
                if not np.array_equal(np.asarray(a[key], float), b[key], equal_nan=True):
                    raise UsageError(f"{folder}: trial {a['trial']}'s {key} differs from {ARM}'s")
        walked_stats = _stats(walked, TrialConfig.from_stored(cfg_w), seed_w)
        for k in ("audit_below_c_share", "bound_certified", "verdict_certified"):
            row[f"final_{k}"] = walked_stats[k]
    walks = {}
    for name, (arm, _) in WALKED.items():
        row[f"{name}_walked"] = (folder / arm / "trials.jsonl").is_file()
        if not row[f"{name}_walked"]:
            continue
        cfg_w, walked, seed_w = load_run(folder / arm)
        if seed_w != seed:
            raise UsageError(f"{folder}: {arm} does not have {ARM}'s trials (seed)")
        if len(walked) != len(recs):  # still running: left out, and said
            print(
                f"{folder}: {arm} has {len(walked)} of {len(recs)} trials, left out",
                file=sys.stderr,
            )
            row[f"{name}_walked"] = False
            continue
        walks[name] = walked
        row.update(
            {
                f"{name}_{k}": v
                for k, v in _stats(walked, TrialConfig.from_stored(cfg_w), seed_w).items()
            }
        )
        row[f"{name}_falls"] = sum(r["outcome"] == "fall" for r in walked)
        row[f"{name}_unsafe"] = sum(r["outcome"] == "unsafe" for r in walked)
    if len(walks) == 2:  # aware_touchdown walks as aware_compensate: the same h
        check_same_walk(folder, walks["compensate"], walks["touchdown"])
    return row


def check_same_walk(folder: Path, recs: list[dict], other: list[dict]) -> None:
    """Two arms' records of one walk (differing only in ``F_k``): the same ``h`` in every trial,
    else a one-line error."""
    for a, b in zip(recs, other):
        if not np.array_equal(np.asarray(a["h"], float), np.asarray(b["h"], float)):
            raise UsageError(f"{folder}: trial {a['trial']}'s walk differs between the arms")


def _targets(r: dict, name: str) -> str:
    sd_ok = r[f"{name}_residual_sd_mm"] <= 1.2 * r["analytic_sigma_mm"]
    mean_ok = abs(r[f"{name}_residual_mean_mm"]) <= 1.5
    gap_ok = r[f"{name}_gap_mean_mm"] >= 0 and r[f"{name}_gap_neg_p99_mm"] <= r["analytic_delta_mm"]
    return "/".join("yes" if ok else "no" for ok in (mean_ok, sd_ok, gap_ok))


def _num(v) -> float:
    return np.nan if v is None or v == "" else float(v)


def figure(out: Path, rows: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415 (the CLI's start-up stays fast without it)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    labels = [f"{r['variant']}\n{r['dmax']:g}/{r['alpha']:g}" for r in rows]
    x = np.arange(len(rows))
    fig, axes = plt.subplots(2, 1, figsize=(max(8, 0.7 * len(rows) + 3), 6.5), sharex=True)
    names = {"commit": "F_k at the commit", "final": "F_k at the last decision",
             "compensate": "aware_compensate", "touchdown": "aware_touchdown"}  # fmt: skip
    for ax, key, ref, limit, title in (
        (axes[0], "residual_sd_mm", "analytic_sigma_mm", 1.2, "residual sd / analytic sigma"),
        (axes[1], "delta_upper_mm", "analytic_delta_mm", 2.0, "estimated delta / analytic delta"),
    ):
        for j, v in enumerate(VERSIONS):
            vals = [_num(r.get(f"{v}_{key}")) / r[ref] for r in rows]
            ax.bar(x + (j - 1.5) * 0.2, vals, 0.2, label=names[v])
        ax.axhline(limit, color="k", lw=0.8, ls="--", label=f"issue 17's target ({limit:g}x)")
        ax.set_title(title)
        ax.set_ylim(0, 1.35 * ax.get_ylim()[1])  # room for the legend above the bars
    axes[0].legend(fontsize=7, ncol=4, loc="upper center")
    axes[1].set_xticks(x, labels, fontsize=7)
    fig.tight_layout()
    path = out / "filtration.png"
    save_figure_atomic(fig, path, dpi=120)
    return path


def report(rows: list[dict]) -> str:
    lines = [
        "# The timing-aware arm under its two filtrations",
        "",
        "`aware_through`'s stored trials, with `F_k` at the commit (as recorded) and at each "
        "step's last decision (`aware_final`: the same walk). Residual and gap in mm; sd as a "
        "multiple of "
        "the analytic sigma; delta: the estimated delta's upper limit over the analytic delta; "
        "targets: residual mean within +-1.5 mm / sd within 1.2x / gap mean >= 0 and its negative "
        "part's p99 within the analytic delta. The audit of `F_k` at the last decision needs its "
        "own walk (`aware_final` folders: its share of states with E[h'|x] < alpha h - c).",
        "",
        "| variant | dmax | alpha | residual mean: commit / final | sd: commit / final | delta: "
        "commit / final | gap mean / neg p99: commit | final | targets: commit | final | "
        "any-audit floor: commit / final | plug-in: commit / final | audit share, final |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        s, d = r["analytic_sigma_mm"], r["analytic_delta_mm"]
        audit = f"{r['final_audit_below_c_share']:.3f}" if r["final_walked"] else "-"
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | "
            f"{r['commit_residual_mean_mm']:.2f} / {r['final_residual_mean_mm']:.2f} | "
            f"{r['commit_residual_sd_mm'] / s:.2f}x / {r['final_residual_sd_mm'] / s:.2f}x | "
            f"{r['commit_delta_upper_mm'] / d:.1f}x / {r['final_delta_upper_mm'] / d:.1f}x | "
            f"{r['commit_gap_mean_mm']:.1f} / {r['commit_gap_neg_p99_mm']:.1f} | "
            f"{r['final_gap_mean_mm']:.1f} / {r['final_gap_neg_p99_mm']:.1f} | "
            f"{_targets(r, 'commit')} | {_targets(r, 'final')} | "
            f"{r['commit_any_audit']:.3g} / {r['final_any_audit']:.3g} | "
            f"{r['commit_bound_plugin']:.3g} ({r['commit_verdict_plugin']}) / "
            f"{r['final_bound_plugin']:.3g} ({r['final_verdict_plugin']}) | {audit} |"
        )
    for name, (arm, what) in WALKED.items():
        walked = [r for r in rows if r[f"{name}_walked"]]
        if not walked:
            continue
        lines += [
            "",
            f"## {arm} ({what})",
            "",
            "Its own walk on the same trials' pushes; the same columns, and its own audit.",
            "",
            f"| variant | dmax | alpha | unsafe / falls: through -> {name} | residual mean | sd "
            "| delta | gap mean / neg p99 | targets | any-audit floor | plug-in | audit share |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in walked:
            s, d = r["analytic_sigma_mm"], r["analytic_delta_mm"]
            lines.append(
                f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | "
                f"{r['through_unsafe']} / {r['through_falls']} -> "
                f"{r[f'{name}_unsafe']} / {r[f'{name}_falls']} | "
                f"{r[f'{name}_residual_mean_mm']:.2f} | "
                f"{r[f'{name}_residual_sd_mm'] / s:.2f}x | "
                f"{r[f'{name}_delta_upper_mm'] / d:.1f}x | "
                f"{r[f'{name}_gap_mean_mm']:.1f} / {r[f'{name}_gap_neg_p99_mm']:.1f} | "
                f"{_targets(r, name)} | {r[f'{name}_any_audit']:.3g} | "
                f"{r[f'{name}_bound_plugin']:.3g} ({r[f'{name}_verdict_plugin']}) | "
                f"{r[f'{name}_audit_below_c_share']:.3f} |"
            )
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.timing_filtration", description=__doc__.split("\n")[0]
    )
    p.add_argument("--study", nargs="+", required=True, help="folders robust_timing wrote into")
    p.add_argument("--out", default="results/timing_aware/filtration", help="output folder")
    args = p.parse_args(argv)
    folders = study_cells(args.study, ARM)
    if not folders:
        raise UsageError(f"--study: no cell folder holds {ARM}/ and fixed/ trials")
    rows = sort_cells([cell_row(f) for f in folders])
    keys = list(dict.fromkeys(k for r in rows for k in r))  # every row: the same columns
    rows = [{k: r.get(k, "") for k in keys} for r in rows]
    text = report(rows)
    write_tables(Path(args.out), "filtration.csv", rows, text)
    figure(Path(args.out), rows)
    print(text)
    return 0


if __name__ == "__main__":
    cli_main(main)
