"""The transfer study's re-timing analysis: the HLIP residual on the steps timing adaptation
shortened.

Drawn from the CSV rows of experiments.transfer (``retimed_share``, ``steps_retimed``, the
residual's mean and sd on re-timed and fixed-time steps, and on re-timed steps with the HLIP map
over their measured duration): `figure` writes ``retiming.png``, `sentences` the report's finding.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from testbed.runner.atomic import save_figure_atomic

MIN_RETIMED = 30  # re-timed steps a cell needs before their residual statistics are shown


def pct(x) -> str:
    """A share as a whole percent (the transfer report's format too)."""
    return "n/a" if not math.isfinite(x) else f"{100 * x:.0f}%"


def sig(x, digits=2) -> str:
    """A number to ``digits`` significant digits (the transfer report's format too)."""
    return "n/a" if not math.isfinite(x) else f"{x:.{digits}g}"


def figure(out: Path, rows: list[dict], variants, alphas, plt, np) -> Path:
    """Share of re-timed steps, and the residual's sd and mean on re-timed vs fixed-time steps, vs
    dmax."""
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    an = sorted({(r["dmax"], r["sigma_analytic"]) for r in rows})
    axes[1].plot(
        [a[0] for a in an],
        [a[1] for a in an],
        "k-",
        lw=2,
        label="analytic sigma (push distribution)",
    )
    axes[2].axhline(0.0, color="k", lw=1)
    for n, variant in enumerate(variants):
        for m, a in enumerate(alphas):
            pts = sorted(
                (r for r in rows if r["variant"] == variant and r["alpha"] == a),
                key=lambda r: r["dmax"],
            )
            x = np.array([r["dmax"] for r in pts]) * (1 + 0.015 * (n * len(alphas) + m - 6))
            shade = dict(color=f"C{n}", alpha=0.4 + 0.6 * m / max(1, len(alphas) - 1))
            last = m == len(alphas) - 1
            axes[0].plot(
                x,
                [r["retimed_share"] for r in pts],
                "o-",
                ms=3,
                lw=0.8,
                **shade,
                label=variant if last else None,
            )
            enough = [r["steps_retimed"] >= MIN_RETIMED for r in pts]
            for ax, stat in ((axes[1], "sd"), (axes[2], "mean")):
                ax.plot(
                    x[enough],
                    [r[f"residual_{stat}_retimed_measured"] for r, e in zip(pts, enough) if e],
                    "^",
                    ms=4,
                    mfc="none",
                    **shade,
                )
                ax.plot(
                    x[enough],
                    [r[f"residual_{stat}_retimed"] for r, e in zip(pts, enough) if e],
                    "o",
                    ms=4,
                    **shade,
                )
                ax.plot(
                    x, [r[f"residual_{stat}_fixed"] for r in pts], "o", ms=4, mfc="none", **shade
                )
    axes[0].set_ylabel("share of steps re-timed")
    axes[0].set_title("steps that timing adaptation shortened", fontsize=10)
    axes[1].set_ylabel("sd of h - h_hat (m)")
    axes[1].set_title(f"residual sd (re-timed: cells with >= {MIN_RETIMED} of them)", fontsize=10)
    axes[2].set_ylabel("mean of h - h_hat (m)")
    axes[2].set_title("residual mean (bias): re-timed vs fixed-time", fontsize=10)
    # lazy: matplotlib adds ~0.35 s to the bad-input exit of python -m experiments.transfer
    from matplotlib.lines import Line2D  # noqa: PLC0415

    kinds = [
        Line2D([], [], color="k", lw=2, label="analytic sigma (push distribution)"),
        Line2D([], [], color="0.3", marker="o", ls="", label="re-timed steps, HLIP over T_SSP"),
        Line2D(
            [],
            [],
            color="0.3",
            marker="^",
            mfc="none",
            ls="",
            label="re-timed steps, HLIP over the measured duration",
        ),
        Line2D([], [], color="0.3", marker="o", mfc="none", ls="", label="fixed-time steps"),
    ]
    axes[0].legend(fontsize=7, title="colour: variant (darker: larger alpha)", title_fontsize=7)
    axes[1].legend(handles=kinds, fontsize=7, loc="upper left")
    axes[2].legend(handles=kinds[1:], fontsize=7, loc="lower left")
    for ax in axes:
        ax.set_xlabel("dmax (m/s)")
    fig.tight_layout()
    path = out / "retiming.png"
    save_figure_atomic(fig, path, dpi=120)
    return path


def sentences(rows: list[dict]) -> list[str]:
    """Per dmax, pooled over cells: how often steps are re-timed and what the HLIP residual is on
    them."""
    if not all(math.isfinite(r.get("retimed_share", math.nan)) for r in rows):
        return []
    parts = []
    counted = sum(r["steps_retimed"] >= MIN_RETIMED for r in rows)
    negative = sum(
        r["steps_retimed"] >= MIN_RETIMED and r["residual_mean_retimed"] < 0 for r in rows
    )
    for d in sorted({r["dmax"] for r in rows}):
        mine = [r for r in rows if r["dmax"] == d]
        share = np.array([r["retimed_share"] for r in mine])
        ratio = np.array([r["residual_sd_fixed"] / r["sigma_analytic"] for r in mine])
        mean_fx = np.array([r["residual_mean_fixed"] for r in mine])
        text = (
            f"at dmax {d:g}, {pct(float(share.min()))}-{pct(float(share.max()))} of steps are "
            "re-timed; on fixed-time steps the residual sd is "
            f"{sig(float(ratio.min()), 2)}-{sig(float(ratio.max()), 2)} x the analytic sigma "
            f"({sig(mine[0]['sigma_analytic'], 2)} m) and the mean {sig(float(mean_fx.min()), 2)} "
            f"to {sig(float(mean_fx.max()), 2)} m"
        )
        many = [r for r in mine if r["steps_retimed"] >= MIN_RETIMED]
        if many:
            ratio_rt = np.array([r["residual_sd_retimed"] / r["sigma_analytic"] for r in many])
            mean_rt = np.array([r["residual_mean_retimed"] for r in many])
            ratio_ms = np.array(
                [r["residual_sd_retimed_measured"] / r["sigma_analytic"] for r in many]
            )
            mean_ms = np.array([r["residual_mean_retimed_measured"] for r in many])
            text += (
                f"; on re-timed steps ({len(many)} cells with >= {MIN_RETIMED}) "
                f"{sig(float(ratio_rt.min()), 2)}-{sig(float(ratio_rt.max()), 2)} x and "
                f"{sig(float(mean_rt.min()), 2)} to {sig(float(mean_rt.max()), 2)} m, and with the "
                "HLIP map over their measured duration "
                f"{sig(float(ratio_ms.min()), 2)}-{sig(float(ratio_ms.max()), 2)} x and "
                f"{sig(float(mean_ms.min()), 2)} to {sig(float(mean_ms.max()), 2)} m"
            )
        parts.append(text)
    return [
        "**Where the fixed-timing HLIP model stops describing the robot: re-timed steps** "
        "(ranges over the cells of each dmax; `retiming.png`). The filter and h_hat predict "
        "every step with the nominal T_SSP; on the steps that keep it the residual's spread is "
        "of the size the push's HLIP image gives; the steps that timing adaptation shortens "
        "leave that model (a negative mean, i.e. nearer the obstacle than predicted, in "
        f"{negative} of {counted} cells with >= {MIN_RETIMED} of them): "
        + "; ".join(parts)
        + ". "
        + _measured_duration_verdict(rows)
    ]


def _measured_duration_verdict(rows: list[dict]) -> str:
    """Does the HLIP map over the measured duration explain the re-timed steps (cells with enough of
    them)?"""
    many = [r for r in rows if r["steps_retimed"] >= MIN_RETIMED]
    if not many:
        return ""
    raised = sum(r["residual_mean_retimed_measured"] > r["residual_mean_retimed"] for r in many)
    floor = min(r["residual_mean_retimed_measured"] for r in many)
    spread = sum(r["residual_sd_retimed_measured"] < r["residual_sd_retimed"] for r in many)
    text = (
        "The measured duration raises the re-timed steps' mean (away from the obstacle) in "
        f"{raised} and lowers their sd in {spread} of those {len(many)} cells; their lowest mean "
        f"is then {sig(floor, 2)} m"
    )
    if min(raised, spread) >= 0.9 * len(many):
        text += (
            ": the reduced-order model describes these steps too once it is given their "
            "duration; what breaks is the fixed-timing assumption that the filter and h_hat make"
        )
    return text + "."
