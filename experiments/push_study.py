"""Fall rate of the full-body biped against the push size dmax.

    python -m experiments.push_study --out DIR [--trials 100] [--seconds 30] [--dmax 0.05 0.1 ...]
                                     [--vx 0] [--vy 0] [--ankle] [--model nominal] [--seed 0]
                                     [--workers 2] [--quick] [--resume] [--plot-only]

Each trial walks ``--seconds`` at ``(vx, vy)`` with one random push per single-support step (COM
velocity change uniform in the disk of radius dmax, see ``testbed.sim.pushes``). Staged:

1. Simulation: one ``testbed.runner.pool`` run over all cells, trial ``i`` belongs to grid cell
   ``i % len(grid)`` (interleaved, so an interrupted or shortened run still has balanced cells, and
   a later ``--resume`` with more ``--trials`` extends every cell). Seeding: one
   ``SeedSequence(seed)`` per run, spawned into one child per trial. Records go to
   ``DIR/trials.jsonl`` (+ ``trials.run.json``).
2. Summary from that file alone: ``DIR/push_study.csv`` (per dmax: trials, falls, diverged, fall
   rate, Clopper-Pearson 95% interval, mean steps before a fall) and ``DIR/push_study.json`` (the
   table plus the dmax where the fall rate reaches 10%, linearly interpolated, with an uncertainty
   bracket from the same interpolation of the interval's bounds).
3. Plot from the CSV: ``DIR/push_study.png``.

A "fall" is the plant's fall outcome (pelvis low or torso tilted); a "diverged" simulation is
counted apart (and also as a failure in ``failure_rate``).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per worker

import csv  # noqa: E402
import dataclasses  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from models import MODEL_VARIANTS  # noqa: E402
from testbed.runner.atomic import replacing, save_figure_atomic, write_text_atomic  # noqa: E402
from testbed.runner.cli import (  # noqa: E402
    ArgumentParser,
    UsageError,
    check_choice,
    check_dmax,
    check_number,
    check_out_dir,
    check_seed,
    check_trials,
    check_workers,
    cli_main,
    max_workers,
)  # noqa: E402
from testbed.runner.pool import run_trials  # noqa: E402
from testbed.runner.run_folder import check_resumable, read_trials  # noqa: E402
from testbed.stats.binomial import clopper_pearson  # noqa: E402

DMAX_GRID = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3)  # m/s
QUICK = dict(trials=4, seconds=5.0, dmax=(0.1, 0.3))  # --quick
TARGET_RATE = 0.10  # fall rate whose dmax is reported
COLUMNS = (
    "dmax",
    "trials",
    "falls",
    "diverged",
    "fall_rate",
    "ci_low",
    "ci_high",
    "failure_rate",
    "mean_steps_before_fall",
    "mean_steps",
    "retimed_fraction",
    "errors",
)

_MODELS: dict = {}  # per-process cache of compiled models


def trial(
    index: int,
    seed_seq: np.random.SeedSequence,
    *,
    grid: tuple,
    v_des: tuple,
    seconds: float,
    hold_cop: bool,
    model_name: str,
) -> dict:
    """One pushed walk at grid cell ``index % len(grid)`` (module level: picklable for the pool)."""

    # lazy: the walk (mujoco, numba) adds ~0.5 s to this CLI's bad-input exit
    from controllers.walking import WalkConfig  # noqa: PLC0415
    from models import load_variant  # noqa: PLC0415
    from testbed.sim.walk import WalkSpec, run_walk  # noqa: PLC0415

    if model_name not in _MODELS:
        _MODELS[model_name] = load_variant(model_name)
    dmax = float(grid[index % len(grid)])
    walk = dataclasses.replace(WalkConfig(), hold_cop=hold_cop)
    spec = WalkSpec(v_des=tuple(v_des), seconds=seconds, dmax=dmax, walk=walk)
    result = run_walk(_MODELS[model_name], spec, np.random.default_rng(seed_seq))
    return {
        "dmax": dmax,
        "outcome": result.outcome,
        "steps": len(result.events),
        "seconds_walked": round(result.seconds_walked, 4),
        "qp_failures": result.qp_failures,
        "retimed_steps": sum(e.retimed for e in result.events),
        "max_ctrl_ratio": round(float(result.audit.max_ctrl_ratio), 6),
        "wall_seconds": round(result.wall_seconds, 3),
    }


def summarize(records: list[dict], grid) -> list[dict]:
    """Per-dmax table from trial records."""
    rows = []
    for dmax in grid:
        cell = [r for r in records if "error" not in r and abs(r["dmax"] - dmax) < 1e-12]
        errors = sum(
            1 for r in records if "error" in r and r["trial"] % len(grid) == list(grid).index(dmax)
        )
        n = len(cell)
        if n == 0:
            continue
        falls = [r for r in cell if r["outcome"] == "fall"]
        diverged = sum(1 for r in cell if r["outcome"] == "diverged")
        low, high = clopper_pearson(len(falls), n)
        rows.append(
            {
                "dmax": dmax,
                "trials": n,
                "falls": len(falls),
                "diverged": diverged,
                "fall_rate": len(falls) / n,
                "ci_low": float(low),
                "ci_high": float(high),
                "failure_rate": (len(falls) + diverged) / n,
                "mean_steps_before_fall": float(np.mean([r["steps"] for r in falls]))
                if falls
                else float("nan"),
                "mean_steps": float(np.mean([r["steps"] for r in cell])),
                # share of steps that timing adaptation shortened (nan for records from before it
                # existed)
                "retimed_fraction": (
                    sum(r["retimed_steps"] for r in cell) / max(sum(r["steps"] for r in cell), 1)
                    if all("retimed_steps" in r for r in cell)
                    else float("nan")
                ),
                "errors": errors,
            }
        )
    return rows


def crossing(dmax, rate, target: float = TARGET_RATE) -> float:
    """Smallest dmax where the piecewise-linear curve ``rate(dmax)`` reaches ``target`` (nan if
    never).

    Below the first grid point the curve is not extrapolated (returns nan if the first point is
    already at or above the target: the crossing lies below the grid).
    """
    dmax, rate = np.asarray(dmax, float), np.asarray(rate, float)
    if len(rate) == 0 or rate[0] >= target:
        return float("nan")
    for i in range(1, len(rate)):
        if rate[i] >= target:
            t = (target - rate[i - 1]) / (rate[i] - rate[i - 1])
            return float(dmax[i - 1] + t * (dmax[i] - dmax[i - 1]))
    return float("nan")


def dmax_at_target(rows: list[dict], target: float = TARGET_RATE) -> dict:
    """The 10% dmax (interpolated fall rate) and a bracket from the Clopper-Pearson bounds'
    crossings.

    The upper bound of the interval reaches the target first (the low end of the bracket), the lower
    bound last (the high end). The bracket is pointwise-95% per cell, not a joint confidence
    interval.
    """
    d = [r["dmax"] for r in rows]
    est = crossing(d, [r["fall_rate"] for r in rows], target)
    lo = crossing(d, [r["ci_high"] for r in rows], target)
    hi = crossing(d, [r["ci_low"] for r in rows], target)
    note = []
    if rows and rows[0]["ci_high"] >= target:
        note.append(
            f"the interval's upper bound is already >= {target:g} at the smallest dmax: the low "
            "end of the bracket lies at or below the grid"
        )
    if math.isnan(hi):
        note.append(
            "the interval's lower bound never reaches the target on the grid: the high end of the "
            "bracket lies beyond the grid"
        )
    if math.isnan(est):
        note.append("the fall rate does not cross the target inside the grid")
    return {"target_rate": target, "dmax": est, "bracket": [lo, hi], "notes": note}


def write_summary(out: Path, rows: list[dict], meta: dict) -> dict:
    with replacing(out / "push_study.csv") as _tmp, open(_tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    summary = {**meta, "cells": rows, "dmax_at_10pct": dmax_at_target(rows)}
    write_text_atomic(
        out / "push_study.json", json.dumps(_nan_none(summary), indent=2, allow_nan=False) + "\n"
    )
    return summary


def _nan_none(x):
    """Strict JSON: NaN and infinities become null (recursively)."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _nan_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_nan_none(v) for v in x]
    return x


def plot(out: Path) -> Path:
    """Draws ``push_study.png`` from ``push_study.csv`` and ``push_study.json`` alone."""
    # lazy: matplotlib adds ~0.35 s to this CLI's bad-input exit
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    with open(out / "push_study.csv", newline="") as f:
        rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
    summary = json.loads((out / "push_study.json").read_text())
    d = np.array([r["dmax"] for r in rows])
    rate = np.array([r["fall_rate"] for r in rows])
    low, high = np.array([r["ci_low"] for r in rows]), np.array([r["ci_high"] for r in rows])
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.fill_between(d, low, high, alpha=0.25, label="Clopper-Pearson 95%")
    ax.plot(d, rate, "o-", label="fall rate")
    ax.axhline(TARGET_RATE, color="gray", ls="--", lw=1)
    hit = summary["dmax_at_10pct"]
    if hit["dmax"] is not None:
        ax.axvline(hit["dmax"], color="C3", ls=":", lw=1, label=f"10% at dmax = {hit['dmax']:.3f}")
    n = int(rows[0]["trials"]) if rows else 0
    ax.set(
        xlabel="dmax (m/s, COM velocity change per step)",
        ylabel="fall rate",
        title=f"{summary.get('label', '')}: {n} trials x {summary.get('seconds', '?')} s per dmax",
        ylim=(-0.02, 1.02),
    )
    ax.legend(loc="upper left")
    fig.tight_layout()
    path = out / "push_study.png"
    save_figure_atomic(fig, path, dpi=120)
    return path


def parse_args(argv):
    p = ArgumentParser(prog="python -m experiments.push_study", description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--trials", type=int, default=100, help="trials per dmax")
    p.add_argument("--seconds", type=float, default=30.0, help="walk length per trial, s")
    p.add_argument("--dmax", type=float, nargs="+", default=list(DMAX_GRID), help="push sizes, m/s")
    p.add_argument("--vx", type=float, default=0.0, help="desired forward velocity, m/s")
    p.add_argument("--vy", type=float, default=0.0, help="desired lateral velocity, m/s")
    p.add_argument(
        "--ankle", action="store_true", help="ankle strategy (WalkConfig(hold_cop=False))"
    )
    p.add_argument("--model", default="nominal", help="leg-mass variant: light, nominal, heavy")
    p.add_argument("--seed", type=int, default=0, help="seed of the run's SeedSequence")
    p.add_argument("--workers", type=int, default=None, help="processes (default: one per CPU)")
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"small run: {QUICK['trials']} trials x {QUICK['seconds']:g} s at dmax "
        f"{QUICK['dmax']}",
    )
    p.add_argument(
        "--resume", action="store_true", help="keep finished trials and run the missing ones"
    )
    p.add_argument(
        "--overwrite", action="store_true", help="start afresh in --out (deletes its trials)"
    )
    p.add_argument(
        "--plot-only", action="store_true", help="redo summary and plot from DIR/trials.jsonl"
    )
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.quick:
        args.trials, args.seconds, args.dmax = (
            QUICK["trials"],
            QUICK["seconds"],
            list(QUICK["dmax"]),
        )
    trials = check_trials(args.trials)
    grid = tuple(sorted({check_dmax(d) for d in args.dmax}))
    workers = check_workers(args.workers, max_workers())
    check_choice("model", args.model, MODEL_VARIANTS)
    if not (math.isfinite(args.seconds) and 0 < args.seconds <= 3600):
        raise UsageError(f"--seconds must be in (0, 3600], got {args.seconds}")
    check_number("vx", args.vx, -2.0, 2.0)
    check_number("vy", args.vy, -2.0, 2.0)
    check_seed(args.seed)
    check_trials(trials * len(grid))
    if args.resume and args.overwrite:
        raise UsageError("give --resume (continue the run) or --overwrite (start afresh), not both")
    if args.resume:
        check_resumable(args.out)  # a mistyped --out is refused, not a new run
    out = check_out_dir(args.out)
    label = (
        f"{args.model}, {'ankle strategy' if args.ankle else 'CoP held'}, "
        f"v = ({args.vx:g}, {args.vy:g})"
    )
    config = {
        "grid": list(grid),
        "v_des": [args.vx, args.vy],
        "seconds": args.seconds,
        "hold_cop": not args.ankle,
        "model": args.model,
    }
    path = out / "trials.jsonl"
    wall = time.perf_counter()
    if args.plot_only:
        records = list(read_trials(path).values())
    else:
        fn = functools.partial(
            trial,
            grid=grid,
            v_des=(args.vx, args.vy),
            seconds=args.seconds,
            hold_cop=not args.ankle,
            model_name=args.model,
        )
        try:
            records = run_trials(
                fn,
                trials * len(grid),
                args.seed,
                path,
                workers=workers,
                resume=args.resume,
                overwrite=args.overwrite,
                config=config,
                retry_errors=args.resume,
            )
        except (
            ValueError
        ) as err:  # an existing run, a folder in use, a changed setting, a damaged file
            raise UsageError(str(err)) from None
    rows = summarize(records, grid)
    summary = write_summary(
        out,
        rows,
        {
            "label": label,
            **config,
            "seed": args.seed,
            "trials_per_dmax": min((r["trials"] for r in rows), default=0),
            "wall_seconds": round(time.perf_counter() - wall, 1),
        },
    )
    plot(out)
    for r in rows:
        print(
            f"dmax {r['dmax']:.3f}: {r['falls']}/{r['trials']} falls ({r['fall_rate']:.3f}, 95% "
            f"CI [{r['ci_low']:.3f}, {r['ci_high']:.3f}]), diverged {r['diverged']}, mean steps "
            f"before a fall {r['mean_steps_before_fall']:.1f}",
            file=sys.stderr,
        )
    print(json.dumps(_nan_none({"dmax_at_10pct": summary["dmax_at_10pct"], "out": str(out)})))
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
