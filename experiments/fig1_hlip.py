"""Figure 1: HLIP obstacle avoidance with the DTCBF filter, Monte-Carlo failure rate vs \
Freedman's bound.

    python -m experiments.fig1_hlip --out DIR --trials N [--dist box|ball|truncnorm]
                                    [--legacy-matrix] [--seed S]

Staged: the dmax x alpha grid is simulated (testbed.reduced.model) and written to ``DIR/fig1.csv``
(one row per cell at K = 75), ``DIR/fig1_curves.csv`` (per-step curves) and ``DIR/fig1_paths.npz``
(COM paths of the first 100 trials per cell); ``DIR/fig1.png`` is then drawn from those files alone.
``--legacy-matrix`` runs the paper code's (buggy) HLIP matrices to reproduce its published numbers.
"""

from __future__ import annotations

import csv
import time
from pathlib import Path

import numpy as np

from testbed.reduced import model as reduced
from testbed.reduced.disturbances import DISTRIBUTIONS
from testbed.runner.atomic import replacing, save_figure_atomic
from testbed.runner.cli import ArgumentParser, check_out_dir, check_seed, check_trials

SUMMARY_COLUMNS = (
    "alpha",
    "dmax",
    "K",
    "trials",
    "failures",
    "failure_rate",
    "ci_low",
    "ci_high",
    "bound",
)
CURVE_COLUMNS = (
    "alpha",
    "dmax",
    "k",
    "t",
    "failures",
    "failure_rate",
    "ci_low",
    "ci_high",
    "bound",
)
N_PATHS = 100  # COM paths per cell in the figure


def run(out: Path, trials: int, dist: str, legacy: bool, seed: int) -> dict:
    """Simulates the grid and writes the CSV and path files; returns the results by (alpha,
    dmax)."""
    out.mkdir(parents=True, exist_ok=True)
    scenario = reduced.Scenario()
    grid = reduced.run_grid(
        scenario, reduced.ALPHAS, reduced.DMAXS, trials, dist, seed, legacy, N_PATHS
    )
    with (
        replacing(out / "fig1.csv") as t_sum,
        replacing(out / "fig1_curves.csv") as t_cur,
        open(t_sum, "w", newline="") as f_sum,
        open(t_cur, "w", newline="") as f_cur,
    ):
        summary, curves = csv.writer(f_sum), csv.writer(f_cur)
        summary.writerow(SUMMARY_COLUMNS)
        curves.writerow(CURVE_COLUMNS)
        for (alpha, dmax), res in grid.items():
            low, high = res.ci()
            bound, rate = res.bound(), res.failure_rate()
            kk = res.steps
            summary.writerow(
                [
                    alpha,
                    dmax,
                    kk,
                    res.trials,
                    int(res.failures[kk]),
                    f"{rate[kk]:.6g}",
                    f"{low[kk]:.6g}",
                    f"{high[kk]:.6g}",
                    f"{bound[kk]:.6g}",
                ]
            )
            for k in range(kk + 1):
                curves.writerow(
                    [
                        alpha,
                        dmax,
                        k,
                        f"{k * scenario.hlip.t_ssp:.4f}",
                        int(res.failures[k]),
                        f"{rate[k]:.6g}",
                        f"{low[k]:.6g}",
                        f"{high[k]:.6g}",
                        f"{bound[k]:.6g}",
                    ]
                )
    np.savez_compressed(
        out / "fig1_paths.npz",
        alphas=np.array(reduced.ALPHAS),
        dmaxs=np.array(reduced.DMAXS),
        paths=np.stack(
            [np.stack([grid[(a, d)].paths for d in reduced.DMAXS]) for a in reduced.ALPHAS]
        ),
        obstacle=np.array([*scenario.obstacle_center, scenario.obstacle_radius]),
        meta=np.array([dist, "legacy" if legacy else "exact", str(trials), str(seed)]),
    )
    return grid


def _read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def plot(out: Path) -> Path:
    """Draws ``fig1.png`` from the files `run` wrote."""
    # lazy: matplotlib adds ~0.35 s to this CLI's bad-input exit
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.lines  # noqa: PLC0415
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.patches import Circle  # noqa: PLC0415

    saved = np.load(out / "fig1_paths.npz")
    alphas, dmaxs, paths, obstacle = (
        saved["alphas"],
        saved["dmaxs"],
        saved["paths"],
        saved["obstacle"],
    )
    dist, model, trials, _ = saved["meta"]
    curves = _read_csv(out / "fig1_curves.csv")
    colors = plt.cm.viridis(np.linspace(0.0, 0.85, len(dmaxs)))

    fig, axes = plt.subplots(
        len(alphas), 2, figsize=(11, 3.6 * len(alphas)), gridspec_kw={"width_ratios": [1, 1.5]}
    )
    for i, alpha in enumerate(alphas):
        ax_p, ax_r = axes[i]
        for j in reversed(range(len(dmaxs))):  # small disturbances on top
            for path in paths[i, j]:
                ax_p.plot(path[:, 0], path[:, 1], color=colors[j], lw=0.5, alpha=0.35)
        top = 0.0
        for j, dmax in enumerate(dmaxs):
            rows = [r for r in curves if r["alpha"] == alpha and r["dmax"] == dmax]
            t = np.array([r["t"] for r in rows])
            ax_r.fill_between(
                t,
                [r["ci_low"] for r in rows],
                [r["ci_high"] for r in rows],
                color=colors[j],
                alpha=0.25,
                lw=0,
            )
            ax_r.plot(
                t,
                [r["failure_rate"] for r in rows],
                color=colors[j],
                lw=1.8,
                label=f"MC, $d_{{max}}$={dmax:g}",
            )
            ax_r.plot(t, [r["bound"] for r in rows], color=colors[j], lw=1.5, ls="--")
            top = max(top, max(r["bound"] for r in rows), max(r["ci_high"] for r in rows))
        ax_p.add_patch(Circle(obstacle[:2], obstacle[2], color="0.3", alpha=0.45, lw=0))
        ax_p.plot(0, 0, "k*", ms=9)
        ax_p.set_aspect("equal")
        ax_p.set_xlim(-0.7, 2.6)
        ax_p.set_ylim(-0.4, 2.6)
        ax_p.set_ylabel("y (m)")
        ax_p.set_title(rf"COM paths, $\alpha$ = {alpha:g} ({N_PATHS} per $d_{{max}}$)", fontsize=10)
        top = min(1.0, 1.1 * top) if top > 0 else 1.0
        ax_r.set_ylim(-0.02 * top, 1.02 * top)
        ax_r.set_xlim(0, t[-1])
        ax_r.set_ylabel("P(unsafe by t)")
        ax_r.set_title(
            rf"$\alpha$ = {alpha:g}: failure rate (solid, 95% CP band) vs Freedman bound (dashed)",
            fontsize=10,
        )
        ax_r.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("x (m)")
    axes[-1, 1].set_xlabel("time (s)")
    handles, _ = axes[0, 1].get_legend_handles_labels()
    handles.append(
        matplotlib.lines.Line2D([], [], color="k", ls="--", label="Freedman bound (Thm. 3)")
    )
    axes[0, 1].legend(handles=handles, fontsize=8, loc="upper left")
    fig.suptitle(
        f"HLIP + DTCBF obstacle avoidance: {model} model, {dist} disturbance, {trials} trials per "
        "cell"
    )
    fig.tight_layout()
    png = out / "fig1.png"
    save_figure_atomic(fig, png, dpi=110)
    return png


def _positive_int(parser, value: int, name: str) -> int:
    if value < 1:
        parser.error(f"{name} must be >= 1, got {value}")
    return value


def main(argv=None) -> int:
    parser = ArgumentParser(
        prog="python -m experiments.fig1_hlip", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument(
        "--trials",
        type=int,
        default=reduced.FIGURE1_TRIALS,
        help="Monte-Carlo trials per cell (>= 1)",
    )
    parser.add_argument(
        "--dist",
        default="box",
        choices=DISTRIBUTIONS,
        help="disturbance distribution (default: box, as the paper's code)",
    )
    parser.add_argument(
        "--legacy-matrix",
        action="store_true",
        help="use the paper code's buggy HLIP matrices (reproduces its published numbers)",
    )
    parser.add_argument("--seed", type=int, default=0, help="root of the numpy SeedSequence")
    args = parser.parse_args(argv)
    _positive_int(parser, args.trials, "--trials")
    check_trials(args.trials)
    check_seed(args.seed)
    check_out_dir(args.out)

    t0 = time.perf_counter()
    grid = run(args.out, args.trials, args.dist, args.legacy_matrix, args.seed)
    elapsed = time.perf_counter() - t0
    model = "legacy (paper code) matrix" if args.legacy_matrix else "exact HLIP"
    print(f"fig1: {model}, {args.dist} disturbance, {args.trials} trials per cell, {elapsed:.2f} s")
    print(f"{'alpha':>6} {'dmax':>6} {'failure rate':>13} {'95% CI':>19} {'Freedman bound':>15}")
    for (alpha, dmax), res in grid.items():
        low, high = res.ci()
        print(
            f"{alpha:6g} {dmax:6g} {res.failure_rate()[-1]:13.4f}   [{low[-1]:.4f}, "
            f"{high[-1]:.4f}] {res.bound()[-1]:15.4g}"
        )
    print(f"wrote {plot(args.out)}")
    return 0


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
