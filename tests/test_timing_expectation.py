"""The timed step model's expectations (controllers.timing.expectation) against Monte-Carlo draws of
the pushes, the placement error and the next sample's time, and against a dense quadrature."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.dtcbf import CircleObstacle
from controllers.hlip import HlipConfig
from controllers.timing.expectation import (
    NextSample,
    PlacementError,
    PushWindow,
    Quadrature,
    SampleState,
    TimedStepModel,
    expected_next_state,
    h_hat,
)
from controllers.timing.step_map import next_state, push_image
from testbed.sim.pushes import PUSH_DURATION
from tests.test_timing_step_map import ode_next

CFG = HlipConfig(t_dsp=0.05)
STATE = SampleState(
    np.array([0.0, 0.05]), np.array([0.45, -0.12]), np.array([-0.04, 0.15]), 0.1, True
)
U = np.array([0.27, -0.22])
OBSTACLE = CircleObstacle((0.95, -0.05), 0.45)  # COM ~0.5 m from its edge: h is curved here
PLACEMENT = PlacementError.gaussian([0.01, -0.015], [[4e-4, 1e-4], [1e-4, 2.5e-4]], n=4)


def model(after_push: bool, offset: float, dmax: float = 0.3, **kw) -> TimedStepModel:
    return TimedStepModel(CFG, PushWindow(dmax), NextSample(offset, after_push), PLACEMENT, **kw)


def disk(rng, n, dmax):
    radius, angle = dmax * np.sqrt(rng.uniform(size=n)), rng.uniform(0.0, 2.0 * np.pi, size=n)
    return radius[:, None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)


def monte_carlo(m: TimedStepModel, state: SampleState, u, r: float, n: int, seed: int = 0):
    """Draws of the next sample's COM position under the scenario's push schedule."""
    rng = np.random.default_rng(seed)
    push, lam, t_dsp = m.push, m.hlip.lam, m.hlip.t_dsp
    d, last = push.duration, push.last_start
    t_next = r + t_dsp
    start = rng.uniform(0.0, last, size=n)  # the next step's push, after its single-support start
    p = np.zeros((n, 2))
    s = np.full(n, m.next_sample.offset)
    if state.push_pending:
        sigma = rng.uniform(0.0, last - state.elapsed, size=n)  # not started by `elapsed`
        start = np.maximum(start, sigma + d - t_next)  # waits for the pending push to end
        if m.next_sample.after_push:
            s = s + start + d
        g = push_image(lam, t_dsp, r, s, sigma, sigma + d)[:, 0]
        p += g[:, None] * disk(rng, n, push.dmax) / d
    elif m.next_sample.after_push:
        s = s + start + d
    g = push_image(lam, t_dsp, r, s, t_next + start, t_next + start + d)[:, 0]
    p += g[:, None] * disk(rng, n, push.dmax) / d
    cov = (m.placement.weights[:, None] * m.placement.nodes).T @ m.placement.nodes
    mean_e = m.placement.mean
    e = rng.multivariate_normal(mean_e, cov - np.outer(mean_e, mean_e), size=n)
    ns = next_state(state.com, state.com_vel, state.stance, r, s, lam, t_dsp)
    return p + ns.const[:, 0:2] + np.einsum("nij,nj->ni", ns.gain[:, 0:2], u + e)


CASES = [  # (after_push, offset, r): fixed phases and "when the next push has ended"
    (False, 0.33, 0.23),
    (False, 0.12, 0.3),
    (True, 0.0, 0.23),
    (True, 0.02, 0.08),  # the pending push can outlast this short step: the next one waits
]


@pytest.mark.parametrize("after_push, offset, r", CASES)
def test_expected_position_matches_monte_carlo(after_push, offset, r):
    m = model(after_push, offset)
    p = monte_carlo(m, STATE, U, r, 200_000)
    ex = expected_next_state(STATE, [r], m)
    mean = ex.const[0, 0:2] + ex.gain[0, 0:2] @ U
    se = p.std(axis=0) / np.sqrt(len(p))
    assert np.all(np.abs(p.mean(axis=0) - mean) < 4.5 * se), (p.mean(axis=0) - mean) / se


@pytest.mark.parametrize("after_push, offset, r", CASES)
def test_h_hat_matches_monte_carlo(after_push, offset, r):
    """The curvature part ``E[h - h_bar]`` (h_bar the halfspace at the mean) has a small variance:
    a sharp check of the push and placement distributions, not only of their means."""
    m = model(after_push, offset)
    p = monte_carlo(m, STATE, U, r, 400_000, seed=1)
    ex = expected_next_state(STATE, [r], m)
    mean = ex.const[0, 0:2] + ex.gain[0, 0:2] @ U
    e = OBSTACLE.normal(mean)
    curv = OBSTACLE.signed_distance(p) - ((p - OBSTACLE.rho) @ e - OBSTACLE.radius)
    expected = h_hat(STATE, U, r, OBSTACLE, m) - ((mean - OBSTACLE.rho) @ e - OBSTACLE.radius)
    se = curv.std() / np.sqrt(len(curv))
    assert curv.mean() > 20 * se  # the curvature is resolved: the check has teeth
    assert abs(curv.mean() - expected) < 4.5 * se + 2e-6, (curv.mean(), expected, se)


@pytest.mark.parametrize("after_push, offset, r", CASES[:3])
def test_h_hat_matches_a_dense_quadrature(after_push, offset, r):
    placement = PlacementError.gaussian([0.01, -0.015], [[4e-4, 1e-4], [1e-4, 2.5e-4]], n=2)
    push, sample = PushWindow(0.3), NextSample(offset, after_push)
    coarse = TimedStepModel(CFG, push, sample, placement)
    dense = TimedStepModel(CFG, push, sample, placement, Quadrature(8, 6, 16))
    fine = h_hat(STATE, U, r, OBSTACLE, dense)
    assert abs(h_hat(STATE, U, r, OBSTACLE, coarse) - fine) < 1e-6


def test_h_hat_without_randomness_is_h_of_the_map():
    m = TimedStepModel(CFG, PushWindow(0.0), NextSample(0.2))
    ns = next_state(STATE.com, STATE.com_vel, STATE.stance, 0.2, 0.2, CFG.lam, CFG.t_dsp)
    p = ns.const[0:2] + ns.gain[0:2] @ U
    assert h_hat(STATE, U, 0.2, OBSTACLE, m) == pytest.approx(
        OBSTACLE.signed_distance(p), abs=1e-15
    )


def test_a_push_already_acted_leaves_only_the_next_one():
    done = STATE._replace(push_pending=False)
    m = model(False, 0.33)
    p_done = monte_carlo(m, done, U, 0.23, 200_000, seed=2)
    p_pend = monte_carlo(m, STATE, U, 0.23, 200_000, seed=2)
    assert p_done.std(axis=0).max() < 0.8 * p_pend.std(axis=0).max()  # the pending push matters
    ex = expected_next_state(done, [0.23], m)
    mean = ex.const[0, 0:2] + ex.gain[0, 0:2] @ U
    e = OBSTACLE.normal(mean)
    curv = OBSTACLE.signed_distance(p_done) - ((p_done - OBSTACLE.rho) @ e - OBSTACLE.radius)
    expected = h_hat(done, U, 0.23, OBSTACLE, m) - ((mean - OBSTACLE.rho) @ e - OBSTACLE.radius)
    assert abs(curv.mean() - expected) < 4.5 * curv.std() / np.sqrt(len(curv)) + 2e-6


def test_gaussian_placement_nodes_have_its_moments():
    mean, cov = np.array([0.01, -0.02]), np.array([[4e-4, 1e-4], [1e-4, 2.5e-4]])
    pe = PlacementError.gaussian(mean, cov, n=3)
    np.testing.assert_allclose(pe.mean, mean, atol=1e-15)
    d = pe.nodes - mean
    np.testing.assert_allclose((pe.weights[:, None] * d).T @ d, cov, atol=1e-15)
    np.testing.assert_allclose(
        PlacementError.from_samples([[0.0, 0.1], [0.2, 0.3]]).mean, [0.1, 0.2]
    )


def test_push_duration_is_the_scenarios():
    assert PushWindow(0.1).duration == PUSH_DURATION


def test_bad_input_raises_naming_the_argument():
    with pytest.raises(ValueError, match="dmax"):
        PushWindow(-0.1)
    with pytest.raises(ValueError, match="state.com_vel"):
        expected_next_state(
            STATE._replace(com_vel=np.array([np.nan, 0.0])), [0.2], model(False, 0.3)
        )
    with pytest.raises(ValueError, match="state.elapsed"):
        h_hat(STATE._replace(elapsed=0.3), U, 0.1, OBSTACLE, model(False, 0.3))
    with pytest.raises(ValueError, match="state.elapsed"):
        expected_next_state(STATE._replace(elapsed=0.3), [0.1], model(False, 0.3))
    with pytest.raises(ValueError, match="state.elapsed"):
        h_hat(STATE._replace(elapsed=-0.1), U, 0.1, OBSTACLE, model(False, 0.3))
    with pytest.raises(ValueError, match="u must be"):
        h_hat(STATE, np.array([np.inf, 0.0]), 0.1, OBSTACLE, model(False, 0.3))
    with pytest.raises(ValueError, match="weights"):
        PlacementError(np.zeros((2, 2)), np.array([0.5, 0.6]))
    with pytest.raises(ValueError, match="offset"):
        NextSample(-0.1)


@pytest.mark.parametrize("remaining", [0.03, 0.2])  # ends in this step's single support / after it
@pytest.mark.parametrize("offset", [0.0, 0.12])
def test_a_measured_push_in_progress_matches_the_ode(remaining, offset):
    """A push in progress at the sample (known acceleration for a known remaining time), no other
    randomness: h_hat is h of the hybrid LIP ODE's next position, and the mean is that position."""
    accel = np.array([3.1, -2.4])  # m/s^2
    state = STATE._replace(push_pending=False, push_accel=accel, push_remaining=remaining)
    m = TimedStepModel(CFG, PushWindow(0.0), NextSample(offset))
    for r in (0.05, 0.12, 0.3):
        p, _ = ode_next(
            state.com, state.com_vel, state.stance, U, r, offset, CFG.t_dsp, accel, (0.0, remaining)
        )
        ex = expected_next_state(state, [r], m)
        np.testing.assert_allclose(ex.const[0, 0:2] + ex.gain[0, 0:2] @ U, p, atol=1e-9, rtol=0)
        np.testing.assert_allclose(h_hat(state, U, r, OBSTACLE, m), OBSTACLE.signed_distance(p),
                                   atol=1e-9, rtol=0)  # fmt: skip


def test_a_measured_push_with_the_next_sample_at_the_next_push_end_matches_monte_carlo():
    """A measured push in progress (ending before the impact, as at the controller's commits) and
    the next sample at the next push's end: the mean against Monte-Carlo draws."""
    remaining = 0.04
    state = STATE._replace(
        push_pending=False, push_accel=np.array([2.0, 1.0]), push_remaining=remaining
    )
    m = TimedStepModel(CFG, PushWindow(0.3), NextSample(0.01, True))
    r, n = 0.12, 400_000
    rng = np.random.default_rng(3)
    start = rng.uniform(0.0, m.push.last_start, size=n)
    s = 0.01 + start + m.push.duration
    ns = next_state(state.com, state.com_vel, state.stance, r, s, CFG.lam, CFG.t_dsp)
    g = push_image(CFG.lam, CFG.t_dsp, r, s, 0.0, remaining)[:, 0]
    p = ns.const[:, 0:2] + ns.gain[:, 0:2] @ U + g[:, None] * state.push_accel
    ex = expected_next_state(state, [r], m)
    se = p.std(axis=0) / np.sqrt(n)
    assert np.all(np.abs(ex.const[0, 0:2] + ex.gain[0, 0:2] @ U - p.mean(axis=0)) < 4.5 * se)
