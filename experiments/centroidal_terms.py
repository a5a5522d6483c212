"""Where the timing-aware residual comes from, by the LIP's assumptions (issue 17: the bias left
after the last decision), re-walking stored trials.

    python -m experiments.centroidal_terms \\
        --cells runs/study17/light/light/dmax_0.2_alpha_0.999 ... \\
        [--arm aware_ontime] [--trials 20] [--workers 2] --out results/timing_aware/centroidal_terms

The step model's LIP takes the COM's horizontal acceleration as ``lam^2 (c - p)``: the centre of
pressure at the pivot ``p`` (the stance sole centre, from the touchdown the placed foot's), the
vertical force ``m g`` at the height ``z0`` (``lam^2 = g / z0``), and no change of the angular
momentum about the COM. The whole body's COM obeys ``m c'' = F_ground + F_push`` instead. Along
the measured walk from each last decision to the next commit, the LIP misses the acceleration by

    f = a_measured - a_push - lam^2 (c - p)
      = lam^2 (p - cop)                              the centre of pressure off the pivot
      + (g / zc - lam^2) (c - cop)                   the COM height zc = c_z - cop_z, not z0
      + ((F_z / m - g) / zc) (c - cop)               the vertical force, not m g
      + rest                                         the angular momentum

``a_measured`` per control tick from the measured COM velocity (its change over the tick), the
contact forces at the tick's ends for ``cop`` and ``F_z``, the push as applied (its record). The
LIP is linear, so each part moves the next commit's state off the LIP's by the exact response
``e'' = lam^2 e + f`` to its piecewise-constant forcing, and the next sample (the COM position
predicted at the nominal end of its step, ``tau`` later) by ``e cosh(lam tau) + e' sinh(lam tau) /
lam``; projected on ``grad h`` there, in m. The LIP error of the step (the measured sample minus
the LIP's from the decision's state with the same pivots and push, exact) is split into the
first three parts' effects and the rest, its remainder: the angular momentum's part, and the
first three's rounding to the tick (the report gives its size: the whole forcing's effect
against the LIP error, mean and rms per step). Per step that ends in an impact and whose last
decision came with no push acting or pending (`experiments.rewalk`; every residual checked equal
to the record's); per cell the means on the nominal-length and the re-timed steps. No constant
is fitted: this is an account of the walk, not a prediction the filter could make at the
decision. Writes ``centroidal_terms.csv``, ``report.md`` (the table first),
``centroidal_terms.png`` and ``steps.csv`` (every kept step, with its footstep change and length).
"""

from __future__ import annotations

import csv
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from controllers.hlip import lip_flow
from controllers.timing.expectation import SampleState
from controllers.timing.step_map import window_differences
from experiments.rewalk import load_cell, rewalk
from experiments.timing_aware_study import sort_cells, variant, write_tables
from testbed.runner.atomic import replacing, save_figure_atomic
from testbed.runner.cli import ArgumentParser, UsageError, check_integer, cli_main
from testbed.sim.pushes import PUSH_DURATION, analytic_delta_sigma
from testbed.study.scenario import SCENARIO

PARTS = ("cop", "height", "vertical", "rest")  # the forcing's parts (module doc), in its order
THIRDS = ("short", "middle", "long")  # the nominal-length steps by thirds of their length
SD_KEYS = (("residual", None), ("without_rest", 9), ("without_vertical", 8), ("without_lip", 4))
LOG_COLUMNS = 10  # time, COM (3), COM velocity (2), F_z, CoP (2), CoP height


def foot_wrench(model, data, geoms) -> tuple[float, np.ndarray, float]:
    """The ground's vertical force on the contacts of ``geoms`` (N), its centre of pressure (2,) m
    and the contacts' force-weighted height (m); NaN centre and height without a vertical force."""
    import mujoco  # noqa: PLC0415 (a CLI's bad input exits before mujoco loads)

    f6, fz, moment, height = np.zeros(6), 0.0, np.zeros(2), 0.0
    for i in range(data.ncon):
        con = data.contact[i]
        if con.geom1 not in geoms and con.geom2 not in geoms:
            continue
        mujoco.mj_contactForce(model, data, i, f6)
        force = con.frame.reshape(3, 3).T @ f6[:3]  # on geom2, world frame
        if con.geom1 in geoms:
            force = -force
        fz += force[2]
        moment += force[2] * con.pos[:2]
        height += force[2] * con.pos[2]
    if fz <= 1e-9:
        return 0.0, np.full(2, np.nan), float("nan")
    return float(fz), moment / fz, height / fz


def tick_logger(log: list):
    """An ``on_tick`` callback appending the tick's `LOG_COLUMNS` to ``log``."""
    import mujoco  # noqa: PLC0415

    geoms = None

    def tick(data, controller):
        nonlocal geoms
        robot = controller.robot
        if geoms is None:  # the feet's corner geoms, found once
            geoms = {g for foot in robot.feet.values() for g in foot.corner_geoms}
        mujoco.mj_subtreeVel(robot.model, data)  # derived quantities only
        fz, cop, cop_z = foot_wrench(robot.model, data, geoms)
        vel = data.subtree_linvel[robot.root_body][:2]
        log.append((data.time, *robot.com_position(data), *vel, fz, *cop, cop_z))

    return tick


def forcing_parts(log: np.ndarray, pivot, a_push, lam: float, m: float, g: float) -> np.ndarray:
    """The forcing ``f`` (module doc) on each tick interval of ``log`` (T, `LOG_COLUMNS`) and its
    parts: (T - 1, 1 + len(PARTS), 2), the whole first, m/s^2. ``pivot`` and ``a_push`` (T - 1, 2):
    the LIP's pivot and the push's mean acceleration on each interval. Where a tick had no ground
    contact the parts other than ``rest`` are 0."""
    dt = np.diff(log[:, 0])
    a_meas = np.diff(log[:, 4:6], axis=0) / dt[:, None]
    mid = 0.5 * (log[1:] + log[:-1])
    x, fz, cop, zc = mid[:, 1:3], mid[:, 6], mid[:, 7:9], mid[:, 3] - mid[:, 9]
    total = a_meas - a_push - lam**2 * (x - pivot)
    ok = (np.isfinite(cop).all(axis=1) & np.isfinite(zc))[:, None]
    lever = np.where(ok, x - np.where(ok, cop, 0.0), 0.0)
    zc = np.where(ok[:, 0], zc, 1.0)[:, None]
    cop_part = np.where(ok, lam**2 * (pivot - np.where(ok, cop, 0.0)), 0.0)
    height = (g / zc - lam**2) * lever
    vertical = ((fz[:, None] / m - g) / zc) * lever
    rest = total - cop_part - height - vertical
    return np.stack([total, cop_part, height, vertical, rest], axis=1)


def response(forcing, t0, t1, horizon: float, lam: float, tau: float) -> np.ndarray:
    """The offset (..., 2) m of the next sample (the COM position predicted ``tau`` s after
    ``horizon``) from the LIP's, for a forcing constant at ``forcing`` (N, ..., 2) m/s^2 on each
    interval ``[t0, t1]`` (N,) s before ``horizon``: ``e'' = lam^2 e + f``, exact."""
    cosh_part, sinh_part = window_differences(lam, np.asarray(t0), np.asarray(t1), horizon)
    shape = (-1,) + (1,) * (np.ndim(forcing) - 1)
    e = np.sum(forcing * (cosh_part / lam**2).reshape(shape), axis=0)
    de = np.sum(forcing * (sinh_part / lam).reshape(shape), axis=0)
    flow = lip_flow(lam, tau)  # the sample's position prediction, as `TimingCommit.point`
    return flow[0, 0] * e + flow[0, 1] * de


def lip_state(c, v, stance, t_touch: float, landed, push, t_end: float, lam: float):
    """The COM position and velocity (2,) by the LIP at ``t_end`` from the decision's ``c``, ``v``
    at time 0: about ``stance`` to ``t_touch`` s, then about ``landed``, with the push ``(start,
    end, accel)`` (its part inside ``[t_touch, t_end]``)."""

    def flow(c, v, p, t):  # about the pivot p, per axis: [c - p, v] <- E(t) [c - p, v]
        rel = lip_flow(lam, t) @ np.stack([c - p, v])
        return p + rel[0], rel[1]

    c, v = flow(np.asarray(c, float), np.asarray(v, float), np.asarray(stance, float), t_touch)
    c, v = flow(c, v, np.asarray(landed, float), t_end - t_touch)
    a, b = np.clip(push[:2], t_touch, t_end)
    cosh_part, sinh_part = window_differences(lam, a, b, t_end)
    return c + push[2] * cosh_part / lam**2, v + push[2] * sinh_part / lam


def trial_rows(config, seed: int, trial: int, stored: dict) -> list[tuple]:
    """Per kept step of ``trial`` (its `TrialConfig`, the run's seed and its record; module doc):
    (trial, step, re-timed, residual, LIP error, the forcing's whole effect and its parts'
    `PARTS`, the last decision's footstep change from the nominal one, the step's length from the
    old stance to the new), m."""
    log: list = []
    c, steps = rewalk(config, seed, trial, stored, on_tick=tick_logger(log))
    L = np.asarray(log, dtype=float).reshape(-1, LOG_COLUMNS)
    commit, obstacle = c.timing_commit, c.timing_commit.obstacle
    hl = commit.model.hlip
    lam, m = hl.lam, c.robot.mass
    rows = []
    for j, _, sample, _, residual in steps:
        nxt, event = c.commits[j + 1], c.events[j]
        t_start = c.commits[j].time - c.commits[j].sample.elapsed
        t_dec = t_start + sample.elapsed
        i0, i1 = np.searchsorted(L[:, 0], [t_dec - 1e-9, nxt.time - 1e-9])
        if i1 >= len(L) or abs(L[i0, 0] - t_dec) > 1e-9 or abs(L[i1, 0] - nxt.time) > 1e-9:
            raise UsageError(f"trial {trial}: step {j}'s decision or commit is not a logged tick")
        seg = L[i0 : i1 + 1]
        lo, hi = seg[:-1, 0], seg[1:, 0]
        landed = np.asarray(nxt.sample.stance, dtype=float)
        pivot = np.where((hi <= event.time + 1e-9)[:, None], sample.stance, landed)
        t_ssp = nxt.time - nxt.sample.elapsed
        start = t_ssp + float(stored["push_start"][j + 1])
        accel = np.asarray(stored["push_dv"][j + 1], dtype=float) / PUSH_DURATION
        overlap = np.clip(np.minimum(hi, start + PUSH_DURATION) - np.maximum(lo, start), 0, None)
        a_push = (overlap / (hi - lo))[:, None] * accel
        f = forcing_parts(seg, pivot, a_push, lam, m, hl.g)
        tau = hl.t_ssp - nxt.sample.elapsed  # the sample's horizon (`TimingCommit.point`)
        normal = obstacle.normal(np.asarray(nxt.point, dtype=float)[None, :])[0]
        effect = response(f, lo, hi, nxt.time, lam, tau) @ normal
        push = (start - t_dec, start + PUSH_DURATION - t_dec, accel)
        com, vel = lip_state(
            sample.com, sample.com_vel, sample.stance, event.time - t_dec, landed, push,
            nxt.time - t_dec, lam,
        )  # fmt: skip
        lip = commit.point(SampleState(com, vel, landed, nxt.sample.elapsed, False))
        h_lip = float(obstacle.signed_distance(lip[None, :])[0])
        y = float(obstacle.signed_distance(np.asarray(nxt.point, dtype=float)[None, :])[0])
        effect[-1] = (y - h_lip) - effect[1:-1].sum()  # the rest: the LIP error's remainder
        change = np.subtract(stored["timed_u_final"][j], stored["timed_u_nom"][j])
        length = np.linalg.norm(landed - np.asarray(sample.stance, dtype=float))
        rows.append(
            (trial, j, float(event.retimed), residual, y - h_lip, *effect,
             float(np.linalg.norm(change)), float(length))
        )  # fmt: skip
    return rows


STEP_COLUMNS = (
    "trial", "step", "retimed", "residual_mm", "lip_error_mm", "forcing_mm",
    *(f"{p}_mm" for p in PARTS), "footstep_change_mm", "step_length_mm",
)  # fmt: skip


def write_steps(path: Path, configs: list[dict], per_cell: list[np.ndarray]) -> None:
    """Every kept step's row of `trial_rows` (lengths in mm), with its cell (its stored
    configuration), atomically."""
    with replacing(path) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(("variant", "dmax", "alpha", *STEP_COLUMNS))
        for cfg, rows in zip(configs, per_cell):
            for r in rows:
                w.writerow(
                    (variant(cfg), cfg["dmax"], cfg["alpha"], int(r[0]), int(r[1]), int(r[2]),
                     *(f"{1e3 * x:.6g}" for x in r[3:]))
                )  # fmt: skip


def cell_row(cfg: dict, arm: str, rows: np.ndarray) -> dict:
    out = {"variant": variant(cfg), "dmax": cfg["dmax"], "alpha": cfg["alpha"], "arm": arm}
    out["trials"] = len(np.unique(rows[:, 0]))
    for name, keep in (("nominal", rows[:, 2] == 0), ("retimed", rows[:, 2] == 1)):
        q = rows[keep]
        out[f"{name}_steps"] = len(q)
        for k, key in enumerate(("residual", "lip_error", "forcing", *PARTS)):
            out[f"{name}_{key}_mm"] = 1e3 * float(q[:, 3 + k].mean()) if len(q) else float("nan")
        gap = q[:, 5] - q[:, 4]  # the whole forcing's effect against the LIP error
        out[f"{name}_account_mean_mm"] = 1e3 * float(gap.mean()) if len(q) else float("nan")
        out[f"{name}_account_rms_mm"] = 1e3 * float(np.sqrt(np.mean(gap**2))) if len(q) else 0.0
    h = SCENARIO.hlip
    out["analytic_sigma_mm"] = 1e3 * analytic_delta_sigma(cfg["dmax"], h.lam, h.t_ssp).sigma
    for key, col in SD_KEYS:  # every kept step: the residual's sd, and without each part
        part = rows[:, col] if col is not None else 0.0
        out[f"sd_{key}_mm"] = 1e3 * float(np.std(rows[:, 3] - part, ddof=1))
    q = rows[rows[:, 2] == 0]  # the nominal-length steps by thirds of their length
    thirds = np.array_split(q[np.argsort(q[:, 11], kind="stable")], 3)
    for third, part in zip(THIRDS, thirds):
        out[f"length_{third}_mm"] = 1e3 * float(part[:, 11].mean()) if len(part) else float("nan")
        out[f"vertical_{third}_mm"] = 1e3 * float(part[:, 8].mean()) if len(part) else float("nan")
    return out


def table(rows: list[dict]) -> str:
    """The cells' tables: per cell and kind of step, the residual, the LIP error and its parts
    (mm); the vertical force's part on the nominal-length steps by thirds of their length (from
    the old stance foot to the new); the residual's sd over every kept step and without each
    part, against the analytic sigma. Also docs/results.md's (`experiments.docs_results`)."""
    lines = [
        "| variant | dmax | alpha | steps | residual | LIP error | centre of pressure | COM "
        "height | vertical force | rest (angular momentum) | account: mean, rms |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        for name, what in (("nominal", "nominal-length"), ("retimed", "re-timed")):
            if not int(r[f"{name}_steps"]):
                continue
            cells = " | ".join(
                f"{float(r[f'{name}_{k}_mm']):+.2f}" for k in ("residual", "lip_error", *PARTS)
            )
            lines.append(
                f"| {r['variant']} | {float(r['dmax']):g} | {float(r['alpha']):g} | {what}: "
                f"{int(r[f'{name}_steps'])} of {int(r['trials'])} trials | {cells} | "
                f"{float(r[f'{name}_account_mean_mm']):+.2f}, "
                f"{float(r[f'{name}_account_rms_mm']):.2f} |"
            )
    lines += [
        "",
        "| variant | dmax | alpha | nominal-length steps by thirds of their length: mean length "
        "mm | the vertical force's part mm |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        length = " / ".join(f"{float(r[f'length_{t}_mm']):.0f}" for t in THIRDS)
        vertical = " / ".join(f"{float(r[f'vertical_{t}_mm']):+.2f}" for t in THIRDS)
        lines.append(
            f"| {r['variant']} | {float(r['dmax']):g} | {float(r['alpha']):g} | {length} | "
            f"{vertical} |"
        )
    lines += [
        "",
        "| variant | dmax | alpha | residual sd mm (/ analytic sigma), every kept step | without "
        "the rest (angular momentum) | without the vertical force | without the LIP error |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        sigma = float(r["analytic_sigma_mm"])
        sds = " | ".join(
            f"{float(r[f'sd_{k}_mm']):.1f} ({float(r[f'sd_{k}_mm']) / sigma:.2f}x)"
            for k, _ in SD_KEYS
        )
        lines.append(f"| {r['variant']} | {float(r['dmax']):g} | {float(r['alpha']):g} | {sds} |")
    return "\n".join(lines)


def report(rows: list[dict]) -> str:
    return (
        "# The residual by the LIP's assumptions\n\n"
        "Re-walked trials (each residual checked equal to the record's). Per step with no push "
        "at its last decision, means in mm: the residual after the last decision; the LIP error "
        "(the measured next sample against the LIP's from the decision's state with the actual "
        "pivots, touchdown and push); the parts of the LIP's missed acceleration, each through "
        "the LIP's exact response (module doc of `experiments/centroidal_terms.py`); the rest is "
        "the LIP error's remainder (the angular momentum's part, and the others' rounding to the "
        "control tick, whose size `account` gives: the whole missed acceleration's effect "
        "against the LIP error, mean and rms per step). The residual less the LIP error is the "
        "model's own: its push expectation, touchdown and landing. The second table splits the "
        "nominal-length steps into thirds by their length; the third gives the residual's sd "
        "over every kept step, and what it would be without each part.\n\n" + table(rows) + "\n"
    )


def figure(out: Path, rows: list[dict]) -> Path:
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    keys = ("residual", "lip_error", *PARTS)
    names = ("residual", "LIP error", "centre of pressure", "COM height", "vertical force", "rest")
    fig, ax = plt.subplots(figsize=(10, 4))
    x, width = np.arange(len(rows)), 0.8 / len(keys)
    for k, (key, name) in enumerate(zip(keys, names)):
        off = (k - (len(keys) - 1) / 2) * width
        ax.bar(x + off, [r[f"nominal_{key}_mm"] for r in rows], width, label=name)
    ax.axhspan(-1.5, 1.5, color="0.85", zorder=0, label="target +-1.5 mm")
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xticks(x, [f"{r['variant']} {r['dmax']:g}/{r['alpha']:g}" for r in rows])
    ax.set_ylabel("mm")
    ax.set_title("nominal-length steps: the residual and the parts of the LIP's error")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    path = out / "centroidal_terms.png"
    save_figure_atomic(fig, path, dpi=110)
    return path


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.centroidal_terms", description=__doc__.split("\n")[0]
    )
    p.add_argument("--cells", nargs="+", required=True, help="cell folders of a study")
    p.add_argument("--arm", default="aware_ontime", help="the timing-aware arm's folder name")
    p.add_argument("--trials", default=20, help="trials re-walked per cell (default 20)")
    p.add_argument("--workers", default=1, help="worker processes (default 1)")
    p.add_argument("--out", default="results/timing_aware/centroidal_terms", help="output folder")
    args = p.parse_args(argv)
    trials = check_integer("trials", args.trials, 1, 10_000)
    workers = check_integer("workers", args.workers, 1, 64)
    folders = [Path(c) for c in args.cells]
    for f in folders:
        if not (f / args.arm / "trials.jsonl").is_file():
            raise UsageError(f"--cells: {f} holds no {args.arm}/ trials")
    cells = [load_cell(f, args.arm, 0, trials) for f in folders]  # too few trials: one line
    jobs = [(k, config, seed, t, recs[t]) for k, (_, config, recs, seed) in enumerate(cells)
            for t in range(trials)]  # fmt: skip
    with ProcessPoolExecutor(workers) as pool:
        done = list(pool.map(trial_rows, *list(zip(*jobs))[1:]))
    per_cell = [
        np.array([r for job, rs in zip(jobs, done) if job[0] == k for r in rs])
        for k in range(len(cells))
    ]
    configs = [cfg for cfg, *_ in cells]
    rows = sort_cells([cell_row(cfg, args.arm, r) for cfg, r in zip(configs, per_cell)])
    text = report(rows)
    out = Path(args.out)
    write_tables(out, "centroidal_terms.csv", rows, text)
    write_steps(out / "steps.csv", configs, per_cell)
    figure(out, rows)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
