"""Speed of the closed loop (physics + control) against bare ``mj_step`` on the same model.

    python -m experiments.benchmark_walk [--seconds 20] [--dmax 0.1] [--swing-replan]

Runs, in one process on one core: a warm-up walk (compiles the numba kernels), a timed walk of
``--seconds`` simulated seconds, and bare ``mj_step`` for the same number of physics steps from the
stand pose with zero torques (the baseline). Prints where the closed loop's time goes and ends with
one JSON line: ``real_time_factor``, ``ratio_to_mj_step``, ``sim_seconds``, ``wall_seconds``, ...
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core

import dataclasses  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from controllers.walking import WalkConfig  # noqa: E402
from models import STAND_KEY, load_biped  # noqa: E402
from testbed.runner.cli import ArgumentParser, UsageError, check_dmax  # noqa: E402
from testbed.sim.walk import Walker, WalkSpec  # noqa: E402
from testbed.study.scenario import SCENARIO  # noqa: E402
from testbed.study.trial import TrialConfig, make_walker  # noqa: E402


def _time_bare(model, n_steps: int) -> float:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(STAND_KEY).id)
    start = time.perf_counter()
    for _ in range(n_steps):
        mujoco.mj_step(model, data)
    return time.perf_counter() - start


def _time_trial_walk(seconds: float, dmax: float, replan: bool) -> float:
    """Real-time factor of a study trial's walk (testbed.study.trial.make_walker: the footstep
    filter on), without the trial's bookkeeping and audit, for ``seconds`` of walking."""
    steps = max(1, int(seconds / SCENARIO.hlip.t_ssp))
    config = TrialConfig(dmax=dmax, alpha=0.999, steps=steps, audit_states=0, swing_replan=replan)
    make_walker(config, np.random.SeedSequence(1)).run_until(
        3
    )  # warm-up (builds the nominal model)
    walker = make_walker(config, np.random.SeedSequence(0))
    start = time.perf_counter()
    walker.run_until(steps)
    return walker.plant.data.time / (time.perf_counter() - start)


def _profile_controller(walker) -> dict:
    """Where a tick's wall time goes: the plant (physics, pushes, checks), the controller, and
    within the controller OSQP (update + warm start + solve of the whole-body QP)."""
    controller = walker.controller
    spent = {"controller": 0.0, "osqp": 0.0}
    original = controller.__call__

    class Timed:
        def __call__(self, data):
            start = time.perf_counter()
            out = original(data)
            spent["controller"] += time.perf_counter() - start
            return out

    def timed_solve(solve):
        def wrapper(problem):
            start = time.perf_counter()
            out = solve(problem)
            spent["osqp"] += time.perf_counter() - start
            return out

        return wrapper

    plant = walker.plant
    plant.step(controller)  # the first tick builds the whole-body controller (not timed)
    for qp in controller.wbc.solvers.values():
        qp.solve = timed_solve(qp.solve)
    timed = Timed()
    start = time.perf_counter()
    ticks = 0
    while not walker.done and ticks < 1000:
        plant.step(timed)
        ticks += 1
    total = time.perf_counter() - start
    per_tick = 1e6 / max(ticks, 1)
    return {
        "ticks": ticks,
        "controller_share": spent["controller"] / total,
        "controller_us_per_tick": per_tick * spent["controller"],
        "osqp_us_per_tick": per_tick * spent["osqp"],
        "plant_us_per_tick": per_tick * (total - spent["controller"]),
        "loop_us_per_tick": per_tick * total,
    }


def main(argv=None) -> int:
    p = ArgumentParser(
        prog="python -m experiments.benchmark_walk", description=__doc__.split("\n")[0]
    )
    p.add_argument(
        "--seconds", type=float, default=20.0, help="simulated seconds timed, s (at most 3600)"
    )
    p.add_argument("--dmax", type=float, default=0.1, help="push size, m/s (0: undisturbed)")
    p.add_argument(
        "--swing-replan",
        action="store_true",
        help="every walk with the swing path re-planned at a new target (controllers/swing.py)",
    )
    args = p.parse_args(argv)
    if not (np.isfinite(args.seconds) and 0 < args.seconds <= 3600):
        raise UsageError(f"--seconds must be in (0, 3600], got {args.seconds}")
    check_dmax(args.dmax, allow_zero=True)

    model = load_biped()
    walk = dataclasses.replace(WalkConfig(), swing_replan=args.swing_replan)
    warm = Walker(model, WalkSpec(seconds=1.5, dmax=args.dmax, walk=walk), np.random.default_rng(1))
    warm.run_until()  # compiles and caches the kernels; not timed

    walker = Walker(
        model,
        WalkSpec(v_des=(0.1, 0.1), seconds=args.seconds, dmax=args.dmax, walk=walk),
        np.random.default_rng(0),
    )
    start = time.perf_counter()
    walker.run_until()
    wall = time.perf_counter() - start
    sim = walker.plant.data.time
    n_steps = int(round(sim / model.opt.timestep))
    bare = _time_bare(model, n_steps)

    trial_rtf = _time_trial_walk(args.seconds, args.dmax, args.swing_replan)
    profile = _profile_controller(
        Walker(model, WalkSpec(seconds=5.0, dmax=args.dmax, walk=walk), np.random.default_rng(2))
    )
    control_hz = 1.0 / walker.plant.dt
    print(
        f"closed loop: {sim:.1f} s simulated in {wall:.2f} s wall -> {sim / wall:.1f}x real time "
        f"(control {control_hz:.0f} Hz, physics {1 / model.opt.timestep:.0f} Hz, outcome "
        f"{walker.plant.outcome or 'ok'})"
    )
    print(
        "closed loop of a study trial (the same, plus the DTCBF footstep filter toward the "
        f"obstacle, alpha 0.999): {trial_rtf:.1f}x real time"
    )
    print(
        f"bare mj_step: {n_steps} steps in {bare:.3f} s ({1e6 * bare / n_steps:.1f} us/step, "
        f"{sim / bare:.0f}x real time)"
    )
    print(f"closed loop / bare mj_step: {wall / bare:.1f}")
    print(
        f"per control tick: {profile['loop_us_per_tick']:.0f} us = plant (physics, pushes, "
        f"checks) {profile['plant_us_per_tick']:.0f} us + controller "
        f"{profile['controller_us_per_tick']:.0f} us ({100 * profile['controller_share']:.0f}%; "
        f"OSQP {profile['osqp_us_per_tick']:.0f} us of it, the rest task/QP assembly, planner and "
        "references)"
    )
    print(
        json.dumps(
            {
                "real_time_factor": round(sim / wall, 3),
                "trial_real_time_factor": round(trial_rtf, 3),
                "ratio_to_mj_step": round(wall / bare, 3),
                "sim_seconds": round(sim, 3),
                "wall_seconds": round(wall, 3),
                "bare_mj_step_seconds": round(bare, 4),
                "control_hz": control_hz,
                "controller_share": round(profile["controller_share"], 3),
                "us_per_tick": {
                    k: round(profile[f"{k}_us_per_tick"], 1)
                    for k in ("loop", "plant", "controller", "osqp")
                },
                "outcome": walker.plant.outcome or "ok",
                "swing_replan": args.swing_replan,
            }
        )
    )
    return 0


if __name__ == "__main__":
    from testbed.runner.cli import cli_main

    cli_main(main)
