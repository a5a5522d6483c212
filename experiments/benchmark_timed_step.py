"""Cost per call of the timing-aware footstep decision against one ``mj_step`` of the biped.

    python -m experiments.benchmark_timed_step [--calls 2000]

Times, in one process on one core: `controllers.timing.filter.choose_step` (33 candidate durations
plus the nominal one) on three states (nominal feasible, the row binding, the row infeasible within
the limits; the binding one also with the swing's reach, `controllers.timing.reach`, and with the
rows on the predicted landing, `controllers.timing.placement`), the touchdown-time model's
prediction for one decision (`controllers.timing.touchdown.SwingDescent.contact`),
`controllers.timing.expectation.h_hat` with and without a pending push, one re-decision through the
step (`controllers.timing.commit.TimingCommit.redecide_through`, made every re-plan tick after the
commit by the ``aware_through`` arm) with the push acting and after it, the ALIP velocity of one
tick (`controllers.timing.alip`, ``--timing-state alip``), and bare ``mj_step`` of
models/biped.xml from its stand pose with zero torques. Each time is the best of 3 repeats. The
last line is JSON: microseconds per call of each and its ratio to one ``mj_step``.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core

import json  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from controllers.dtcbf import CircleObstacle  # noqa: E402
from controllers.footstep_qp import FootstepLimits  # noqa: E402
from controllers.hlip import HlipConfig  # noqa: E402
from controllers.stepping import GaitConfig  # noqa: E402
from controllers.timing.alip import AlipMeter  # noqa: E402
from controllers.timing.commit import TimingCommit  # noqa: E402
from controllers.timing.expectation import (  # noqa: E402
    NextSample,
    PushWindow,
    SampleState,
    TimedStepModel,
    h_hat,
)
from controllers.timing.filter import choose_step  # noqa: E402
from controllers.timing.placement import SwingLag  # noqa: E402
from controllers.timing.reach import SwingReach  # noqa: E402
from controllers.timing.touchdown import SwingDescent  # noqa: E402
from models import STAND_KEY, load_biped  # noqa: E402
from testbed.runner.cli import ArgumentParser  # noqa: E402


def _best_us(fn, calls: int, repeats: int = 3) -> float:
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, time.perf_counter() - start)
    return 1e6 * best / calls


def _mj_step_us(calls: int) -> float:
    model = load_biped()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(STAND_KEY).id)

    def step():
        mujoco.mj_step(model, data)

    return _best_us(step, calls)


def _alip_us(calls: int) -> float:
    """One ALIP velocity (`controllers.timing.alip.AlipMeter.velocity`, per control tick with
    ``--timing-state alip``) of the biped from its stand pose, moving."""
    model = load_biped()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(STAND_KEY).id)
    data.qvel[:] = np.linspace(-0.5, 0.5, model.nv)
    mujoco.mj_forward(model, data)
    root = 1  # the pelvis, the robot's root body
    meter = AlipMeter(model, root, float(model.body_subtreemass[root]), 0.62)
    com, vel, pivot = data.subtree_com[root].copy(), np.array([0.3, 0.1, 0.0]), np.zeros(3)
    return _best_us(lambda: meter.velocity(data, com, vel, pivot), calls)


def main(argv=None) -> int:
    parser = ArgumentParser(
        prog="python -m experiments.benchmark_timed_step", description=__doc__.split("\n")[0]
    )
    parser.add_argument("--calls", type=int, default=2000, help="calls per timing (>= 10)")
    args = parser.parse_args(argv)
    calls = args.calls
    if not 10 <= calls <= 1_000_000:
        parser.error(f"--calls must be in [10, 1000000], got {calls}")

    model = TimedStepModel(HlipConfig(), PushWindow(0.2), NextSample(0.15))
    state = SampleState(np.zeros(2), np.array([0.4, 0.05]), np.array([-0.03, 0.08]), 0.1, True)
    limits = FootstepLimits(-0.35, 0.35, 0.1, 0.5)
    u_nom = np.array([0.25, -0.2])
    cases = {"nominal": (-1.5, 0.99), "binding": (1.6, 0.9), "infeasible": (0.8, 0.99)}
    out = {"mj_step_us": _mj_step_us(10 * calls)}
    for name, (cx, alpha) in cases.items():
        obstacle = CircleObstacle((cx, 0.2), 0.3)

        def call(obstacle=obstacle, alpha=alpha):
            return choose_step(
                state, u_nom, 0.23, obstacle, alpha, model, 0.1, 0.4, limits, 0.0, "left"
            )

        out[f"choose_step_{name}_us"] = _best_us(call, calls)
    obstacle = CircleObstacle((1.6, 0.2), 0.3)
    lag = SwingLag(25.0, 0.7, np.array([0.01, -0.004]), np.array([0.3, 0.05]), [0.3, -0.2], u_nom)
    for name, extra in (
        ("reach", {"reach": SwingReach(10.0), "u_ref": u_nom}),  # the binding case, boxed
        ("lag", {"lag": lag}),  # the binding case, rows on the predicted landing
    ):

        def call(extra=extra):
            return choose_step(
                state, u_nom, 0.23, obstacle, 0.9, model, 0.1, 0.4, limits, 0.0, "left", **extra
            )

        out[f"choose_step_binding_{name}_us"] = _best_us(call, calls)
    # the touchdown-time model's prediction for one decision (arm aware_ontime), the foot 12 mm
    # below its reference late in a shortened step
    descent = SwingDescent(0.7, 0.01, 0.0, 0.0, 0.0, 0.07, 0.15, 0.4, 0.01)
    descent = descent._replace(foot_z=float(descent.reference(0.08, [0.0])[0]) - 0.012)
    out["touchdown_contact_us"] = _best_us(lambda: descent.contact(0.08), calls)
    for name, st in (("pending", state), ("no_pending", state._replace(push_pending=False))):
        out[f"h_hat_{name}_us"] = _best_us(
            lambda st=st: h_hat(st, u_nom, 0.23, obstacle, model), max(10, calls // 20)
        )
    commit = TimingCommit(
        CircleObstacle((1.1, 0.05), 0.4), 0.999, GaitConfig(hlip=HlipConfig()), 0.2,
        predicted=True, cap=0.12, through=True, w_t=1e6,
    )  # fmt: skip
    com, vel, foot = np.array([0.23, -0.04]), np.array([0.55, 0.21]), np.array([0.0, -0.1])
    ev = commit.commit(2, 1.0, com, vel, foot, 0.12, u_nom, 0.21, 0.0, "left", "pending")
    shift = commit.innovation(ev, 1.01, np.array([2.6, -3.4]))
    for name, push in (("acting", (np.array([2.6, -3.4]), 0.03)), ("after", None)):

        def redecide(push=push):
            return commit.redecide_through(
                ev, com, vel, foot, 0.14, u_nom, 0.19, 0.0, "left", push, shift, 0.19
            )

        out[f"redecide_through_{name}_us"] = _best_us(redecide, calls)
    out["alip_velocity_us"] = _alip_us(calls)
    base = out["mj_step_us"]
    for key in [k for k in out if k != "mj_step_us"]:
        print(f"{key[:-3]}: {out[key]:.1f} us per call = {out[key] / base:.1f} mj_step")
    print(f"mj_step: {base:.2f} us")
    ratios = {
        k[:-3] + "_per_mj_step": round(v / base, 2) for k, v in out.items() if k != "mj_step_us"
    }
    print(json.dumps({**{k: round(v, 2) for k, v in out.items()}, **ratios}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
