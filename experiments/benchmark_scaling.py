"""Scaling of the trial runner from 1 to 2 workers on this machine, on real full-body trials.

    python -m experiments.benchmark_scaling [--trials 16] [--steps 30] [--dmax 0.1] [--alpha 0.99]
                                            [--backend local|ray]

Three measurements of the same batch of trials (same seed), through
``testbed.runner.pool.run_trials``:

* steady state: ``workers=1`` in this process (warm: a warm-up trial ran first) against
  ``workers=2`` (a spawn pool whose workers warm up with ``testbed.study.trial.warm_up`` before
  their first trial). Each trial stamps its start and end; rate = trials / (last trial end - first
  trial start): what the runner sustains once running, i.e. over a study cell of minutes;
* end to end, cold: each worker count in a fresh ``python`` process, timed from before its imports
  to the end of ``run_trials`` (what a user waits for: imports, pool start-up and warm-up included);
* the machine's own ceiling, without the runner: a loop run for a fixed time in one process, then in
  two concurrent processes, ``machine_efficiency = (work/s of the pair) / (2 x work/s of one)``, for
  bare ``mj_step`` on the biped and for a pure-Python loop (no memory traffic: what the two vCPUs
  themselves give); measured before and after the trials, and averaged.

``efficiency = (rate_2 / rate_1) / 2``; ``efficiency_steady / machine_efficiency`` is the share of
the machine's ceiling that the runner keeps. The cold runs also give each worker count's fixed
start-up cost (cold wall time - trials / steady rate), from which the end-to-end efficiency of a run
of ``--cell`` trials (a study cell, default 500) is projected. The records of all runs are checked
to be equal. Ends with one JSON line.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per worker

import argparse  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from testbed.runner.cli import (  # noqa: E402
    ArgumentParser,
    check_alpha,
    check_dmax,
    check_integer,
    check_steps,
    check_trials,
)
from testbed.runner.pool import run_trials  # noqa: E402
from testbed.runner.run_folder import read_trials  # noqa: E402
from testbed.sim import gl_backend  # noqa: E402
from testbed.study.trial import TrialConfig, trial_fn, warm_up  # noqa: E402


def stamped_trial(config: dict, index: int, seed_seq) -> dict:
    """testbed.study.trial.trial_fn with its wall-clock start and end (module level: picklable)."""
    start = time.time()
    record = trial_fn(config, index, seed_seq)
    return {**record, "t_start": start, "t_end": time.time()}


def _bare_steps(seconds: float) -> int:
    """mj_step calls on the biped from its stand pose in ``seconds`` of wall time (one core)."""
    # after main's configure_gl has set MUJOCO_GL
    import mujoco  # noqa: PLC0415

    from models import STAND_KEY, load_biped  # noqa: PLC0415

    model = load_biped()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(STAND_KEY).id)
    n, end = 0, time.perf_counter() + seconds
    while time.perf_counter() < end:
        for _ in range(100):
            mujoco.mj_step(model, data)
        n += 100
        if n % 20000 == 0:  # stay near the stand pose (a falling robot costs more contacts)
            mujoco.mj_resetDataKeyframe(model, data, model.key(STAND_KEY).id)
    return n


def _spin(seconds: float) -> int:
    """Rounds of a pure-Python integer loop in ``seconds`` of wall time (no memory traffic to
    share)."""
    n, end = 0, time.perf_counter() + seconds
    while time.perf_counter() < end:
        x = 0
        for i in range(10000):
            x += i * i
        n += 1
    return n


def machine_ceiling(seconds: float = 4.0) -> dict:
    """Work/s of bare mj_step and of a pure-Python loop, alone and in two concurrent spawned
    processes."""
    out = {}
    with mp.get_context("spawn").Pool(2) as pool:
        for name, fn in (("mj_step", _bare_steps), ("python", _spin)):
            alone = fn(seconds) / seconds
            pool.map(fn, [0.3, 0.3])  # imports and the model outside the timed part
            pair = sum(pool.map(fn, [seconds, seconds])) / seconds
            out[name] = pair / (2 * alone)
    return out


def _strip(records):
    drop = ("wall_seconds", "trial_seconds", "t_start", "t_end")
    return [{k: v for k, v in r.items() if k not in drop} for r in records]


def measure(config: dict, trials: int, workers: int, folder: Path, backend: str = "local") -> dict:
    """One warm batch: rates end to end and in steady state, and the records."""
    t0 = time.perf_counter()
    w0 = time.time()
    records = run_trials(
        functools.partial(stamped_trial, config),
        trials,
        0,
        folder / f"w{workers}.jsonl",
        workers=workers,
        progress=False,
        overwrite=True,
        backend=backend,
        warmup=functools.partial(warm_up, config),
    )
    wall = time.perf_counter() - t0
    errors = [r for r in records if "error" in r]
    if errors:
        raise RuntimeError(f"trial {errors[0]['trial']} raised: {errors[0]['error']}")
    first, last = min(r["t_start"] for r in records), max(r["t_end"] for r in records)
    busy = sum(r["t_end"] - r["t_start"] for r in records)
    return {
        "workers": workers,
        "wall_s": wall,
        "startup_s": first - w0,
        "span_s": last - first,
        "rate_end_to_end": trials / wall,
        "rate_steady": trials / (last - first),
        "trial_s_mean": busy / trials,
        "records": records,
    }


def cold(args, workers: int, folder: Path) -> tuple[float, list]:
    """Wall time of the batch in a fresh Python process (imports included) and its records."""
    out = folder / f"cold{workers}.jsonl"
    cmd = [
        sys.executable,
        "-m",
        "experiments.benchmark_scaling",
        "--_cold",
        str(workers),
        "--_out",
        str(out),
        "--trials",
        str(args.trials),
        "--steps",
        str(args.steps),
        "--dmax",
        str(args.dmax),
        "--alpha",
        str(args.alpha),
        "--backend",
        args.backend,
    ]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    wall = time.perf_counter() - t0

    return wall, [r for _, r in sorted(read_trials(out).items())]


def _config(args) -> dict:
    """The benchmark's trial config: one audited state of 20 pushes, the workload
    docs/performance.md measured."""
    return TrialConfig(
        dmax=args.dmax, alpha=args.alpha, steps=args.steps, audit_states=1, audit_pushes=20
    ).to_dict()


def _cold_child(args) -> int:
    """The batch as a user's run does it: imports, then run_trials (its pool and warm-up
    included)."""
    config = _config(args)
    backend = args.backend if args._cold > 1 else "local"
    run_trials(
        functools.partial(stamped_trial, config),
        args.trials,
        0,
        args._out,
        workers=args._cold,
        progress=False,
        overwrite=True,
        backend=backend,
        warmup=functools.partial(warm_up, config),
    )
    return 0


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.benchmark_scaling", description=__doc__.split("\n")[0]
    )
    p.add_argument("--trials", type=int, default=16)
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--dmax", type=float, default=0.1)
    p.add_argument("--alpha", type=float, default=0.99)
    p.add_argument("--backend", default="local", choices=("local", "ray"))
    p.add_argument(
        "--cell", type=int, default=500, help="trials of the run whose cold efficiency is projected"
    )
    p.add_argument("--_cold", type=int, help=argparse.SUPPRESS)
    p.add_argument("--_out", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    check_trials(args.trials)
    check_steps(args.steps)
    check_dmax(args.dmax)
    check_alpha(args.alpha)
    check_integer("--cell", args.cell, 1, 1_000_000)

    gl_backend.configure_gl(probe=False)
    if args._cold:
        return _cold_child(args)

    load = os.getloadavg()
    before = machine_ceiling()
    config = _config(args)
    stamped_trial(config, 0, np.random.SeedSequence(12345))  # warm-up in this process
    with tempfile.TemporaryDirectory() as tmp:
        one = measure(config, args.trials, 1, Path(tmp), "local")
        two = measure(config, args.trials, 2, Path(tmp), args.backend)
        cold_one, cold_one_records = cold(args, 1, Path(tmp))
        cold_two, cold_two_records = cold(args, 2, Path(tmp))
    after = machine_ceiling()
    ref = _strip(one.pop("records"))
    same = all(ref == _strip(r) for r in (two.pop("records"), cold_one_records, cold_two_records))
    eff = {k: (two[k] / one[k]) / 2 for k in ("rate_end_to_end", "rate_steady")}
    eff["cold"] = (cold_one / cold_two) / 2
    fixed = {
        1: cold_one - args.trials / one["rate_steady"],
        2: cold_two - args.trials / two["rate_steady"],
    }
    cell_s = {w: fixed[w] + args.cell / (one if w == 1 else two)["rate_steady"] for w in (1, 2)}
    eff["cell"] = (cell_s[1] / cell_s[2]) / 2
    ceiling = {k: (before[k] + after[k]) / 2 for k in before}
    for m in (one, two):
        print(
            f"workers {m['workers']}: {m['rate_steady']:.3f} trials/s steady, "
            f"{m['trial_s_mean']:.2f} s per trial; warm batch {m['wall_s']:.1f} s (start-up "
            f"{m['startup_s']:.1f} s)",
            file=sys.stderr,
        )
    print(
        f"cold batch (fresh process, imports included): {cold_one:.1f} s with 1 worker, "
        f"{cold_two:.1f} s with 2",
        file=sys.stderr,
    )
    print(
        f"efficiency 1 -> 2 workers: {eff['rate_steady']:.1%} steady state, {eff['cold']:.1%} end "
        f"to end cold, {eff['rate_end_to_end']:.1%} warm batch (goal >= 90%); records equal: "
        f"{same}; load average before: {load[0]:.2f}",
        file=sys.stderr,
    )
    print(
        f"start-up of a cold run: {fixed[1]:.1f} s with 1 worker, {fixed[2]:.1f} s with 2; "
        f"projected end to end for {args.cell} trials: {cell_s[1]:.0f} s vs {cell_s[2]:.0f} s, "
        f"{eff['cell']:.1%}",
        file=sys.stderr,
    )
    print(
        "machine ceiling (1 vs 2 concurrent processes, before / after): bare mj_step "
        f"{before['mj_step']:.1%} / {after['mj_step']:.1%}, pure Python {before['python']:.1%} / "
        f"{after['python']:.1%}; the runner keeps {eff['rate_steady'] / ceiling['mj_step']:.1%} "
        "of the mj_step ceiling in steady state",
        file=sys.stderr,
    )
    print(
        json.dumps(
            {
                "trials": args.trials,
                "steps": args.steps,
                "backend_2": args.backend,
                "cpus": os.cpu_count(),
                "load_before": load,
                "one": one,
                "two": two,
                "cold_s": {"1": cold_one, "2": cold_two},
                "efficiency_steady": eff["rate_steady"],
                "efficiency_end_to_end_cold": eff["cold"],
                "efficiency_warm_batch": eff["rate_end_to_end"],
                "records_equal": same,
                "cold_startup_s": fixed,
                "projected_cell": {
                    "trials": args.cell,
                    "seconds": cell_s,
                    "efficiency": eff["cell"],
                },
                "ceiling_before": before,
                "ceiling_after": after,
                "machine_efficiency": ceiling["mj_step"],
                "runner_share_of_ceiling": eff["rate_steady"] / ceiling["mj_step"],
            }
        )
    )
    return 0 if same else 1


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
