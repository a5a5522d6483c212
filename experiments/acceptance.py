"""Acceptance of the undisturbed gaits: falls, velocity tracking and fidelity to the exact HLIP.

    python -m experiments.acceptance --out DIR [--seconds 60] [--workers 2] [--quick] [--plot-only]

Runs every gait (in place (0, 0), forward (0.3, 0), sideways (0, 0.1), diagonal (0.1, 0.1) m/s, 3
steps/s) for each variant: ``nominal`` (centre of pressure held), the leg-mass variants ``light``
and ``heavy`` (``models.MODEL_VARIANTS``) and ``ankle`` (nominal model,
``WalkConfig(hold_cop=False)``). Per run:

* fell? (the plant's outcome);
* mean COM velocity over the last 20 s (the last third of 60 s) minus the desired one (goal: |error|
  < 0.03 m/s per axis);
* RMS of the measured pre-impact [c, v] minus the exact HLIP prediction from the previous pre-impact
  state and the placed footstep (``testbed.sim.walk.step_residuals``), per axis (goals: c < 1 cm, v
  < 0.05 m/s).

Staged: the runs write ``DIR/acceptance.csv``; ``DIR/acceptance.md`` (table) and
``DIR/acceptance.png`` (residual per axis per variant and gait) are made from the CSV alone
(``--plot-only`` redoes them).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per worker

import csv  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import multiprocessing  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from testbed.runner.atomic import replacing, save_figure_atomic, write_text_atomic  # noqa: E402
from testbed.runner.cli import (  # noqa: E402
    ArgumentParser,
    UsageError,
    check_out_dir,
    check_workers,
    cli_main,
    max_workers,
)

GAITS = {
    "in_place": (0.0, 0.0),
    "forward": (0.3, 0.0),
    "sideways": (0.0, 0.1),
    "diagonal": (0.1, 0.1),
}  # m/s
VARIANTS = {
    "nominal": ("nominal", True),
    "light": ("light", True),
    "heavy": ("heavy", True),
    "ankle": ("nominal", False),
}  # name: (leg-mass model, hold_cop)
GOAL_VELOCITY = 0.03  # m/s, per axis, mean over the averaging window
GOAL_C = 0.01  # m, RMS pre-impact c residual per axis
GOAL_V = 0.05  # m/s, RMS pre-impact v residual per axis
AVERAGE_SECONDS = 20.0  # s, velocity averaging window at the end of the walk
COLUMNS = (
    "variant",
    "gait",
    "vx_des",
    "vy_des",
    "seconds",
    "outcome",
    "fell",
    "steps",
    "vx",
    "vy",
    "vel_err_x",
    "vel_err_y",
    "rms_cx",
    "rms_cy",
    "rms_vx",
    "rms_vy",
    "qp_failures",
    "max_ctrl_ratio",
    "passed",
    "wall_seconds",
)


def run_case(case: tuple[str, str, float]) -> dict:
    """One undisturbed walk ``(variant, gait, seconds)`` (module level: picklable for the pool)."""

    # lazy: the walk (mujoco, numba) adds ~0.5 s to this CLI's bad-input exit
    from controllers.walking import WalkConfig  # noqa: PLC0415
    from models import load_variant  # noqa: PLC0415
    from testbed.sim.walk import WalkSpec, mean_velocity, run_walk, step_residuals  # noqa: PLC0415

    variant, gait, seconds = case
    model_name, hold_cop = VARIANTS[variant]
    v_des = GAITS[gait]
    walk = dataclasses.replace(WalkConfig(), hold_cop=hold_cop)
    spec = WalkSpec(v_des=v_des, seconds=seconds, walk=walk)
    result = run_walk(load_variant(model_name), spec, np.random.default_rng(0))
    vel = mean_velocity(result, fraction=min(AVERAGE_SECONDS / seconds, 1.0))
    res = step_residuals(result, walk.gait.hlip)
    rms = np.sqrt(np.mean(res**2, axis=0)) if len(res) else np.full(4, np.nan)
    err = vel - np.asarray(v_des)
    fell = result.outcome != "ok"
    passed = (
        not fell
        and bool(np.all(np.abs(err) < GOAL_VELOCITY))
        and bool(np.all(rms[:2] < GOAL_C))
        and bool(np.all(rms[2:] < GOAL_V))
    )
    return {
        "variant": variant,
        "gait": gait,
        "vx_des": v_des[0],
        "vy_des": v_des[1],
        "seconds": seconds,
        "outcome": result.outcome,
        "fell": fell,
        "steps": len(result.events),
        "vx": vel[0],
        "vy": vel[1],
        "vel_err_x": err[0],
        "vel_err_y": err[1],
        "rms_cx": rms[0],
        "rms_cy": rms[1],
        "rms_vx": rms[2],
        "rms_vy": rms[3],
        "qp_failures": result.qp_failures,
        "max_ctrl_ratio": float(result.audit.max_ctrl_ratio),
        "passed": passed,
        "wall_seconds": round(result.wall_seconds, 2),
    }


def simulate(out: Path, variants, gaits, seconds: float, workers: int) -> list[dict]:
    cases = [(v, g, seconds) for v in variants for g in gaits]
    if workers == 1:
        rows = [run_case(c) for c in cases]
    else:
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            rows = list(pool.map(run_case, cases))
    with replacing(out / "acceptance.csv") as _tmp, open(_tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
    return rows


def read_rows(out: Path) -> list[dict]:
    with open(out / "acceptance.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in COLUMNS:
            if k in ("variant", "gait", "outcome"):
                continue
            r[k] = (r[k] == "True") if k in ("fell", "passed") else float(r[k])
    return rows


def markdown(rows: list[dict]) -> str:
    head = (
        "| variant | gait | v_des (m/s) | fell | mean v last 20 s (m/s) | v error (m/s) | "
        "RMS c x / y (cm) | RMS v x / y (m/s) | pass |"
    )
    lines = [head, "|" + "---|" * 9]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['gait']} | ({r['vx_des']:g}, {r['vy_des']:g}) | "
            f"{'**yes**' if r['fell'] else 'no'} | ({r['vx']:.3f}, {r['vy']:.3f}) | "
            f"({r['vel_err_x']:+.3f}, {r['vel_err_y']:+.3f}) | {100 * r['rms_cx']:.2f} / "
            f"{100 * r['rms_cy']:.2f} | {r['rms_vx']:.3f} / {r['rms_vy']:.3f} | "
            f"{'yes' if r['passed'] else '**no**'} |"
        )
    lines.append("")
    lines.append(
        f"Goals: not fallen; |mean velocity error| < {GOAL_VELOCITY} m/s per axis over the last "
        f"{AVERAGE_SECONDS:g} s; RMS pre-impact residual against the exact HLIP < "
        f"{100 * GOAL_C:g} cm (c) and < {GOAL_V} m/s (v) per axis. Walk length "
        f"{rows[0]['seconds']:g} s, 3 steps/s, no pushes."
        if rows
        else ""
    )
    return "\n".join(lines) + "\n"


def plot(out: Path, rows: list[dict]) -> Path:
    # lazy: matplotlib adds ~0.35 s to this CLI's bad-input exit
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    variants = list(dict.fromkeys(r["variant"] for r in rows))
    gaits = list(dict.fromkeys(r["gait"] for r in rows))
    table = {(r["variant"], r["gait"]): r for r in rows}
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    panels = [
        (("rms_cx", "rms_cy"), 100.0, "RMS c residual (cm)", 100 * GOAL_C),
        (("rms_vx", "rms_vy"), 1.0, "RMS v residual (m/s)", GOAL_V),
        (("vel_err_x", "vel_err_y"), 1.0, "|mean velocity error| (m/s)", GOAL_VELOCITY),
    ]
    width = 0.8 / (2 * len(variants))
    x = np.arange(len(gaits))
    for ax, (keys, scale, label, goal) in zip(axes, panels):
        for i, v in enumerate(variants):
            for j, key in enumerate(keys):
                vals = [
                    scale * abs(table[(v, g)][key]) if (v, g) in table else np.nan for g in gaits
                ]
                ax.bar(
                    x + (2 * i + j - len(variants) + 0.5) * width,
                    vals,
                    width,
                    color=f"C{i}",
                    hatch="//" if j else None,
                    edgecolor="white",
                    label=f"{v} {'y' if j else 'x'}" if ax is axes[0] else None,
                )
        ax.axhline(goal, color="k", ls="--", lw=1)
        ax.set_xticks(x, gaits)
        ax.set_ylabel(label)
    axes[0].legend(fontsize=7, ncol=2)
    fig.suptitle("Undisturbed gaits vs exact HLIP (x: plain bars, y: hatched; dashed: goal)")
    fig.tight_layout()
    path = out / "acceptance.png"
    save_figure_atomic(fig, path, dpi=110)
    return path


def parse_args(argv):
    p = ArgumentParser(prog="python -m experiments.acceptance", description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seconds", type=float, default=60.0, help="walk length, s (at most 3600)")
    p.add_argument(
        "--variants", nargs="+", default=list(VARIANTS), help=f"from {', '.join(VARIANTS)}"
    )
    p.add_argument("--gaits", nargs="+", default=list(GAITS), help=f"from {', '.join(GAITS)}")
    p.add_argument("--workers", type=int, default=None, help="processes (default: one per CPU)")
    p.add_argument(
        "--quick", action="store_true", help="6 s walks (a smoke test, not the acceptance)"
    )
    p.add_argument(
        "--plot-only", action="store_true", help="remake the table and plot from DIR/acceptance.csv"
    )
    return p.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    for name, given, known in (("variant", args.variants, VARIANTS), ("gait", args.gaits, GAITS)):
        bad = [g for g in given if g not in known]
        if bad:
            raise UsageError(f"unknown {name} {bad[0]!r}; choose from {', '.join(known)}")
    seconds = 6.0 if args.quick else args.seconds
    if not (np.isfinite(seconds) and 0 < seconds <= 3600):
        raise UsageError(f"--seconds must be in (0, 3600], got {seconds}")
    workers = check_workers(args.workers, max_workers()) or os.cpu_count() or 1
    out = check_out_dir(args.out)
    wall = time.perf_counter()
    if not args.plot_only:
        simulate(out, args.variants, args.gaits, seconds, workers)
    rows = read_rows(out)
    write_text_atomic(out / "acceptance.md", markdown(rows))
    plot(out, rows)
    print(markdown(rows), file=sys.stderr)
    print(
        json.dumps(
            {
                "runs": len(rows),
                "passed": sum(r["passed"] for r in rows),
                "fell": sum(r["fell"] for r in rows),
                "wall_seconds": round(time.perf_counter() - wall, 1),
                "out": str(out),
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(cli_main(main))
