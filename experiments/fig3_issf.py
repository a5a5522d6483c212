"""Figure 3: Cor. 1's risk-graded bound against ISSf's almost-sure floor (Prop. 2), with \
Monte-Carlo.

System x_{k+1} = 0.99 x_k + d_k, h(x) = x, h0 = 10, three zero-mean disturbances with |d| <= 1.
Usage: python -m experiments.fig3_issf --out DIR [--samples 1000] [--seed 0]
Writes DIR/fig3.csv (one row per K and eps) and DIR/fig3.png, plotted from the CSV.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
from scipy import stats

from testbed.runner.atomic import replacing, save_figure_atomic
from testbed.runner.cli import ArgumentParser, check_integer, check_out_dir, check_seed
from testbed.stats.binomial import clopper_pearson
from testbed.stats.bounds import corollary1_bound, fan_grama_liu_bound, issf_floor

_ALPHA = 0.99  # DTCBF rate, E[h_{k+1} | F_k] = alpha h_k
_H0 = 10.0  # initial safety value
_DELTA = 1.0  # |d| <= 1
_SIGMA = 1.0 / np.sqrt(3.0)  # largest of the three standard deviations (uniform's)
_HORIZONS = (1, 100, 200, 300, 400)  # steps, one panel each
_EPS = np.linspace(0.0, 100.0, 401)  # level-set expansion


def _uniform(rng, shape):
    return rng.uniform(-1.0, 1.0, shape)


def _truncnorm(rng, shape):
    return stats.truncnorm(-1.0, 1.0).rvs(size=shape, random_state=rng)


def _categorical(rng, shape):
    return np.where(rng.random(shape) < 1.0 / 6.0, -1.0, 0.2)


_DISTRIBUTIONS = {"uniform": _uniform, "truncnorm": _truncnorm, "categorical": _categorical}


def simulate_minima(draw, rng, samples: int) -> np.ndarray:
    """Running minimum of h over k <= K for each K in _HORIZONS.

    Returns:
      (len(_HORIZONS), samples) array.
    """
    d = draw(rng, (max(_HORIZONS), samples))
    h = np.empty((max(_HORIZONS) + 1, samples))
    h[0] = _H0
    for k in range(max(_HORIZONS)):
        h[k + 1] = _ALPHA * h[k] + d[k]
    running_min = np.minimum.accumulate(h, axis=0)
    return running_min[list(_HORIZONS)]


def compute(samples: int, seed: int) -> list[dict]:
    """Monte-Carlo failure rates, Cor. 1 and ISSf for every (K, eps)."""
    children = np.random.SeedSequence(seed).spawn(len(_DISTRIBUTIONS))
    minima = {
        name: simulate_minima(draw, np.random.default_rng(child), samples)
        for (name, draw), child in zip(_DISTRIBUTIONS.items(), children)
    }
    rows = []
    for i, K in enumerate(_HORIZONS):
        floor = float(issf_floor(_H0, K, _DELTA, _ALPHA))
        cor1 = corollary1_bound(_H0, K, _DELTA, _SIGMA, _ALPHA, _EPS)
        # Cor. 1 with Fan-Grama-Liu's H_n (n = K) in place of Freedman's H, same indicator
        fgl = fan_grama_liu_bound(_H0 + _EPS, K, _DELTA, _SIGMA, alpha=_ALPHA, pqv="geometric")
        fgl = np.where(-_EPS >= min(_H0, floor), fgl, 0.0)
        for j, eps in enumerate(_EPS):
            row = dict(
                K=K, eps=eps, cor1=cor1[j], cor1_fgl=fgl[j], issf=float(-eps >= floor), floor=floor
            )
            for name, m in minima.items():
                fails = int(np.sum(m[i] < -eps))
                row[f"p_{name}"] = fails / samples
                row[f"cp_high_{name}"] = float(clopper_pearson(fails, samples)[1])
            rows.append(row)
    return rows


def write_csv(rows: list[dict], path: Path) -> None:
    with replacing(path) as _tmp, open(_tmp, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def plot(data: dict[str, np.ndarray], path: Path, samples: int) -> None:
    """One column per K: failure probability against -eps, linear (top) and log (bottom) scale."""
    # lazy: matplotlib adds ~0.35 s to this CLI's bad-input exit
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    colors = {"uniform": "tab:pink", "truncnorm": "tab:green", "categorical": "goldenrod"}
    labels = {
        "uniform": "MC uniform[-1, 1]",
        "truncnorm": "MC truncated normal",
        "categorical": "MC categorical",
    }
    horizons = np.unique(data["K"]).astype(int)
    fig, axes = plt.subplots(
        2,
        len(horizons),
        figsize=(3.2 * len(horizons), 6.4),
        sharey="row",
        sharex=True,
        constrained_layout=True,
        squeeze=False,
    )
    for col, K in enumerate(horizons):
        sel = data["K"] == K
        x, floor = -data["eps"][sel], data["floor"][sel][0]
        for ax in axes[:, col]:
            ax.plot(
                x,
                data["issf"][sel],
                color="tab:red",
                lw=2.0,
                label="ISSf (Prop. 2): 0 below the a.s. floor, else 1",
            )
            ax.plot(
                x,
                data["cor1"][sel],
                color="tab:blue",
                lw=2.0,
                label="Cor. 1 bound ($\\sigma = 1/\\sqrt{3}$, geometric PQV)",
            )
            ax.plot(
                x,
                data["cor1_fgl"][sel],
                color="tab:blue",
                lw=1.2,
                ls="--",
                label="Cor. 1 with Fan-Grama-Liu",
            )
            for name, color in colors.items():
                ax.plot(x, data[f"p_{name}"][sel], color=color, lw=1.5, label=labels[name])
            ax.axvline(floor, color="tab:red", lw=0.7, ls=":")
            ax.grid(alpha=0.3)
        axes[0, col].set_title(f"K = {K} (ISSf floor {floor:.1f})", fontsize=10)
        axes[0, col].set_ylim(-0.02, 1.02)
        axes[1, col].axhline(1.0 / samples, color="0.4", lw=0.7, ls="--")
        axes[1, col].set_yscale("log")
        axes[1, col].set_ylim(1e-8, 2.0)
        if floor > 0:
            axes[0, col].text(-50, 0.5, "floor > 0: every curve is 0", ha="center", fontsize=9)
        axes[1, col].set_xlabel("level set $-\\epsilon$")
        axes[1, col].set_xlim(-100, 0)
    axes[0, 0].set_ylabel("P{min$_{k \\leq K}$ h$_k$ < $-\\epsilon$}")
    axes[1, 0].set_ylabel(f"log scale (dashed: 1/{samples} samples)")
    handles, names = axes[0, -1].get_legend_handles_labels()
    fig.legend(handles, names, loc="outside lower center", ncol=3, fontsize=8)
    save_figure_atomic(fig, path, dpi=120)


def main(argv=None) -> int:
    parser = ArgumentParser(
        prog="python -m experiments.fig3_issf", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument(
        "--samples", type=int, default=1000, help="Monte-Carlo paths per distribution"
    )
    parser.add_argument("--seed", type=int, default=0, help="root of the SeedSequence")
    args = parser.parse_args(argv)
    if args.samples < 1:
        parser.error("--samples must be >= 1")
    check_integer("--samples", args.samples, 1, 1_000_000)
    check_seed(args.seed)
    check_out_dir(args.out)
    csv_path = args.out / "fig3.csv"
    write_csv(compute(args.samples, args.seed), csv_path)
    plot(read_csv(csv_path), args.out / "fig3.png", args.samples)
    return 0


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
