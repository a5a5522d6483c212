"""Scaling of the trial runner from 1 to 2 workers on this machine, on real full-body trials.

    python -m experiments.benchmark_scaling [--trials 8] [--steps 15] [--dmax 0.1] [--alpha 0.99]
                                            [--backend local|ray]

Runs, in one process: a warm-up trial in this process (imports, numba kernels, per-process caches), then
the same batch of trials (same seed) with ``workers=1`` (in this process, warm) and ``workers=2`` (a fresh
spawn pool, so its workers pay their own start-up), through ``testbed.runner.run_trials``. Each trial
stamps its start and end (``time.time()``), so two rates are reported per worker count:

* end to end: trials / wall time of the ``run_trials`` call (what a user waits for; includes pool start-up);
* steady state: trials / (last trial end - first trial start) (the start-up excluded).

``efficiency = (rate_2 / rate_1) / 2``. The records of both runs are checked to be equal.

The machine's own ceiling, without the runner: bare ``mj_step`` loops on the biped for a fixed time in one
process, then in two concurrent processes; ``machine_efficiency = (steps/s of the pair) / (2 x steps/s of
one)``. If that is below 90% the goal is out of reach on this machine whatever the runner does (shared
caches, memory bandwidth, a VM's vCPUs), and ``efficiency_steady / machine_efficiency`` is the part the
runner loses. Ends with one JSON line.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per worker

import argparse  # noqa: E402
import functools  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402


def stamped_trial(config: dict, index: int, seed_seq) -> dict:
    """testbed.trial.trial_fn with its wall-clock start and end (module level: picklable)."""
    from testbed.trial import trial_fn

    start = time.time()
    record = trial_fn(config, index, seed_seq)
    return {**record, "t_start": start, "t_end": time.time()}


def _bare_steps(seconds: float) -> int:
    """mj_step calls on the biped from its stand pose in ``seconds`` of wall time (one core)."""
    import mujoco

    from models import load_biped

    model = load_biped()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("stand").id)
    n, end = 0, time.perf_counter() + seconds
    while time.perf_counter() < end:
        for _ in range(100):
            mujoco.mj_step(model, data)
        n += 100
        if n % 20000 == 0:  # stay near the stand pose (a falling robot costs more contacts)
            mujoco.mj_resetDataKeyframe(model, data, model.key("stand").id)
    return n


def machine_ceiling(seconds: float = 5.0) -> dict:
    """Steps/s of bare mj_step alone and in two concurrent spawned processes."""
    import multiprocessing as mp

    alone = _bare_steps(seconds) / seconds
    with mp.get_context("spawn").Pool(2) as pool:
        pool.map(_bare_steps, [0.5, 0.5])  # start-up and imports outside the timed part
        pair = sum(pool.map(_bare_steps, [seconds, seconds])) / seconds
    return {"steps_per_s_alone": alone, "steps_per_s_pair": pair, "machine_efficiency": pair / (2 * alone)}


def _strip(records):
    drop = ("wall_seconds", "t_start", "t_end")
    return [{k: v for k, v in r.items() if k not in drop} for r in records]


def measure(config: dict, trials: int, workers: int, folder: Path, backend: str = "local") -> dict:
    from testbed.runner import run_trials

    t0 = time.perf_counter()
    w0 = time.time()
    records = run_trials(functools.partial(stamped_trial, config), trials, 0, folder / f"w{workers}.jsonl",
                         workers=workers, progress=False, overwrite=True, backend=backend)
    wall = time.perf_counter() - t0
    errors = [r for r in records if "error" in r]
    if errors:
        raise RuntimeError(f"trial {errors[0]['trial']} raised: {errors[0]['error']}")
    first, last = min(r["t_start"] for r in records), max(r["t_end"] for r in records)
    busy = sum(r["t_end"] - r["t_start"] for r in records)
    return {"workers": workers, "wall_s": wall, "startup_s": first - w0, "span_s": last - first,
            "rate_end_to_end": trials / wall, "rate_steady": trials / (last - first),
            "trial_s_mean": busy / trials, "records": records}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m experiments.benchmark_scaling", description=__doc__.split("\n")[0])
    p.add_argument("--trials", type=int, default=8)
    p.add_argument("--steps", type=int, default=15)
    p.add_argument("--dmax", type=float, default=0.1)
    p.add_argument("--alpha", type=float, default=0.99)
    p.add_argument("--backend", default="local", choices=("local", "ray"))
    args = p.parse_args(argv)

    from testbed import render

    render.configure_gl(probe=False)
    import numpy as np

    from testbed.trial import TrialConfig

    config = TrialConfig(dmax=args.dmax, alpha=args.alpha, steps=args.steps).to_dict()
    stamped_trial(config, 0, np.random.SeedSequence(12345))  # warm-up in this process
    load = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        one = measure(config, args.trials, 1, Path(tmp), "local")
        two = measure(config, args.trials, 2, Path(tmp), args.backend)
    same = _strip(one.pop("records")) == _strip(two.pop("records"))
    eff = {k: (two[k] / one[k]) / 2 for k in ("rate_end_to_end", "rate_steady")}
    ceiling = machine_ceiling()
    for m in (one, two):
        print(f"workers {m['workers']}: {m['rate_end_to_end']:.3f} trials/s end to end ({m['wall_s']:.1f} s, "
              f"start-up {m['startup_s']:.1f} s), {m['rate_steady']:.3f} trials/s steady, "
              f"{m['trial_s_mean']:.2f} s per trial", file=sys.stderr)
    print(f"efficiency 1 -> 2 workers: {eff['rate_end_to_end']:.1%} end to end, {eff['rate_steady']:.1%} steady "
          f"state (goal >= 90%); records equal: {same}; load average before: {load[0]:.2f}", file=sys.stderr)
    print(f"machine ceiling (bare mj_step, 1 vs 2 concurrent processes): {ceiling['machine_efficiency']:.1%}; "
          f"the runner keeps {eff['rate_steady'] / ceiling['machine_efficiency']:.1%} of it in steady state",
          file=sys.stderr)
    print(json.dumps({"trials": args.trials, "steps": args.steps, "backend_2": args.backend, "cpus": os.cpu_count(),
                      "load_before": load, "one": one, "two": two, "efficiency_end_to_end": eff["rate_end_to_end"],
                      "efficiency_steady": eff["rate_steady"], "records_equal": same, **ceiling,
                      "runner_share_of_ceiling": eff["rate_steady"] / ceiling["machine_efficiency"]}))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
