"""Stage 3 of the transfer study, its figures, from the saved CSV rows and each cell's curves.

``heatmap.png``, ``failure_vs_k.png``, ``delta_sigma.png`` and ``retiming.png``
(experiments.transfer_retiming).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from experiments import transfer_retiming as retiming
from experiments.transfer_study import cell_dir
from testbed.runner.atomic import save_figure_atomic

INFORMATIVE = 0.5  # analytic bounds at K below this make a failure-vs-k panel worth showing


def curve_cells(rows: list[dict], variants) -> list[dict]:
    """Up to 6 cells for the failure-vs-k panels, among the extended cells (more trials than the
    rest) or, when every cell has the same count, among all cells.

    Each variant's cell with the highest full-body failure rate (then falls, dmax, alpha) among
    those whose analytic bound says something (below ``INFORMATIVE``; a panel under a bound of ~1
    shows only the failure curve), then the cells with failures where the analytic (reduced-order)
    bound is closest to, or below, the failure rate.
    """
    pool = extended_cells(rows) or rows
    picks = []
    for variant in variants:
        mine = [r for r in pool if r["variant"] == variant]
        mine = [r for r in mine if r["bound_analytic"] < INFORMATIVE] or mine
        if mine:
            picks.append(
                max(
                    mine,
                    key=lambda r: (
                        r["failure_rate"],
                        r["failure_rate_falls_as_failures"],
                        r["dmax"],
                        r["alpha"],
                    ),
                )
            )
    failing = [r for r in pool if r["failure_rate"] > 0] or pool
    picks += sorted(failing, key=lambda r: r["bound_analytic"] - r["failure_rate"])
    return list({(p["variant"], p["dmax"], p["alpha"]): p for p in picks}.values())[:6]


def extended_cells(rows: list[dict]) -> list[dict]:
    """The cells run with the most trials, when some cells were extended beyond the rest (else
    none)."""
    most = max(r["trials"] for r in rows)
    return [r for r in rows if r["trials"] == most] if most > min(r["trials"] for r in rows) else []


def figures(out: Path, rows: list[dict]) -> list[Path]:
    # lazy: matplotlib adds ~0.35 s to the bad-input exit of python -m experiments.transfer
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415
    from matplotlib.colors import SymLogNorm  # noqa: PLC0415

    out = Path(out)
    variants = list(dict.fromkeys(r["variant"] for r in rows))
    dmaxs = sorted({r["dmax"] for r in rows})
    alphas = sorted({r["alpha"] for r in rows})
    paths = []

    # Heat map of (bound - empirical failure) per variant; violated cells (CP lower limit > bound)
    # marked. Two columns of panels, so four variants stay readable; cell text white on the dark end
    # of the map.
    ncol = min(2, len(variants))
    nrow = -(-len(variants) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5.6 * ncol + 1.2, 4.4 * nrow), squeeze=False)
    norm = SymLogNorm(linthresh=1e-3, vmin=-1, vmax=1)
    for ax in axes.flat[len(variants) :]:
        ax.axis("off")
    for ax, variant in zip(axes.flat, variants):
        grid = np.full((len(alphas), len(dmaxs)), np.nan)
        mine = [r for r in rows if r["variant"] == variant]
        for r in mine:
            i, j = alphas.index(r["alpha"]), dmaxs.index(r["dmax"])
            gap = r["bound_plugin"] - r["failure_rate"]
            grid[i, j] = gap
            text = f"{gap:+.2g}\n{r['verdict_plugin']}\nfall {r['falls']}/{r['trials']}"
            dark = abs(norm(gap) - 0.5) > 0.3
            ax.text(j, i, text, ha="center", va="center", fontsize=8, color="w" if dark else "k")
            if r["verdict_plugin"] == "violated":
                ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="k", lw=2.5))
                ax.plot(j, i, "x", color="k", ms=22, mew=1.5, alpha=0.5)
            elif r.get("verdict_plugin_falls_as_failures") == "violated":
                ax.add_patch(
                    plt.Rectangle(
                        (j - 0.45, i - 0.45), 0.9, 0.9, fill=False, ec="orange", lw=2.5, ls="--"
                    )
                )
        im = ax.imshow(grid, origin="lower", cmap="RdBu", norm=norm, aspect="auto")
        ax.set_xticks(range(len(dmaxs)), [f"{d:g}" for d in dmaxs])
        ax.set_yticks(range(len(alphas)), [f"{a:g}" for a in alphas])
        ax.set_xlabel("dmax (m/s)")
        ax.set_ylabel("alpha")
        counts = sorted({r["trials"] for r in mine})
        n = f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
        ax.set_title(f"{variant}: bound - failure at K (n = {n} per cell)", fontsize=10)
    fig.subplots_adjust(hspace=0.4, wspace=0.3, bottom=0.1)
    fig.colorbar(im, ax=axes.ravel().tolist(), label="estimated bound - empirical failure (symlog)")
    fig.text(
        0.01,
        0.005,
        "boxed x: bound violated (Clopper-Pearson lower limit of the failure rate > bound); "
        "dashed orange: violated only when falls count as failures; 'fall': trials that fell / "
        "trials",
        fontsize=8,
    )
    paths.append(out / "heatmap.png")
    save_figure_atomic(fig, paths[-1], dpi=120)

    picks = curve_cells(rows, variants)
    ncol = min(3, len(picks))
    nrow = -(-len(picks) // ncol)
    fig, axes = plt.subplots(
        nrow, ncol, figsize=(4.6 * ncol, 3.6 * nrow), squeeze=False, sharey=True
    )
    for ax in axes.flat[len(picks) :]:
        ax.axis("off")
    for ax, r in zip(axes.flat, picks):
        c = np.load(cell_dir(out, r["variant"], r["dmax"], r["alpha"]) / "curves.npz")
        k = c["k"]
        ax.fill_between(k, c["full_low"], c["full_high"], color="C0", alpha=0.2, step="post")
        ax.step(k, c["full_failure"], where="post", color="C0", label="full body (95% CP)")
        if "reduced_fresh" in c:
            ax.plot(k, c["reduced_fresh"], color="C1", label="reduced-order HLIP")
        ax.plot(k, c["falls"], color="C7", ls=":", label="falls (apart)")
        ax.plot(
            k,
            c["bound_plugin"] if "bound_plugin" in c else c["bound_estimated"],
            color="C3",
            label="bound, plug-in",
        )
        ax.plot(k, c["bound_analytic"], color="C3", ls="--", label="bound, analytic")
        ax.set_yscale("symlog", linthresh=1e-5)
        ax.set_ylim(0, 1.05)
        ax.set_xlabel("step k")
        ax.set_title(
            f"{r['variant']}, dmax {r['dmax']:g}, alpha {r['alpha']:g} (n={r['trials']})",
            fontsize=9,
        )
    for row in axes:
        row[0].set_ylabel("P(failed by k)")
    axes[0][0].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    paths.append(out / "failure_vs_k.png")
    save_figure_atomic(fig, paths[-1], dpi=120)

    # delta and sigma: estimated (point and upper bound) vs the push distribution's analytic values.
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, name in zip(axes, ("delta", "sigma")):
        an = sorted({(r["dmax"], r[f"{name}_analytic"]) for r in rows})
        ax.plot(
            [a[0] for a in an], [a[1] for a in an], "k-", lw=2, label="analytic (push distribution)"
        )
        for n, variant in enumerate(variants):
            mine = [r for r in rows if r["variant"] == variant]
            for m, a in enumerate(alphas):
                pts = [r for r in mine if r["alpha"] == a]
                x = np.array([r["dmax"] for r in pts]) * (1 + 0.015 * (n * len(alphas) + m - 6))
                hat = np.array([r[f"{name}_hat"] for r in pts])
                up = np.array([r[f"{name}_upper"] for r in pts])
                ax.errorbar(
                    x,
                    hat,
                    yerr=[np.zeros_like(hat), np.clip(up - hat, 0, None)],
                    fmt="o",
                    ms=3,
                    color=f"C{n}",
                    alpha=0.4 + 0.6 * m / max(1, len(alphas) - 1),
                    capsize=2,
                    label=variant if m == len(alphas) - 1 else None,
                )
        ax.set_xlabel("dmax (m/s)")
        ax.set_ylabel(f"{name} (m)")
        ax.set_title(f"{name}: estimate (dot), 95% upper bound (bar), every alpha", fontsize=10)
        ax.legend(fontsize=7)
    fig.tight_layout()
    paths.append(out / "delta_sigma.png")
    save_figure_atomic(fig, paths[-1], dpi=120)
    if all(math.isfinite(r.get("retimed_share", math.nan)) for r in rows):
        paths.append(retiming.figure(out, rows, variants, alphas, plt, np))
    return paths
