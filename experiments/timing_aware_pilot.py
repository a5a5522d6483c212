"""Paired pilot of the timing-aware arm(s) against the fixed-timing filter, from finished runs of
``python -m testbed.run`` with the same seed, cell and number of trials (so trial i has the same
pushes in every run).

    python -m experiments.timing_aware_pilot --fixed runs/fixed --arm aware=runs/aware \\
        [--arm aware_phase=runs/aware_phase] --out results/timing_aware

Per arm (and the fixed filter): unsafe trials on the arm's own event (the sampling instants' h for
the timing-aware arms, the pre-impact h for the fixed filter) and on the pre-impact event for all,
falls (the outcome, competing with unsafe as in testbed.run; also the walks that fell at any
time), McNemar's exact p against the fixed filter (paired on trial index), the residual's mean and
sd beside the analytic sigma of the push image (testbed.sim.pushes.analytic_delta_sigma), the
filter gap's mean and the 99th percentile of its negative part, the median placement error (landed
minus commanded footstep), the filter's footstep change (90th and 99th percentiles), the share of
steps whose nominal footstep is at a limit, the distribution of the chosen remaining time
``r`` and, for arms that re-decide after the commit, how far the step's last footstep and its
measured duration moved from the commit's decision, and with the last decision recorded
(``timed_residual_final``) the residual after it and the share of last decisions with slack. Writes
``pilot.csv``, ``summary.md`` and ``h_steps.png`` (h over steps of one trial in every run).
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from testbed.runner.atomic import replacing, save_figure_atomic, write_text_atomic
from testbed.runner.run_folder import metadata_path, read_metadata, read_trials
from testbed.sim.pushes import analytic_delta_sigma
from testbed.study.scenario import SCENARIO


def load_run(path: Path) -> tuple[dict, list[dict], int]:
    """A finished run folder's trial configuration, its records in trial order and its seed."""
    trials = path / "trials.jsonl"
    meta = read_metadata(metadata_path(trials))
    done = read_trials(trials)
    return meta["config"]["trial"], [done[i] for i in sorted(done)], int(meta["seed"])


def mcnemar(a: np.ndarray, b: np.ndarray) -> float:
    only_a, only_b = int((a & ~b).sum()), int((~a & b).sum())
    return float(binomtest(only_a, only_a + only_b, 0.5).pvalue) if only_a + only_b else 1.0


def _pre_impact_unsafe(rec: dict) -> bool:
    if "first_unsafe_pre_impact" in rec:
        return rec["first_unsafe_pre_impact"] is not None
    return rec["outcome"] == "unsafe"


def _placement(rec: dict) -> np.ndarray:
    if "timed_placement_error" in rec:
        err = np.asarray(rec["timed_placement_error"], dtype=float).reshape(-1, 2)
    else:
        err = np.asarray(rec["u"], dtype=float) - np.asarray(rec["u_cmd"], dtype=float)
    err = np.linalg.norm(err.reshape(-1, 2), axis=1)
    return err[np.isfinite(err)]


STEP_MAX, WIDTHS = 0.35, np.array([0.10, 0.50])  # m, controllers.stepping.GaitConfig's limits


def _footsteps(recs: list[dict]) -> tuple[np.ndarray, np.ndarray]:
    """The nominal (HLIP law) and commanded footsteps of every step (n, 2), m."""
    if "timed_u_nom" in recs[0]:
        keys, first = ("timed_u_nom", "timed_u_cmd"), 0
    else:  # u_0 is the start-up's (none)
        keys, first = ("u_nom", "u_cmd"), 1
    return tuple(
        np.concatenate([np.asarray(r[k], dtype=float).reshape(-1, 2)[first:] for r in recs])
        for k in keys
    )


def summarize(name: str, recs: list[dict], fixed: list[dict], sigma: float) -> dict:
    own = np.array([r["outcome"] == "unsafe" for r in recs])
    pre = np.array([_pre_impact_unsafe(r) for r in recs])
    fall = np.array([r["outcome"] == "fall" for r in recs])  # falls competing with unsafe
    fell = np.array([r["walk_outcome"] == "fall" for r in recs])  # at any time, also after it
    f_own = np.array([r["outcome"] == "unsafe" for r in fixed])
    f_pre = np.array([_pre_impact_unsafe(r) for r in fixed])
    f_fall = np.array([r["outcome"] == "fall" for r in fixed])
    res = np.concatenate([np.asarray(r["residual"], dtype=float) for r in recs])
    gap = np.concatenate([np.asarray(r["filter_gap"], dtype=float) for r in recs])
    place = np.concatenate([_placement(r) for r in recs])
    u_nom, u_cmd = _footsteps(recs)
    change = np.linalg.norm(u_cmd - u_nom, axis=1)
    at_limit = (np.abs(np.abs(u_nom[:, 0]) - STEP_MAX) < 1e-6) | np.any(
        np.abs(np.abs(u_nom[:, 1:2]) - WIDTHS) < 1e-6, axis=1
    )
    row = {
        "arm": name,
        "trials": len(recs),
        "unsafe_own_event": int(own.sum()),
        "unsafe_pre_impact": int(pre.sum()),
        "falls": int(fall.sum()),
        "fell_any_time": int(fell.sum()),
        "mcnemar_p_unsafe_own": mcnemar(own, f_own),
        "mcnemar_p_unsafe_pre_impact": mcnemar(pre, f_pre),
        "mcnemar_p_falls": mcnemar(fall, f_fall),
        "steps": int(res.size),
        "residual_mean_mm": 1e3 * float(res.mean()),
        "residual_sd_mm": 1e3 * float(res.std(ddof=1)),
        "analytic_sigma_mm": 1e3 * sigma,
        "filter_gap_mean_mm": 1e3 * float(gap.mean()),
        "filter_gap_neg_p99_mm": 1e3 * float(np.percentile(np.maximum(-gap, 0.0), 99)),
        "placement_error_median_mm": 1e3 * float(np.median(place)) if place.size else np.nan,
        "footstep_change_p90_mm": 1e3 * float(np.percentile(change, 90)),
        "footstep_change_p99_mm": 1e3 * float(np.percentile(change, 99)),
        "nominal_footstep_at_limit_share": float(at_limit.mean()),
        "steps_to_end_median": float(np.median([r["steps_completed"] for r in recs])),
    }
    if "timed_r" in recs[0]:
        r = np.concatenate([np.asarray(x["timed_r"], dtype=float) for x in recs])
        r_nom = np.concatenate([np.asarray(x["timed_r_nom"], dtype=float) for x in recs])
        elapsed = np.concatenate([np.asarray(x["timed_elapsed"], dtype=float) for x in recs])
        q = np.percentile(r, [5, 25, 50, 75, 95])
        row.update(
            {
                "r_p05_p25_p50_p75_p95_s": " ".join(f"{v:.3f}" for v in q),
                "r_below_nominal_share": float(np.mean(r < r_nom - 1e-9)),
                "r_above_nominal_share": float(np.mean(r > r_nom + 1e-9)),
                "commit_elapsed_median_s": float(np.median(elapsed)),
            }
        )
    if "timed_u_final" in recs[0]:
        moved = np.concatenate([_redecided(x) for x in recs])
        planned = np.concatenate(
            [np.asarray(x["timed_elapsed"]) + np.asarray(x["timed_r"]) for x in recs]
        )
        took = np.concatenate([np.asarray(x["timed_step_duration"], dtype=float) for x in recs])
        ok = np.isfinite(took)
        row.update(
            {
                "redecided_footstep_share": float(np.mean(moved > 1e-9)),
                "redecision_change_p50_p90_mm": " ".join(
                    f"{1e3 * v:.1f}" for v in np.percentile(moved, [50, 90])
                ),
                "duration_minus_commit_p05_p50_p95_s": " ".join(
                    f"{v:.3f}" for v in np.percentile(took[ok] - planned[ok], [5, 50, 95])
                ),
            }
        )
    if "timed_residual_final" in recs[0]:
        fin = np.concatenate([np.asarray(x["timed_residual_final"], dtype=float) for x in recs])
        slack = np.concatenate([np.asarray(x["timed_slack_final"], dtype=float) for x in recs])
        row.update(
            {
                "residual_final_mean_mm": 1e3 * float(fin.mean()),
                "residual_final_sd_mm": 1e3 * float(fin.std(ddof=1)),
                "slack_final_share": float(np.mean(slack > 0)),
            }
        )
    return row


def _redecided(rec: dict) -> np.ndarray:
    """How far the step's last footstep is from the commit's (m), per commit."""
    final = np.asarray(rec["timed_u_final"], dtype=float).reshape(-1, 2)
    return np.linalg.norm(
        final - np.asarray(rec["timed_u_cmd"], dtype=float).reshape(-1, 2), axis=1
    )


def figure(out: Path, runs: dict, trial: int) -> Path:
    # lazy: matplotlib adds ~0.35 s to this CLI's bad-input exit
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(7, 4))
    for name, recs in runs.items():
        rec = recs[trial]
        h = np.asarray(rec["h"], dtype=float)
        ax.plot(np.arange(h.size), h, label=f"{name}: h ({rec['outcome']})")
        if "h_pre_impact" in rec:
            hp = np.asarray(rec["h_pre_impact"], dtype=float)
            ax.plot(np.arange(hp.size), hp, "--", label=f"{name}: pre-impact h")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xlabel("sample k (commits for the timing-aware arms, impacts for fixed)")
    ax.set_ylabel("h (m)")
    ax.set_title(f"trial {trial}: h over steps, same pushes")
    ax.legend(fontsize=7)
    path = out / "h_steps.png"
    save_figure_atomic(fig, path, dpi=110)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.timing_aware_pilot")
    p.add_argument("--fixed", required=True, type=Path, help="run folder of the fixed filter")
    p.add_argument("--arm", action="append", required=True, help="NAME=RUN_FOLDER (repeatable)")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--trial", type=int, default=0, help="trial drawn in h_steps.png")
    args = p.parse_args(argv)
    cfg_fixed, fixed, _ = load_run(args.fixed)
    runs = {"fixed": fixed}
    for spec in args.arm:
        name, _, folder = spec.partition("=")
        cfg, recs, _ = load_run(Path(folder))
        same = {k: cfg[k] for k in ("dmax", "alpha", "model", "steps")}
        if same != {k: cfg_fixed[k] for k in same} or len(recs) != len(fixed):
            print(f"error: {folder} is not the fixed run's cell or trial count", file=sys.stderr)
            return 2
        runs[name] = recs
    h = SCENARIO.hlip
    sigma = analytic_delta_sigma(cfg_fixed["dmax"], h.lam, h.t_ssp).sigma
    rows = [summarize(name, recs, fixed, sigma) for name, recs in runs.items()]
    args.out.mkdir(parents=True, exist_ok=True)
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with replacing(args.out / "pilot.csv") as tmp, open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, keys)
        w.writeheader()
        w.writerows(rows)
    lines = [
        f"# Timing-aware pilot: {cfg_fixed['model']}, dmax {cfg_fixed['dmax']:g}, alpha "
        f"{cfg_fixed['alpha']:g}, {len(fixed)} paired trials, K {cfg_fixed['steps']}",
        "",
        "| " + " | ".join(keys) + " |",
        "|" + "---|" * len(keys),
    ]
    for r in rows:
        cells = [f"{r[k]:.4g}" if isinstance(r.get(k), float) else str(r.get(k, "")) for k in keys]
        lines.append("| " + " | ".join(cells) + " |")
    write_text_atomic(args.out / "summary.md", "\n".join(lines) + "\n")
    figure(args.out, runs, args.trial)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
