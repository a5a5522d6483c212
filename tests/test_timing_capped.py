"""The capped commit of the timing-aware arm (`TimingCommit(predicted=True, cap=...)`): the next
sample against integration of the hybrid LIP ODE for push starts before and after the cap, with this
step's push pending or in progress at the commit, and ``h_hat`` against Monte-Carlo draws."""

from __future__ import annotations

import dataclasses
import shlex
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controllers.dtcbf import CircleObstacle
from controllers.hlip import HlipConfig
from controllers.stepping import GaitConfig
from controllers.timing.commit import TimingCommit
from controllers.timing.expectation import SampleState, expected_next_state, h_hat
from controllers.timing.step_map import next_state, push_image
from experiments.timing_arms import ARMS
from testbed.run import main
from testbed.runner.cli import cli_main
from testbed.sim.pushes import PUSH_DURATION
from testbed.study.run_options import parse_args, resume_command
from testbed.study.trial import TrialConfig
from tests.test_timing_expectation import disk

HLIP = HlipConfig(t_dsp=0.05)
GAIT = GaitConfig(hlip=HLIP)
LAM, T_SSP, CAP = HLIP.lam, HLIP.t_ssp, 0.23
OBSTACLE = CircleObstacle((1.1, 0.05), 0.4)
COMMIT = TimingCommit(OBSTACLE, 0.999, GAIT, 0.2, predicted=True, cap=CAP)
FOOT, U = np.array([0.2, -0.1]), np.array([0.24, 0.26])
STATE = SampleState(np.array([0.23, -0.04]), np.array([0.55, 0.21]), FOOT, CAP, False)
A_NOW, A_NEXT = np.array([1.3, -2.1]), np.array([0.11, -0.17]) / PUSH_DURATION


def ode(com, vel, phases, pushes=()):
    """Position and velocity after ``phases`` ``[(duration s, pivot or None)]`` of the hybrid LIP
    ODE (None: double support), each ``(accel, (t0, t1))`` of ``pushes`` added over its window."""
    y, t = np.concatenate([com, vel]), 0.0
    edges = [e for _, w in pushes for e in w]
    for duration, pivot in phases:
        cuts = sorted({t, t + duration, *np.clip(edges, t, t + duration)})
        for lo, hi in zip(cuts[:-1], cuts[1:]):
            mid = 0.5 * (lo + hi)
            a = sum((acc for acc, w in pushes if w[0] <= mid <= w[1]), np.zeros(2))

            def rhs(_t, y, pivot=pivot, a=a):
                pull = np.zeros(2) if pivot is None else LAM**2 * (y[:2] - pivot)
                return np.concatenate([y[2:], pull + a])

            y = solve_ivp(rhs, (lo, hi), y, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
        t += duration
    return y[:2], y[2:]


@pytest.mark.parametrize("remaining", [0.0, 0.03])
@pytest.mark.parametrize("r", [0.1, 0.16])
@pytest.mark.parametrize("start", [0.0, 0.13, 0.2, 0.25, T_SSP - PUSH_DURATION])
def test_the_next_sample_is_the_model_with_the_next_push_cut_at_the_cap(start, r, remaining):
    """Commit at the cap with this step's push in progress for ``remaining`` s (0: over), integrate
    to the next commit (``min`` of the next push's end and the cap) and predict from there: the
    model's point with the rest of this push and the next push's part before the cap."""
    t_next = r + HLIP.t_dsp
    now, nxt = (0.0, remaining), (t_next + start, t_next + start + PUSH_DURATION)
    s_commit = min(start + PUSH_DURATION, CAP)
    phases = [(r, FOOT), (HLIP.t_dsp, None), (s_commit, FOOT + U)]
    p, v = ode(STATE.com, STATE.com_vel, phases, [(A_NOW, now), (A_NEXT, nxt)])
    y_next = COMMIT.point(SampleState(p, v, FOOT + U, s_commit, False))
    ns = next_state(STATE.com, STATE.com_vel, FOOT, r, T_SSP, LAM, HLIP.t_dsp)
    mine = push_image(LAM, HLIP.t_dsp, r, T_SSP, *now)[..., 0] * A_NOW
    cut = max(min(nxt[1], t_next + CAP), nxt[0])
    theirs = push_image(LAM, HLIP.t_dsp, r, T_SSP, nxt[0], cut)[..., 0] * A_NEXT
    np.testing.assert_allclose(
        y_next, ns.const[0:2] + ns.gain[0:2] @ U + mine + theirs, atol=1e-9, rtol=0
    )
    if start >= CAP:  # the whole next push is after the next commit
        np.testing.assert_array_equal(theirs, np.zeros(2))
    # the mean of the model with the measured push: the next push averages out
    state = STATE._replace(push_accel=A_NOW, push_remaining=remaining) if remaining else STATE
    ex = expected_next_state(state, [r], COMMIT.model)
    np.testing.assert_allclose(
        ex.const[0, 0:2] + ex.gain[0, 0:2] @ U, ns.const[0:2] + ns.gain[0:2] @ U + mine, atol=1e-12
    )


def monte_carlo(state: SampleState, r: float, n: int, seed: int):
    """Draws of the capped next sample: this step's push (pending: start uniform on the rest of its
    window; in progress: measured), the next push cut at the cap, the next push's ``dv``."""
    rng = np.random.default_rng(seed)
    push, d = COMMIT.model.push, PUSH_DURATION
    t_next = r + HLIP.t_dsp
    start = rng.uniform(0.0, push.last_start, size=n)
    p = np.zeros((n, 2))
    if state.push_pending:
        sigma = rng.uniform(0.0, push.last_start - state.elapsed, size=n)
        start = np.maximum(start, sigma + d - t_next)
        g = push_image(LAM, HLIP.t_dsp, r, T_SSP, sigma, sigma + d)[:, 0]
        p += g[:, None] * disk(rng, n, push.dmax) / d
    elif state.push_accel is not None:
        start = np.maximum(start, state.push_remaining - t_next)
        p += push_image(LAM, HLIP.t_dsp, r, T_SSP, 0.0, state.push_remaining)[0] * state.push_accel
    t0 = t_next + start
    t1 = np.maximum(np.minimum(t0 + d, t_next + CAP), t0)
    g = push_image(LAM, HLIP.t_dsp, r, T_SSP, t0, t1)[:, 0]
    p += g[:, None] * disk(rng, n, push.dmax) / d
    ns = next_state(state.com, state.com_vel, state.stance, r, T_SSP, LAM, HLIP.t_dsp)
    return p + ns.const[0:2] + ns.gain[0:2] @ U


@pytest.mark.parametrize(
    "state",
    [
        STATE._replace(push_pending=True),
        STATE._replace(push_accel=A_NOW, push_remaining=0.04),
        STATE._replace(elapsed=0.12),
    ],
    ids=["pending", "in-progress", "ended"],
)
@pytest.mark.parametrize("r", [0.1, 0.2])
def test_h_hat_of_the_capped_commit_matches_monte_carlo(state, r):
    p = monte_carlo(state, r, 400_000, seed=4)
    ex = expected_next_state(state, [r], COMMIT.model)
    mean = ex.const[0, 0:2] + ex.gain[0, 0:2] @ U
    e = OBSTACLE.normal(mean)
    curv = OBSTACLE.signed_distance(p) - ((p - OBSTACLE.rho) @ e - OBSTACLE.radius)
    expected = h_hat(state, U, r, OBSTACLE, COMMIT.model) - (
        (mean - OBSTACLE.rho) @ e - OBSTACLE.radius
    )
    se = curv.std() / np.sqrt(len(curv))
    assert abs(curv.mean() - expected) < 4.5 * se, (curv.mean() - expected) / se
    uncut = TimingCommit(OBSTACLE, 0.999, GAIT, 0.2, predicted=True)  # less push in the sample:
    assert h_hat(state, U, r, OBSTACLE, COMMIT.model) < h_hat(state, U, r, OBSTACLE, uncut.model)


def test_the_commit_comes_at_the_cap_or_when_the_push_has_ended():
    assert COMMIT.ready(CAP, push_seen=False, acting=False)  # pending at the cap
    assert COMMIT.ready(CAP, push_seen=True, acting=True)  # in progress at the cap
    assert not COMMIT.ready(CAP - 0.02, push_seen=True, acting=True)
    assert COMMIT.ready(0.1, push_seen=True, acting=False)
    for bad in dict(cap=-0.1), dict(cap=0.3), dict(cap=float("nan")):
        with pytest.raises(ValueError, match="cap"):
            TimingCommit(OBSTACLE, 0.999, GAIT, 0.2, predicted=True, **bad)
    with pytest.raises(ValueError, match="cap"):
        TimingCommit(OBSTACLE, 0.999, GAIT, 0.2, cap=CAP)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--timing-aware", "--timing-cap", "0.23"], "--timing-cap goes with --timing-predicted"),
        (["--timing-aware", "--timing-predicted", "--timing-cap", "0.5"], "timing-cap must be in"),
        (["--timing-aware", "--timing-predicted", "--timing-cap", "x"], "must be a number"),
    ],
)
def test_the_cap_option_checks_its_input(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(main, argv + ["--no-video"])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and message in err


def test_the_resume_hint_keeps_the_cap():
    config = TrialConfig(timing_aware=True, timing_predicted=True, timing_cap=CAP)
    args = parse_args(shlex.split(resume_command(config, 5, Path("runs/x"), 40))[3:])
    assert args.timing_predicted and float(args.timing_cap) == CAP
    assert "timing_cap" not in TrialConfig(timing_aware=True, timing_predicted=True).to_dict()


def test_the_paired_study_runs_the_capped_variant_as_an_arm():
    config = dataclasses.replace(TrialConfig(), **ARMS["aware_capped"].changes)
    assert config.timing_predicted and config.timing_cap == CAP
