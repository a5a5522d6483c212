"""Cost of the swing reference per control tick, moved at once against re-planned, against bare
``mj_step`` in the same process.

    python -m experiments.benchmark_swing

A step of 33 ticks (the scenario's 0.33 s at 100 Hz) whose target moves every 3 ticks, as the
fixed-timing walker re-plans its footstep (`controllers.walking.WalkConfig.replan_every`): each
tick one `controllers.swing.SwingClock.reference` call, so the re-planned clock also re-plans its
segment every 3 ticks. Three interleaved repetitions of 200 steps each; prints the medians per tick
and their ratios to one bare ``mj_step`` on the biped, and one JSON line.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core

import json  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from controllers.swing import SwingClock  # noqa: E402
from models import STAND_KEY, load_biped  # noqa: E402
from testbed.runner.cli import ArgumentParser  # noqa: E402

TICKS, DT, REPLAN_EVERY = 33, 0.01, 3
START, TARGET = np.array([0.0, 0.1, 0.0]), np.array([0.2, 0.3, 0.0])


def _step(replan: bool) -> None:
    clock = SwingClock(TICKS * DT, replan=replan, min_segment=0.08)
    for i in range(TICKS):
        target = TARGET + 0.001 * (i // REPLAN_EVERY)
        clock.reference(START, target, i * DT, 0.07, 0.15, 0.4)


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.benchmark_swing", description=__doc__.split("\n")[0]
    )
    p.parse_args(argv)
    model = load_biped()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(STAND_KEY).id)
    cases = {
        "mj_step": lambda: [mujoco.mj_step(model, data) for _ in range(TICKS)],
        "moved": lambda: _step(False),
        "replan": lambda: _step(True),
    }
    times = {k: [] for k in cases}
    for _ in range(3):
        for name, fn in cases.items():
            start = time.perf_counter()
            for _ in range(200):
                fn()
            times[name].append((time.perf_counter() - start) / (200 * TICKS))
    med = {k: float(np.median(v)) for k, v in times.items()}
    for name in ("moved", "replan"):
        print(
            f"swing reference, {name}: {1e6 * med[name]:.2f} us per tick = "
            f"{med[name] / med['mj_step']:.2f} bare mj_step ({1e6 * med['mj_step']:.2f} us)"
        )
    print(
        json.dumps(
            {
                "us_per_tick": {k: round(1e6 * v, 2) for k, v in med.items()},
                "ratio_to_mj_step": {
                    k: round(med[k] / med["mj_step"], 3) for k in ("moved", "replan")
                },
            }
        )
    )
    return 0


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
