"""Figures of a run, drawn from the saved files only: ``summary.png`` and ``paths.png``.

python -m testbed.study.plots RUN_DIR    # from RUN_DIR/results.json, curves.npz, trials.jsonl
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from testbed.runner.atomic import replacing
from testbed.runner.cli import ArgumentParser, UsageError
from testbed.runner.run_folder import read_trials
from testbed.study.scenario import SCENARIO

_FULL, _RED, _EST, _AN = "tab:blue", "tab:orange", "tab:red", "tab:green"


def verdict_banner(results: dict) -> str:
    """One line: the headline verdict, then the verdict of each other bound."""
    v = results.get("verdicts", {})

    def one(kind):
        x = v.get(kind)
        return "not computed" if x is None else f"{x['verdict']} ({x['bound']:.3g})"

    return (
        f"VERDICT: certified bound {one('certified')}  |  analytic {one('analytic')}  |  "
        f"plug-in {one('plugin')}  |  unsafe {results['unsafe']}/{results['trials']}"
    )


def summary_figure(results: dict, curves: dict, records: list[dict], path) -> None:
    """Failure probability vs step k (left) and h(x_k) of every trial (right)."""
    k = curves["k"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 4.8), constrained_layout=True)
    ax.fill_between(
        k,
        curves["full_low"],
        curves["full_high"],
        step="post",
        color=_FULL,
        alpha=0.2,
        label=f"full body, {results['level']:.0%} Clopper-Pearson",
    )
    ax.step(
        k,
        curves["full_failure"],
        where="post",
        color=_FULL,
        lw=2,
        label=f"full body ({results['trials']} trials)",
    )
    if np.any(curves["falls"] > 0):
        ax.step(
            k,
            curves["falls"],
            where="post",
            color="0.4",
            lw=1,
            ls=":",
            label="full body: fell (not unsafe)",
        )
    ax.step(
        k,
        curves["reduced_same"],
        where="post",
        color=_RED,
        lw=1.5,
        ls="--",
        label="reduced-order HLIP, same pushes",
    )
    if "reduced_fresh" in curves:
        ax.step(
            k,
            curves["reduced_fresh"],
            where="post",
            color=_RED,
            lw=1,
            label=f"reduced-order HLIP, {results.get('reduced_fresh_trials', 0)} fresh pushes",
        )
    delta_est = results["delta_upper"] if "delta_upper" in results else results["delta_hat"]
    ax.plot(
        k,
        curves["bound_plugin"],
        color=_EST,
        lw=1.5,
        ls="--",
        label=f"plug-in (heuristic), $\\delta$={delta_est:.3g}, "
        f"$\\sigma$={results.get('sigma_upper', float('nan')):.3g}, "
        f"c={results.get('c', float('nan')):.2g}",
    )
    cert = results.get("bound_certified", float("nan"))
    if np.isfinite(cert):
        ax.plot(
            [k[-1]],
            [cert],
            marker="D",
            ms=9,
            color="k",
            ls="none",
            zorder=5,
            label=f"certified at K: {cert:.3g} ({results['level']:.0%} confidence)",
        )
    ax.plot(
        k,
        curves["bound_analytic"],
        color=_AN,
        lw=2,
        ls="-.",
        label=f"Freedman, analytic $\\delta$={results['delta_analytic']:.3g}, "
        f"$\\sigma$={results['sigma_analytic']:.3g}, c=0",
    )
    ax.set_yscale("symlog", linthresh=1e-5)  # linear below 1e-5 (zero is drawn)
    ax.set_ylim(0, 1.05)
    ax.set_xlim(0, k[-1])
    ax.set_xlabel("step k")
    ax.set_ylabel(r"P(unsafe at some $k' \leq k$)")
    ax.set_title(
        f"dmax = {results['dmax']:g} m/s, alpha = {results['alpha']:g}, K = {results['K']}: "
        f"unsafe {results['unsafe']}, falls {results['falls']}, diverged {results['diverged']}",
        fontsize=9,
    )
    fig.suptitle(verdict_banner(results), fontsize=12, fontweight="bold")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper left")

    for r in records:
        h = np.asarray(r["h"], dtype=float)
        color = {"unsafe": "tab:red", "fall": "0.5", "diverged": "tab:purple"}.get(
            r["outcome"], _FULL
        )
        bx.plot(np.arange(len(h)), h, color=color, lw=0.8, alpha=0.7)
        if r["outcome"] in ("fall", "diverged"):
            bx.plot(len(h) - 1, h[-1], "x", color=color)
    red_h = np.asarray(curves.get("reduced_h", np.zeros((0, len(k)))))
    for i, h in enumerate(red_h[:50]):
        bx.plot(
            k,
            h,
            color=_RED,
            lw=0.6,
            alpha=0.5,
            label="reduced order (same pushes)" if i == 0 else None,
        )
    a, h0 = results["alpha"], results["h0"]
    bx.plot(k, a**k * h0, "k--", lw=1, label=r"$\alpha^k h_0$")
    bx.axhline(0, color="k", lw=0.8)
    bx.plot([], [], color=_FULL, label="full body (grey: fell, x: end)")
    bx.set_xlabel("step k")
    bx.set_ylabel(r"$h(x_k) = \|p_k - \rho\| - r$  [m]")
    bx.set_title("safety value per trial")
    bx.grid(alpha=0.3)
    bx.legend(fontsize=8)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def paths_figure(results: dict, curves: dict, records: list[dict], path) -> None:
    """COM paths and footsteps of the full body around the (shifted) obstacle, and reduced-order
    paths."""
    fig, ax = plt.subplots(figsize=(7.5, 6.5), constrained_layout=True)
    if records:
        center = np.asarray(records[0]["obstacle"], dtype=float)
        p0 = np.asarray(records[0]["p0"], dtype=float)
    else:
        center, p0 = np.array([1.5, 1.0]), np.zeros(2)

    r = SCENARIO.obstacle_radius
    ax.add_patch(plt.Circle(center, r, color="tab:red", alpha=0.25, lw=0))
    ax.add_patch(plt.Circle(center, r, color="tab:red", fill=False, lw=1.5))
    red_paths = np.asarray(curves.get("reduced_paths", np.zeros((0, 1, 2))))
    for i, pth in enumerate(red_paths[:50]):
        ax.plot(
            pth[:, 0] + p0[0],
            pth[:, 1] + p0[1],
            color=_RED,
            lw=0.6,
            alpha=0.5,
            label="reduced order, same pushes" if i == 0 else None,
        )
    for i, rec in enumerate(records):
        com = np.asarray(rec["com_path"], dtype=float).reshape(-1, 2)
        color = {"unsafe": "tab:red", "fall": "0.45", "diverged": "tab:purple"}.get(
            rec["outcome"], _FULL
        )
        ax.plot(com[:, 0], com[:, 1], color=color, lw=0.8, alpha=0.8)
        feet = np.asarray(rec["footsteps"], dtype=float).reshape(-1, 2)
        if i < 5:
            ax.plot(
                feet[:, 0],
                feet[:, 1],
                "s",
                ms=2.5,
                mfc="none",
                color=color,
                alpha=0.6,
                label="footsteps (first 5 trials)" if i == 0 else None,
            )
        if rec["outcome"] in ("fall", "diverged") and len(com):
            ax.plot(com[-1, 0], com[-1, 1], "x", color=color, ms=7)
        x = np.asarray(rec["x"], dtype=float)
        ax.plot(x[1:, 0], x[1:, 1], ".", ms=1.5, color=color, alpha=0.6)
    ax.plot([], [], color=_FULL, label="full-body COM (grey: fell, x: fall)")
    ax.plot(*p0, "k*", ms=10, label="start (initial COM)")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(
        f"COM paths: {results['trials']} trials, dmax = {results['dmax']:g} m/s, alpha = "
        f"{results['alpha']:g}"
    )
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def draw(run_dir) -> None:
    """Both figures from the files of a run folder, each written atomically."""
    run_dir = Path(run_dir)
    results = json.loads((run_dir / "results.json").read_text())
    curves = dict(np.load(run_dir / "curves.npz"))
    trials = read_trials(run_dir / "trials.jsonl")
    records = [trials[i] for i in sorted(trials) if "error" not in trials[i]]
    for name, fn in (("summary.png", summary_figure), ("paths.png", paths_figure)):
        with replacing(run_dir / name) as tmp:
            fn(results, curves, records, tmp)


def main(argv=None) -> int:
    """``python -m testbed.study.plots RUN_DIR``: redraw a finished run's figures."""
    p = ArgumentParser(
        prog="python -m testbed.study.plots", description="redraw summary.png and paths.png"
    )
    p.add_argument("run_dir", help="a finished run folder (results.json, curves.npz, trials.jsonl)")
    run_dir = Path(p.parse_args(argv).run_dir)
    missing = [
        n for n in ("results.json", "curves.npz", "trials.jsonl") if not (run_dir / n).is_file()
    ]
    if missing:
        raise UsageError(
            f"RUN_DIR: {run_dir} is not a finished run folder (no {', '.join(missing)})"
        )
    if not os.access(run_dir, os.W_OK):
        raise UsageError(f"RUN_DIR: {run_dir} is not writable (the figures are rewritten there)")
    draw(run_dir)
    return 0


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
