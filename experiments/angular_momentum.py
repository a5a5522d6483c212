"""How much of the timing-aware residual the robot's centroidal angular momentum accounts for
(issue 17: the bias left after the last decision, the heavy legs' on every step), re-walking stored
trials.

    python -m experiments.angular_momentum \\
        --cells runs/study17/heavy/heavy/dmax_0.2_alpha_0.99 ... \\
        [--arm aware_landing] [--trials 10] --out results/timing_aware/angular_momentum

The HLIP takes the COM as a point mass on the stance foot. With the centre of pressure at ``p`` and
constant height ``z0``, the full body's COM obeys instead

    c''_x = w^2 (c_x - p_x) - L'_y / (m z0),    c''_y = w^2 (c_y - p_y) + L'_x / (m z0),

``L`` the angular momentum about the COM (`mujoco.mj_subtreeVel`'s ``subtree_angmom`` of the root).
So a change of ``L`` from the last decision ``t0`` to the next sample's commit ``t1`` moves the COM
off the HLIP's flow by, to first order (variation of constants, ``D = L - L(t0)``),

    dc_x(t1) = -1/(m z0) int cosh(w (t1 - t)) D_y dt,
    dv_x(t1) = -1/(m z0) (D_y(t1) + w int sinh(w (t1 - t)) D_y dt)
    (and in y with D_x and the sign flipped),

and the next sample, the COM position predicted at the nominal end of its step ``tau`` later, by
``dp = dc cosh(w tau) + dv sinh(w tau) / w``. Per step that ends in an impact and whose last
decision came with no push acting or pending: the residual after the last decision (checked equal
to the record's, 1e-9 m) and its angular-momentum part ``grad h . dp`` at the next sample, with no
fitted constant; per cell their means, the residual's mean and sd without that part, and their
correlation. The stance switch is taken where the walk made it, and the centre of pressure at the
stance foot (with the ankle strategy it moves over the sole, which this account leaves in the
residual): this is an account of the walk, not a prediction the filter could make at the
decision. Writes ``angular_momentum.csv``, ``report.md`` (the table first) and
``angular_momentum.png``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from experiments.rewalk import load_cell, rewalk
from experiments.timing_aware_study import sort_cells, variant, write_tables
from testbed.runner.atomic import save_figure_atomic
from testbed.runner.cli import ArgumentParser, UsageError, check_integer, cli_main
from testbed.study.trial import TrialConfig


def lip_response(t, dL, t1: float, w: float, m: float, z0: float) -> tuple[np.ndarray, np.ndarray]:
    """The COM's offset (2,) m and velocity offset (2,) m/s at ``t1`` from the HLIP flow, for the
    angular momentum change ``dL`` (T, 2) (x, y about the COM, kg m^2/s, ``dL[0] = 0``) at the
    times ``t`` (T,) s (module doc)."""
    t, dL = np.asarray(t, dtype=float), np.asarray(dL, dtype=float)
    force = np.stack([-dL[:, 1], dL[:, 0]], axis=1) / (m * z0)  # the forcing's integral, m/s
    dc = np.trapezoid(np.cosh(w * (t1 - t))[:, None] * force, t, axis=0)
    dv = force[-1] + w * np.trapezoid(np.sinh(w * (t1 - t))[:, None] * force, t, axis=0)
    return dc, dv


def steps(config: TrialConfig, seed: int, trial: int, stored: dict) -> np.ndarray:
    """Rows (residual m, its angular-momentum part m) of one re-walked trial's steps
    (`experiments.rewalk`)."""
    import mujoco  # noqa: PLC0415 (a CLI's bad input exits before mujoco loads)

    log = []

    def tick(data, controller):
        mujoco.mj_subtreeVel(controller.robot.model, data)  # derived quantities only
        log.append((data.time, *data.subtree_angmom[controller.robot.root_body][:2]))

    c, walked = rewalk(config, seed, trial, stored, on_tick=tick)
    obstacle, hl = c.timing_commit.obstacle, c.timing_commit.model.hlip
    w, m = float(np.sqrt(hl.g / hl.z0)), c.robot.mass
    times, ang = np.array([x[0] for x in log]), np.array([x[1:] for x in log])
    rows = []
    for j, _, sample, _, residual in walked:
        nxt = c.commits[j + 1]
        t0 = c.commits[j].time - c.commits[j].sample.elapsed + sample.elapsed
        sel = (times >= t0 - 1e-9) & (times <= nxt.time + 1e-9)
        if sel.sum() < 2:
            continue
        dc, dv = lip_response(times[sel], ang[sel] - ang[sel][0], nxt.time, w, m, hl.z0)
        tau = max(hl.t_ssp - nxt.sample.elapsed, 0.0)
        dp = dc * np.cosh(w * tau) + dv * np.sinh(w * tau) / w
        grad = np.asarray(nxt.point, dtype=float) - obstacle.rho
        rows.append((residual, float(grad @ dp / np.linalg.norm(grad))))
    return np.array(rows, dtype=float).reshape(-1, 2)


def cell_row(folder: Path, arm: str, trials: int) -> dict:
    cfg, config, recs, seed = load_cell(folder, arm, 0, trials)
    resid, part = np.concatenate([steps(config, seed, i, recs[i]) for i in range(trials)]).T
    row = {"variant": variant(cfg), "dmax": cfg["dmax"], "alpha": cfg["alpha"], "arm": arm}
    row["trials"], row["steps"] = trials, len(resid)
    row["residual_mean_mm"] = 1e3 * float(resid.mean())
    row["angular_part_mean_mm"] = 1e3 * float(part.mean())
    row["without_mean_mm"] = 1e3 * float((resid - part).mean())
    row["residual_sd_mm"] = 1e3 * float(resid.std(ddof=1))
    row["without_sd_mm"] = 1e3 * float((resid - part).std(ddof=1))
    row["correlation"] = float(np.corrcoef(resid, part)[0, 1])
    return row


def report(rows: list[dict]) -> str:
    lines = [
        "# The residual's angular-momentum part",
        "",
        "Re-walked trials (each residual checked equal to the record's). Per step with no push "
        "at its last decision: the residual after the last decision, and its part from the "
        "change of the robot's angular momentum about the COM before the next sample (the HLIP's "
        "first-order response, no fitted constant; module doc of "
        "`experiments/angular_momentum.py`), in mm.",
        "",
        "| variant | dmax | alpha | arm | trials | steps | residual mean | angular-momentum part "
        "| residual mean without it | sd -> without it | correlation |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['dmax']:g} | {r['alpha']:g} | `{r['arm']}` | "
            f"{int(r['trials'])} | {int(r['steps'])} | {r['residual_mean_mm']:+.1f} | "
            f"{r['angular_part_mean_mm']:+.1f} | {r['without_mean_mm']:+.1f} | "
            f"{r['residual_sd_mm']:.1f} -> {r['without_sd_mm']:.1f} | {r['correlation']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def figure(out: Path, rows: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(figsize=(9, 4))
    x = np.arange(len(rows))
    for off, key, label in (
        (-0.27, "residual_mean_mm", "residual mean"),
        (0.0, "angular_part_mean_mm", "its angular-momentum part"),
        (0.27, "without_mean_mm", "residual mean without it"),
    ):
        ax.bar(x + off, [r[key] for r in rows], 0.27, label=label)
    ax.axhspan(-1.5, 1.5, color="0.85", zorder=0, label="target +-1.5 mm")
    ax.set_xticks(x, [f"{r['variant']} {r['dmax']:g}/{r['alpha']:g}" for r in rows])
    ax.set_ylabel("mm")
    ax.set_title("the residual after the last decision and the robot's angular momentum")
    ax.legend(fontsize=7)
    fig.tight_layout()
    path = out / "angular_momentum.png"
    save_figure_atomic(fig, path, dpi=110)
    return path


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.angular_momentum", description=__doc__.split("\n")[0]
    )
    p.add_argument("--cells", nargs="+", required=True, help="cell folders of a study")
    p.add_argument("--arm", default="aware_landing", help="the timing-aware arm's folder name")
    p.add_argument("--trials", default=10, help="trials re-walked per cell (default 10)")
    p.add_argument("--out", default="results/timing_aware/angular_momentum", help="output folder")
    args = p.parse_args(argv)
    trials = check_integer("trials", args.trials, 1, 10_000)
    folders = [Path(c) for c in args.cells]
    for f in folders:
        if not (f / args.arm / "trials.jsonl").is_file():
            raise UsageError(f"--cells: {f} holds no {args.arm}/ trials")
    rows = sort_cells([cell_row(f, args.arm, trials) for f in folders])
    text = report(rows)
    out = Path(args.out)
    write_tables(out, "angular_momentum.csv", rows, text)
    figure(out, rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
