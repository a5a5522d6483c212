"""Where the timing-aware arm's residual comes from: its noise budget per cell of a paired study
(issue 17: why its sigma does not transfer), from the folders `experiments.robust_timing` wrote.

    python -m experiments.timing_noise_budget --study runs/study17 [runs/study17_005 ...] \\
        --arm aware_through --out results/timing_aware/noise_budget

Per cell, on the arm's records (testbed.study.timed_record's indexing: commit ``j`` decides step
``j`` and predicts ``h[j + 2]``, the sample at commit ``j + 1``), in mm and as multiples of the
analytic sigma of the push image:

* ``commit``: the residual ``h[j + 2] - h_hat`` of the commit's own prediction, the one the
  statistics and the audit use;
* ``final``: the residual after the step's last decision (``timed_residual_final``): what the
  re-decisions after the commit leave;
* ``final_less_placement``: ``final`` less its least-squares fit on the placement error of that
  step (the landed minus the last commanded footstep, world x and y, and a constant; ``r2``):
  what a model of the swing's tracking error could remove at best, linearly;
* ``sample_error``: ``h(p_hat)`` of commit ``j`` minus ``h`` of the pre-impact COM that it
  predicts: the sample's own error as a measurement of the end of single support;
* ``move``: median distance of the last decision's footstep from the commit's; ``placement``:
  median landed-minus-commanded distance;
* ``lag_slope``, ``lag_r2``: the least-squares ``k`` (and its R^2) of the placement error on the
  footstep move after the commit, ``e = k (u_final - u_cmd) + const`` (both axes, one ``k``): the
  swing's tracking lag when the target moves late;
* ``fixed``: the fixed-timing filter's residual sd in the same cell (its model takes the placed
  footstep, so the placement error is in its filter gap instead).

Writes ``budget.csv``, ``report.md`` (tables first) and ``budget.png``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from experiments.timing_aware_pilot import load_run
from experiments.timing_aware_study import cells, sort_cells, variant, write_tables
from testbed.runner.atomic import save_figure_atomic
from testbed.runner.cli import UsageError, cli_main
from testbed.sim.pushes import analytic_delta_sigma
from testbed.study.scenario import SCENARIO


def _arrays(recs: list[dict]) -> dict:
    """The arm's per-decision arrays, aligned on commit ``j`` and pooled over trials."""
    out = {k: [] for k in ("commit", "final", "placement", "move", "move_vec", "sample_error")}
    for r in recs:
        final = np.asarray(r["timed_residual_final"], dtype=float)
        n = final.size
        out["final"].append(final)
        commit = r.get("timed_residual_commit", r["residual"])  # the record's before the option
        out["commit"].append(np.asarray(commit, dtype=float)[1 : n + 1])
        out["placement"].append(np.asarray(r["timed_placement_error"], dtype=float)[:n])
        u_cmd = np.asarray(r["timed_u_cmd"], dtype=float).reshape(-1, 2)
        u_final = np.asarray(r["timed_u_final"], dtype=float).reshape(-1, 2)
        out["move"].append(np.linalg.norm(u_final - u_cmd, axis=1))
        out["move_vec"].append((u_final - u_cmd)[:n])
        h, pre = np.asarray(r["h"], dtype=float), np.asarray(r["h_pre_impact"], dtype=float)
        m = min(h.size, pre.size) - 1
        out["sample_error"].append(h[1 : m + 1] - pre[1 : m + 1])
    return {k: np.concatenate(v) if v else np.zeros(0) for k, v in out.items()}


def lag_fit(move_vec: np.ndarray, placement: np.ndarray) -> tuple[float, float]:
    """The swing's tracking lag: the least-squares ``k`` of ``placement = k * move + c`` (both
    axes pooled, one ``k``, a constant per axis) over finite (n, 2) rows, and its R^2."""
    ok = np.isfinite(move_vec).all(1) & np.isfinite(placement).all(1)
    mv, place = move_vec[ok], placement[ok]
    both = np.concatenate([mv[:, 0], mv[:, 1]])
    design = np.column_stack([both, np.repeat(np.eye(2), mv.shape[0], axis=0)])
    pe = np.concatenate([place[:, 0], place[:, 1]])
    fit = np.linalg.lstsq(design, pe, rcond=None)[0]
    return float(fit[0]), 1.0 - float((pe - design @ fit).var() / pe.var())


def budget_row(folder: Path, arm: str) -> dict:
    """One cell's noise budget (module doc)."""
    cfg, recs, _ = load_run(folder / arm)
    _, fixed, _ = load_run(folder / "fixed")
    h = SCENARIO.hlip
    sigma = analytic_delta_sigma(cfg["dmax"], h.lam, h.t_ssp).sigma
    a = _arrays(recs)
    ok = np.isfinite(a["final"]) & np.isfinite(a["commit"]) & np.isfinite(a["placement"]).all(1)
    final, commit, place = a["final"][ok], a["commit"][ok], a["placement"][ok]
    design = np.column_stack([place, np.ones(final.size)])
    coef = np.linalg.lstsq(design, final, rcond=None)[0]
    rest = final - design @ coef
    fixed_res = np.concatenate([np.asarray(r["residual"], dtype=float) for r in fixed])
    fixed_res = fixed_res[np.isfinite(fixed_res)]
    se = a["sample_error"][np.isfinite(a["sample_error"])]
    row = {
        "variant": variant(cfg),
        "dmax": cfg["dmax"],
        "alpha": cfg["alpha"],
        "decisions": int(final.size),
        "analytic_sigma_mm": 1e3 * sigma,
    }
    for name, x in (
        ("commit", commit),
        ("final", final),
        ("final_less_placement", rest),
        ("sample_error", se),
        ("fixed", fixed_res),
    ):
        row[f"{name}_mean_mm"] = 1e3 * float(x.mean())
        row[f"{name}_sd_mm"] = 1e3 * float(x.std())
        row[f"{name}_sd_ratio"] = float(x.std()) / sigma
    row["r2_placement"] = 1.0 - float(rest.var() / final.var())
    # The swing's tracking lag: placement error = k * (footstep move after the commit) + const
    row["lag_slope"], row["lag_r2"] = lag_fit(a["move_vec"][ok], place)
    row["move_median_mm"] = 1e3 * float(np.median(a["move"][np.isfinite(a["move"])]))
    row["placement_median_mm"] = 1e3 * float(np.median(np.linalg.norm(place, axis=1)))
    return row


def report(rows: list[dict], arm: str) -> str:
    cols = [
        ("variant", "variant"), ("dmax", "dmax"), ("alpha", "alpha"),
        ("analytic sigma mm", "analytic_sigma_mm"),
        ("commit: sd (x sigma)", "commit"), ("after last decision", "final"),
        ("less placement fit", "final_less_placement"), ("R2 placement", "r2_placement"),
        ("sample error sd (x)", "sample_error"), ("fixed filter", "fixed"),
        ("move mm", "move_median_mm"), ("placement mm", "placement_median_mm"),
        ("placement per unit move", "lag_slope"), ("R2 move", "lag_r2"),
    ]  # fmt: skip

    def cell(r, key):
        if f"{key}_sd_mm" in r:
            return f"{r[f'{key}_sd_mm']:.3g} ({r[f'{key}_sd_ratio']:.2f}x)"
        v = r[key]
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    lines = [
        f"# Noise budget of `{arm}` (residual sd, mm, and its ratio to the analytic sigma)",
        "",
        "| " + " | ".join(c for c, _ in cols) + " |",
        "|" + "---|" * len(cols),
    ]
    lines += ["| " + " | ".join(cell(r, k) for _, k in cols) + " |" for r in rows]
    lines += [
        "",
        "Means (mm): commit / after last decision / fixed filter.",
        "",
        "| variant | dmax | alpha | commit | after last decision | fixed |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | {r['commit_mean_mm']:.3g} | "
        f"{r['final_mean_mm']:.3g} | {r['fixed_mean_mm']:.3g} |"
        for r in rows
    ]
    lines += ["", "How each column is made: `experiments/timing_noise_budget.py` (module doc)."]
    return "\n".join(lines)


def figure(out: Path, rows: list[dict], arm: str) -> Path:
    import matplotlib  # noqa: PLC0415 (the CLI's start-up stays fast without it)

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    keys = [
        ("commit", f"{arm}: commit's prediction"),
        ("final", "after the last decision"),
        ("final_less_placement", "less the placement fit"),
        ("fixed", "fixed-timing filter"),
    ]
    x = np.arange(len(rows))
    width = 0.8 / len(keys)
    fig, ax = plt.subplots(figsize=(max(8, 0.8 * len(rows) + 3), 4))
    for i, (key, label) in enumerate(keys):
        ax.bar(x + (i - 1.5) * width, [r[f"{key}_sd_ratio"] for r in rows], width, label=label)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.axhline(1.2, color="k", lw=0.8, ls="--", label="target 1.2x")
    ax.set_xticks(x, [f"{r['variant']}\n{r['dmax']:g}/{r['alpha']:g}" for r in rows], fontsize=7)
    ax.set_ylabel("residual sd / analytic sigma")
    ax.set_title("Where the residual comes from (paired study cells)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = out / "budget.png"
    save_figure_atomic(fig, path, dpi=120)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.timing_noise_budget")
    p.add_argument(
        "--study", required=True, type=Path, nargs="+", help="folder(s) robust_timing wrote into"
    )
    p.add_argument("--arm", default="aware_through", help="the arm's folder name")
    p.add_argument("--out", required=True, type=Path)
    args = p.parse_args(argv)
    found = [c for study in args.study for c in cells(study, args.arm)]
    if not found:
        names = " ".join(map(str, args.study))
        raise UsageError(f"--study {names}: no cell holds both fixed/ and {args.arm}/ trials")
    rows = sort_cells([budget_row(c, args.arm) for c in found])
    text = report(rows, args.arm)
    write_tables(args.out, "budget.csv", rows, text)
    figure(args.out, rows, args.arm)
    print(text)
    return 0


if __name__ == "__main__":
    cli_main(main)
