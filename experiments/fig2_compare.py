"""Figure 2: Freedman's bound (Thm. 3) against Ville's (Thm. 1), with Prop. 1's region.

Usage: python -m experiments.fig2_compare --out DIR [--K 100]
Writes DIR/fig2.csv (one row per lambda and sigma) and DIR/fig2.png, plotted from the CSV.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from testbed.runner.atomic import replacing, save_figure_atomic
from testbed.runner.cli import MAX_STEPS, ArgumentParser, check_integer, check_out_dir
from testbed.stats.bounds import PHI, fan_grama_liu, freedman, prop1_conditions

_B = 10.0  # upper bound on h
_DELTA = 1.0  # jump bound
_SIGMAS = (0.01, 0.03, 0.05, 0.1, 0.2)  # conditional standard deviations
_LAMBDAS = np.linspace(0.0, 10.0, 501)  # lambda = alpha^K h0 (units of h)
_FIELDS = ("lam", "sigma", "K", "freedman", "fan_grama_liu", "ville", "prop1")


def compute(K: int) -> list[dict]:
    """Bounds on the (lambda, sigma) grid.

    Args:
      K: horizon in steps.

    Returns:
      Rows with the fields of ``_FIELDS``.
    """
    rows = []
    for sigma in _SIGMAS:
        xi = sigma * np.sqrt(K) / _DELTA
        h = freedman(_LAMBDAS / _DELTA, xi)
        fgl = fan_grama_liu(_LAMBDAS / _DELTA, xi, K)
        ok = prop1_conditions(_LAMBDAS, _DELTA, sigma, K, _B)
        for lam, hv, gv, okv in zip(_LAMBDAS, h, fgl, ok):
            rows.append(
                dict(
                    lam=lam,
                    sigma=sigma,
                    K=K,
                    freedman=hv,
                    fan_grama_liu=gv,
                    ville=1.0 - lam / _B,
                    prop1=int(okv),
                )
            )
    return rows


def write_csv(rows: list[dict], path: Path) -> None:
    with replacing(path) as _tmp, open(_tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=_FIELDS)
        writer.writeheader()
        writer.writerows(rows)


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in _FIELDS}


def plot(data: dict[str, np.ndarray], path: Path) -> None:
    """Two panels (linear and log probability) of Freedman curves, green inside Prop. 1's region."""
    # lazy: matplotlib adds ~0.35 s to this CLI's bad-input exit
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    K = int(data["K"][0])
    lam_max = _B - _DELTA / PHI
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), constrained_layout=True)
    styles = ("-", "--", "-.", ":", (0, (8, 2, 1, 2, 1, 2)))  # the last is dash-dot-dot
    for ax, log in zip(axes, (False, True)):
        ax.axvspan(0.0, lam_max, color="0.92", zorder=0)
        ax.axvline(lam_max, color="0.5", lw=0.8)
        for sigma, style in zip(np.unique(data["sigma"]), styles):
            sel = data["sigma"] == sigma
            lam, h, ok = data["lam"][sel], data["freedman"][sel], data["prop1"][sel] > 0
            ax.plot(lam, np.where(ok, np.nan, h), color="tab:blue", ls=style, lw=1.6)
            ax.plot(lam, np.where(ok, h, np.nan), color="tab:green", ls=style, lw=2.2)
            ax.plot([], [], color="k", ls=style, label=f"Freedman, $\\sigma$ = {sigma:g}")
            start = sigma**2 * K / _DELTA  # Prop. 1's lower end, lambda delta = sigma^2 K
            if start <= lam_max:
                ax.plot(
                    start, np.interp(start, lam, h), "o", ms=4, color="tab:green", mec="k", mew=0.5
                )
        first = data["sigma"] == data["sigma"][0]
        ax.plot(
            data["lam"][first],
            data["ville"][first],
            color="tab:red",
            lw=2.2,
            label="Ville: $1 - \\lambda/B$",
        )
        ax.plot([], [], color="tab:green", lw=2.2, label="Prop. 1 holds")
        ax.plot([], [], color="tab:blue", lw=1.6, label="Prop. 1 does not hold")
        ax.plot(
            [],
            [],
            "o",
            ms=4,
            color="tab:green",
            mec="k",
            mew=0.5,
            label="$\\lambda\\delta = \\sigma^2 K$",
        )
        ax.set_xlabel("$\\lambda = \\alpha^K h(x_0)$")
        ax.set_ylabel("bound on $P_u(K, x_0)$")
        ax.set_xlim(0, _B)
        if log:
            ax.set_yscale("log")
            ax.set_ylim(1e-12, 1.5)
            ax.set_title("log scale")
        else:
            ax.set_ylim(0, 1.02)
            ax.set_title(
                f"B = {_B:g}, $\\delta$ = {_DELTA:g}, K = {K}; shaded: $\\lambda \\leq B - "
                "\\delta/\\varphi$"
            )
    axes[0].legend(loc="upper right", fontsize=8)
    save_figure_atomic(fig, path, dpi=130)


def main(argv=None) -> int:
    parser = ArgumentParser(
        prog="python -m experiments.fig2_compare", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument(
        "--K", type=int, default=100, help="horizon (the caption's 100; the paper code uses 10)"
    )
    args = parser.parse_args(argv)
    if args.K < 1:
        parser.error("--K must be >= 1")
    check_integer("--K", args.K, 1, MAX_STEPS)
    check_out_dir(args.out)
    csv_path = args.out / "fig2.csv"
    write_csv(compute(args.K), csv_path)
    plot(read_csv(csv_path), args.out / "fig2.png")
    return 0


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
