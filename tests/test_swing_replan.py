"""Swing re-planning (``SwingClock(replan=True)``): the quintic segment's boundary conditions, the
reference's continuity at a new target or step time, and the landing error of a critically damped
PD tracker against the closed form of the path that moves at once."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controllers.swing import SwingClock, quintic_segment, segment_rows
from controllers.wbc.gains import WbcGains, pd

START, TARGET, T, H = np.array([0.0, 0.1, 0.0]), np.array([0.2, 0.3, 0.0]), 0.33, 0.07
MOVE = np.array([0.05, -0.04, 0.0])  # a late change of the target, m
TD_SPEED, LATE = 0.15, 0.4
POS, VEL, ACC = 0, 1, 2


def ref(clock, target, t):
    return clock.reference(START, target, t, H, TD_SPEED, LATE)


def test_quintic_segment_meets_its_boundary_conditions():
    rng = np.random.default_rng(0)
    for _ in range(20):
        p0, v0, a0, p1 = rng.normal(size=(4, 2))
        r = rng.uniform(0.02, 0.5)
        c = quintic_segment(p0, v0, a0, p1, r)
        np.testing.assert_allclose(segment_rows(c, 0.0), [p0, v0, a0], atol=1e-12)
        np.testing.assert_allclose(segment_rows(c, r), [p1, [0, 0], [0, 0]], atol=1e-8)
        eps, t = 1e-6, rng.uniform(0.1, 0.9) * r
        lo, mid, hi = (segment_rows(c, t + d) for d in (-eps, 0.0, eps))
        np.testing.assert_allclose((hi[POS] - lo[POS]) / (2 * eps), mid[VEL], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose((hi[VEL] - lo[VEL]) / (2 * eps), mid[ACC], rtol=1e-5, atol=1e-4)


def test_a_step_without_changes_follows_the_unplanned_path():
    plain, replan = SwingClock(T), SwingClock(T, replan=True)
    for t in np.linspace(0.0, T + 0.05, 23):
        np.testing.assert_allclose(ref(replan, TARGET, t), ref(plain, TARGET, t), atol=1e-12)


@pytest.mark.parametrize("t_move", [0.1, 0.2, 0.25])
def test_a_new_target_keeps_the_reference_continuous_and_lands_at_rest_on_it(t_move):
    clock = SwingClock(T, replan=True)
    for t in np.arange(0.0, t_move, 0.001):
        before = ref(clock, TARGET, t)
    before = ref(clock, TARGET, t_move)
    after = ref(clock, TARGET + MOVE, t_move)
    np.testing.assert_allclose(after, before, atol=1e-12)  # position, velocity and acceleration
    end = ref(clock, TARGET + MOVE, T)
    np.testing.assert_allclose(end[POS][:2], (TARGET + MOVE)[:2], atol=1e-12)
    np.testing.assert_allclose(end[VEL][:2], 0.0, atol=1e-9)
    np.testing.assert_allclose(end[ACC][:2], 0.0, atol=1e-6)
    # the path that moves at once jumps by the move times the quintic's progress
    plain = SwingClock(T)
    jump = ref(plain, TARGET + MOVE, t_move)[POS] - ref(plain, TARGET, t_move)[POS]
    s = t_move / T
    np.testing.assert_allclose(jump[:2], MOVE[:2] * s**3 * (10 - 15 * s + 6 * s * s), atol=1e-12)


def test_a_new_step_time_is_met_at_rest_on_the_target():
    clock = SwingClock(T, replan=True)
    ref(clock, TARGET, 0.1)
    clock.set_duration(0.15, 0.26)
    before = ref(clock, TARGET, 0.15)
    np.testing.assert_allclose(before[POS][:2], ref(SwingClock(T), TARGET, 0.15)[POS][:2], 1e-12)
    end = ref(clock, TARGET, 0.26)
    np.testing.assert_allclose(end[POS][:2], TARGET[:2], atol=1e-12)
    np.testing.assert_allclose(end[VEL][:2], 0.0, atol=1e-9)
    late = ref(clock, TARGET, 0.3)  # after the planned touchdown: at the target, descending
    np.testing.assert_allclose(late[POS][:2], TARGET[:2], atol=1e-12)
    np.testing.assert_allclose(late[VEL], [0.0, 0.0, -LATE], atol=1e-12)


@pytest.mark.parametrize("t_move", [T - 0.05, T - 0.001, T + 0.02])
def test_a_late_move_is_spread_over_the_minimum_segment(t_move):
    """A move less than ``min_segment`` before the planned touchdown (or after it) is the quintic
    from the path's state at the move to the target at rest ``min_segment`` later."""
    clock = SwingClock(T, replan=True, min_segment=0.08)
    for t in np.arange(0.0, t_move, 0.001):
        ref(clock, TARGET, t)
    state = ref(clock, TARGET, t_move)[:, :2]
    np.testing.assert_allclose(state, ref(SwingClock(T), TARGET, t_move)[:, :2], atol=1e-12)
    coef = quintic_segment(state[0], state[1], state[2], (TARGET + MOVE)[:2], 0.08)
    for tau in np.linspace(0.0, 0.12, 13):
        rows = ref(clock, TARGET + MOVE, t_move + tau)[:, :2]
        want = segment_rows(coef, min(tau, 0.08))
        np.testing.assert_allclose(rows, want, atol=1e-9)


def test_a_move_from_rest_peaks_at_the_quintics_acceleration():
    """From rest (after the planned touchdown) the re-planned segment's largest acceleration is
    the quintic's ``10 sqrt(3) / 3 * move / min_segment^2``."""
    clock = SwingClock(T, replan=True, min_segment=0.08)
    ref(clock, TARGET, T + 0.01)
    ref(clock, TARGET + MOVE, T + 0.02)
    peak = max(
        np.linalg.norm(ref(clock, TARGET + MOVE, T + 0.02 + tau)[ACC][:2])
        for tau in np.linspace(0.0, 0.08, 8001)
    )
    expected = 10 * np.sqrt(3) / 3 * np.linalg.norm(MOVE) / 0.08**2
    assert peak == pytest.approx(expected, rel=1e-6)


def _track(clock, t_move, wn):
    """A foot (double integrator, horizontal) under the whole-body controller's swing law:
    reference acceleration plus a critically damped PD on the error; the target moves by MOVE at
    ``t_move``. Returns the foot's position at the planned touchdown."""
    kp, kd = pd(wn)

    def rhs(t, y, target):
        r = ref(clock, target, t)
        p, v = y[:2], y[2:]
        return np.concatenate([v, r[ACC][:2] + kp * (r[POS][:2] - p) + kd * (r[VEL][:2] - v)])

    y = np.concatenate([START[:2], [0.0, 0.0]])
    for span, target in (((0.0, t_move), TARGET), ((t_move, T), TARGET + MOVE)):
        ref(clock, target, span[0])  # the change happens at t_move
        sol = solve_ivp(rhs, span, y, args=(target,), max_step=1e-3, rtol=1e-10, atol=1e-12)
        y = sol.y[:, -1]
    return y[:2]


@pytest.mark.parametrize("t_move", [0.2, 0.25])
def test_the_tracker_lands_short_of_a_moved_path_and_on_a_replanned_one(t_move):
    """Ground truth for the placement lag: with the path moved at once the error at the change is
    ``e0 = move b(s)`` in position and ``move b'(s) / T`` in velocity, and the PD closes it as
    ``(e0 + (e0' + wn e0) t) exp(-wn t)``; the re-planned path is tracked exactly."""
    wn = WbcGains().wn_swing
    s, r = t_move / T, T - t_move
    b = s**3 * (10 - 15 * s + 6 * s * s)
    db = 30 * s * s * (1 - s) ** 2 / T
    e0, de0 = MOVE[:2] * b, MOVE[:2] * db
    expected_short = (e0 + (de0 + wn * e0) * r) * np.exp(-wn * r)
    landed = _track(SwingClock(T), t_move, wn)
    np.testing.assert_allclose((TARGET + MOVE)[:2] - landed, expected_short, atol=1e-7)
    assert np.linalg.norm(expected_short) > 0.1 * np.linalg.norm(MOVE)  # a real lag
    landed = _track(SwingClock(T, replan=True), t_move, wn)
    np.testing.assert_allclose(landed, (TARGET + MOVE)[:2], atol=1e-7)
