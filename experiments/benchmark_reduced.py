"""Throughput of the reduced-order Figure 1 Monte-Carlo: ``python -m \
experiments.benchmark_reduced``.

Times all 12 (alpha, dmax) cells at 5000 trials x 75 steps (best of ``--repeats``), and a plain
per-trial Python loop (small numpy ops per trial and step, the paper code's structure run per trial)
on a smaller count in the same process. Single-threaded: BLAS and OpenMP threads are set to 1 before
numpy is imported. The last line is JSON:
{"trial_steps_per_s", "baseline_trial_steps_per_s", "ratio", "seconds_12_cells_5000"}.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from testbed.reduced import model as reduced  # noqa: E402
from testbed.reduced.disturbances import make_disturbance  # noqa: E402
from testbed.runner.cli import ArgumentParser, check_integer  # noqa: E402


def baseline_loop(
    scenario: reduced.Scenario,
    alpha: float,
    dmax: float,
    trials: int,
    rng: np.random.Generator,
) -> int:
    """Per-trial, per-step loop with small numpy ops; returns the number of failed trials."""
    m = reduced.model(scenario)
    rho, r = np.asarray(scenario.obstacle_center), scenario.obstacle_radius
    v_des = np.asarray(scenario.v_des)
    dist = make_disturbance("box", dmax)
    failures = 0
    for _ in range(trials):
        x = scenario.initial_state()
        failed = False
        for _k in range(scenario.steps):
            u = (v_des - m.a[1, 0] * x[2:4] - m.a[1, 1] * x[4:6]) / m.b[1, 0]
            e = (x[0:2] - rho) / np.linalg.norm(x[0:2] - rho)
            h = np.linalg.norm(x[0:2] - rho) - r
            a = m.B[0:2].T @ e
            b = alpha * h + r - e @ ((m.A @ x)[0:2] - rho)
            if a @ u < b:
                u = u + a * (b - a @ u) / (a @ a)
            x = m.A @ x + m.B @ u + m.D @ dist.sample(rng, 1)[0]
            failed |= np.linalg.norm(x[0:2] - rho) < r
        failures += failed
    return failures


def main(argv=None) -> int:
    parser = ArgumentParser(
        prog="python -m experiments.benchmark_reduced", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "--trials", type=int, default=reduced.FIGURE1_TRIALS, help="trials per cell (>= 1)"
    )
    parser.add_argument(
        "--baseline-trials", type=int, default=40, help="trials of the per-trial loop (>= 1)"
    )
    parser.add_argument("--repeats", type=int, default=3, help="timing repeats (best is reported)")
    args = parser.parse_args(argv)
    for name, most in (("trials", 1_000_000), ("baseline_trials", 100_000), ("repeats", 100)):
        check_integer(f"--{name.replace('_', '-')}", getattr(args, name), 1, most)

    scenario = reduced.Scenario()
    steps = scenario.steps
    cells = len(reduced.ALPHAS) * len(reduced.DMAXS)
    reduced.run_grid(scenario, trials=100, seed=0)  # warm up
    best = np.inf
    for rep in range(args.repeats):
        t0 = time.perf_counter()
        reduced.run_grid(scenario, trials=args.trials, seed=rep, n_paths=100)
        best = min(best, time.perf_counter() - t0)
    rate = cells * args.trials * steps / best
    print(
        f"vectorized: {cells} cells x {args.trials} trials x {steps} steps in {best:.3f} s "
        f"(best of {args.repeats}): {rate / 1e6:.2f} M trial-steps/s"
    )

    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    baseline_loop(scenario, 0.95, 0.05, args.baseline_trials, rng)
    base_s = time.perf_counter() - t0
    base_rate = args.baseline_trials * steps / base_s
    print(
        f"per-trial loop: {args.baseline_trials} trials x {steps} steps in {base_s:.3f} s: "
        f"{base_rate / 1e3:.1f} k trial-steps/s; ratio {rate / base_rate:.0f}x"
    )
    threads = {v: os.environ.get(v) for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
    print(f"threads: {threads}")
    print(
        json.dumps(
            {
                "trial_steps_per_s": round(rate),
                "baseline_trial_steps_per_s": round(base_rate),
                "ratio": round(rate / base_rate, 1),
                "seconds_12_cells_5000": round(best, 4),
            }
        )
    )
    return 0


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
