"""Predicted-end sampling of the timing-aware arm (`TimingCommit(predicted=True)`): the sampled
point and the next sample against integration of the hybrid LIP ODE, the re-decision against the
commit's row in the model, and the walk and record that use them."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.dtcbf import CircleObstacle
from controllers.hlip import HlipConfig
from controllers.stepping import GaitConfig
from controllers.timing.commit import TimingCommit
from controllers.timing.expectation import SampleState, expected_next_state
from controllers.timing.step_map import next_state, push_image
from testbed.sim.pushes import PUSH_DURATION
from testbed.study.scenario import obstacle_for
from testbed.study.trial import TrialConfig, make_walker, run_trial
from tests.test_timing_capped import ode

HLIP = HlipConfig(t_dsp=0.05)
GAIT = GaitConfig(hlip=HLIP)
LAM, T_SSP = HLIP.lam, HLIP.t_ssp
OBSTACLE = CircleObstacle((1.1, 0.05), 0.4)
COMMIT = TimingCommit(OBSTACLE, 0.999, GAIT, 0.2, predicted=True)
FOOT, U = np.array([0.2, -0.1]), np.array([0.24, 0.26])
STATE = SampleState(np.array([0.23, -0.04]), np.array([0.55, 0.21]), FOOT, 0.21, False)


@pytest.mark.parametrize("elapsed", [0.06, 0.21, T_SSP, 0.34])
def test_the_sampled_point_is_the_lip_at_the_nominal_end(elapsed):
    state = STATE._replace(elapsed=elapsed)
    p_hat = COMMIT.point(state)
    if elapsed <= T_SSP:
        p, _ = ode(state.com, state.com_vel, [(T_SSP - elapsed, FOOT)])
    else:  # a commit after the nominal end: the same flow backwards
        p, _ = ode(state.com, -state.com_vel, [(elapsed - T_SSP, FOOT)])
    np.testing.assert_allclose(p_hat, p, atol=1e-9, rtol=0)
    if elapsed == T_SSP:
        np.testing.assert_array_equal(p_hat, state.com)
    fixed = TimingCommit(OBSTACLE, 0.999, GAIT, 0.2)
    np.testing.assert_array_equal(fixed.point(state), state.com)


@pytest.mark.parametrize("r", [0.1, 0.16, 0.24])
@pytest.mark.parametrize("start", [0.0, 0.13, T_SSP - PUSH_DURATION])
def test_the_next_sample_is_the_model_at_t_ssp_with_the_whole_next_push(r, start):
    """Integrate to the next commit (the next push's end plus half a tick) and predict from there:
    the same point as `next_state` at ``s = T_SSP`` plus the whole push's image, for every start."""
    accel = np.array([0.11, -0.17]) / PUSH_DURATION
    t_next = r + HLIP.t_dsp
    window = (t_next + start, t_next + start + PUSH_DURATION)
    s_commit = start + PUSH_DURATION + 0.005
    phases = [(r, FOOT), (HLIP.t_dsp, None), (s_commit, FOOT + U)]
    p, v = ode(STATE.com, STATE.com_vel, phases, [(accel, window)])
    y_next = COMMIT.point(SampleState(p, v, FOOT + U, s_commit, False))
    ns = next_state(STATE.com, STATE.com_vel, FOOT, r, T_SSP, LAM, HLIP.t_dsp)
    pushed = push_image(LAM, HLIP.t_dsp, r, T_SSP, window[0], window[1])[..., 0] * accel
    np.testing.assert_allclose(y_next, ns.const[0:2] + ns.gain[0:2] @ U + pushed, atol=1e-9)
    assert COMMIT.model.next_sample.offset == T_SSP and not COMMIT.model.next_sample.after_push
    assert ns.gain[0, 0] == pytest.approx(1.0 - np.cosh(LAM * T_SSP))  # the footstep's lever


def flowed(state: SampleState, dt: float) -> SampleState:
    p, v = ode(state.com, state.com_vel, [(dt, state.stance)])
    return SampleState(p, v, state.stance, state.elapsed + dt, False)


def test_a_re_decision_in_the_model_keeps_the_commits_expectation():
    """No push between the commit and a later tick: the expectation of the next sample from the
    flowed state for ``(u, r)`` is the commit's for ``(u, r + dt)``, so a re-decision is a function
    of ``F_k`` and its row is the commit's."""
    dt, r = 0.03, np.array([0.1, 0.15, 0.2])
    later = flowed(STATE, dt)
    a, b = (
        expected_next_state(STATE, r + dt, COMMIT.model),
        expected_next_state(later, r, COMMIT.model),
    )
    np.testing.assert_allclose(b.const, a.const, atol=1e-9)
    np.testing.assert_allclose(b.gain, a.gain, atol=1e-12)
    np.testing.assert_allclose(COMMIT.point(later), COMMIT.point(STATE), atol=1e-9)


@pytest.mark.parametrize("alpha", [0.5, 0.8, 0.9])  # row inactive, binding, infeasible
def test_in_the_model_the_re_decision_is_the_commits_decision(alpha):
    """Re-deciding from the LIP-flowed state (no push after the commit) for the continued nominal
    gives the commit's footstep and touchdown time, which satisfies the commit's row."""
    commit = TimingCommit(OBSTACLE, alpha, GAIT, 0.2, predicted=True)
    u_nom, dt = np.array([0.3, 0.2]), 0.03  # towards the disk
    ev = commit.commit(3, 1.0, STATE.com, STATE.com_vel, FOOT, STATE.elapsed, u_nom, 0.12, 0.0, "l")
    later = flowed(STATE, dt)
    assert commit.can_redecide(ev, later.elapsed)
    choice = commit.redecide(
        ev, later.com, later.com_vel, FOOT, later.elapsed, u_nom, 0.12 - dt, 0.0, "l"
    )
    np.testing.assert_allclose(choice.u, ev.choice.u, atol=1e-9)
    assert choice.r + dt == pytest.approx(ev.choice.r, abs=1e-9)
    assert choice.slack == pytest.approx(ev.choice.slack, abs=1e-9)
    assert ev.choice.active == (alpha > 0.5) and (ev.choice.slack > 0) == (alpha == 0.9)
    y_k, e = OBSTACLE.signed_distance(ev.point), OBSTACLE.normal(ev.point)
    ex = expected_next_state(STATE, [ev.choice.r], commit.model)
    h_bar = e @ (ex.const[0, 0:2] + ex.gain[0, 0:2] @ ev.choice.u - OBSTACLE.rho) - OBSTACLE.radius
    assert h_bar >= alpha * y_k - ev.choice.slack - 1e-9
    last = ev.sample.elapsed + commit.r_range(ev.sample.elapsed)[0]
    assert commit.can_redecide(ev, last) and not commit.can_redecide(ev, last + 1e-6)
    with pytest.raises(ValueError, match="too late"):
        commit.redecide(ev, later.com, later.com_vel, FOOT, last + 0.01, u_nom, 0.05, 0.0, "l")


def test_predicted_needs_the_push_ended_instant():
    with pytest.raises(ValueError, match="push-ended"):
        TimingCommit(OBSTACLE, 0.999, GAIT, 0.2, phase=0.2, predicted=True)


@pytest.fixture(scope="module")
def predicted_trial():
    config = TrialConfig(
        dmax=0.2, alpha=0.999, steps=6, model="light", audit_states=0, timing_aware=True,
        timing_predicted=True,
    )  # fmt: skip
    seed = np.random.SeedSequence([7, 1])
    walker = make_walker(config, seed)
    walker.run_until()
    return config, walker, run_trial(config, 0, seed)


def test_the_walk_re_decides_after_each_commit_and_lands_on_the_last_decision(predicted_trial):
    _, walker, _ = predicted_trial
    c = walker.controller
    assert len(c.finals) == len(c.commits) >= 3
    for ev, final, step in zip(c.commits, c.finals, c.events):
        assert not ev.sample.push_pending and ev.sample.push_accel is None
        assert step.planned_duration >= ev.sample.elapsed  # touchdown only after the commit
        np.testing.assert_array_equal(step.u_cmd, final.u)
        placed = step.landed_xy - step.stance_xy
        assert np.linalg.norm(placed - final.u) < 0.1  # m: the placement error, measured
    assert any(not np.array_equal(f.u, ev.choice.u) for ev, f in zip(c.commits, c.finals))


def test_the_record_samples_h_at_the_predicted_point(predicted_trial):
    config, walker, rec = predicted_trial
    commits, finals = walker.controller.commits[: config.steps], walker.controller.finals
    commit = walker.controller.timing_commit
    points = [commit.point(c.sample) for c in commits]
    np.testing.assert_array_equal(rec["h"][1:], obstacle_for("light").signed_distance(points))
    np.testing.assert_allclose(rec["h_hat"][1:], [commit.h_hat(c) for c in commits[:-1]])
    np.testing.assert_array_equal(rec["timed_u_cmd"], [c.choice.u for c in commits])
    np.testing.assert_array_equal(rec["timed_u_final"], [f.u for f in finals[: len(commits)]])
    err = rec["timed_u_placed"] - rec["timed_u_final"]
    np.testing.assert_array_equal(rec["timed_placement_error"], err)
