"""The placement model of the moved swing path (controllers.timing.placement) against an
integration of the swing PD, its rows against the landing they stand for, and a walk whose feet
land where it predicts."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controllers.dtcbf import CircleObstacle, Halfspace
from controllers.swing import SwingClock
from controllers.timing.filter import choose_step
from controllers.timing.placement import SwingLag
from tests.test_timing_filter import LIMITS, MODELS, R_MAX, R_MIN, R_NOM, STATE, U_NOM, W_T

WN, HEIGHT = 25.0, 0.05
STANCE = np.array([0.1, 0.05])


def _track(clock, start, target, t0, t1, y0):
    """The foot (x, y) under the PD with feed-forward on ``clock``'s reference toward ``target``,
    from state ``y0`` = (pos (2,), vel (2,)) at ``t0`` to ``t1``."""

    def rhs(t, y):
        ref = clock.reference(start, target, t, HEIGHT, 0.0, 0.2)
        p, v = y[:2], y[2:]
        a = ref[2, :2] + 2.0 * WN * (ref[1, :2] - v) + WN * WN * (ref[0, :2] - p)
        return np.concatenate([v, a])

    sol = solve_ivp(rhs, (t0, t1), y0, rtol=1e-11, atol=1e-13, max_step=2e-3)
    return sol.y[:, -1]


CASES = [  # (decision time, remaining time after it, target move (2,)), s, s, m
    (0.12, 0.21, [0.04, -0.03]),
    (0.2, 0.1, [-0.02, 0.05]),
    (0.25, 0.06, [0.03, 0.01]),  # late: most of the move is left undone
    (0.2, 0.2, [0.0, 0.0]),  # a re-timing only
    (0.34, 0.05, [0.02, 0.02]),  # after the planned touchdown (phase 1)
]


def _decided(t_d, r, move, tau=None):
    """A 0.3 s swing tracked off its reference to ``t_d``, re-decided there to the footstep moved
    by ``move`` landing ``r`` later: its `SwingLag` then, the new footstep, and where the
    integrated PD has the foot ``tau`` (default ``r``) after the decision (from the stance
    foot)."""
    start = np.array([0.0, -0.15, 0.0])
    u_f = np.array([0.28, 0.12])  # from the stance foot
    target = np.array([*(STANCE + u_f), 0.0])
    clock = SwingClock(0.3)
    y0 = np.array([start[0] + 0.01, start[1] - 0.004, 0.05, -0.02])  # off the reference
    y = _track(clock, start, target, 0.0, t_d, y0)
    ref = clock.reference(start, target, t_d, HEIGHT, 0.0, 0.2)
    lag = SwingLag(WN, clock.phase(t_d), ref[0, :2] - y[:2], y[2:], target[:2] - start[:2], u_f)
    u = u_f + np.asarray(move)
    clock.set_duration(t_d, t_d + r)
    moved = np.array([*(STANCE + u), 0.0])
    landed = _track(clock, start, moved, t_d, t_d + (r if tau is None else tau), y)[:2] - STANCE
    return lag, u, landed


@pytest.mark.parametrize("t_d, r, move", CASES)
def test_landing_matches_the_integrated_pd(t_d, r, move):
    lag, u, landed = _decided(t_d, r, move)
    np.testing.assert_allclose(lag.placed(u, r), landed, atol=1e-8)
    kappa, eps = lag.gains([r])
    assert 0.0 <= kappa[0] < 1.0


@pytest.mark.parametrize("t_d, r, move", CASES[:3])
@pytest.mark.parametrize("share", [0.4, 0.8])
def test_early_landing_matches_the_integrated_pd(t_d, r, move, share):
    """Landing ``tau = share * r`` after the decision (the touchdown-time model's early
    touchdown): the foot where the integrated PD has it then, the reference short of its end."""
    tau = share * r
    lag, u, landed = _decided(t_d, r, move, tau)
    u_f = lag.u_force
    np.testing.assert_allclose(lag.placed(u, r, tau), landed, atol=1e-8)
    # the rows stand for that landing as well: affine in u with the same gains
    kappa, eps = lag.gains([r], [tau])
    np.testing.assert_allclose(u_f + (1 - kappa[0]) * (u - u_f) - eps[0], landed, atol=1e-8)
    # the planned touchdown is the limit tau -> r (exactly the same numbers at tau = r)
    np.testing.assert_allclose(lag.placed(u, r, r), lag.placed(u, r), atol=1e-14)
    with pytest.raises(ValueError, match="landing times"):
        lag.gains([r], [-0.01])


def test_rows_are_the_row_on_the_landing():
    rng = np.random.default_rng(1)
    lag = SwingLag(
        WN, 0.6, rng.normal(size=2) * 0.01, rng.normal(size=2) * 0.2, [0.4, 0.2], [0.3, 0.15]
    )
    r = np.array([0.05, 0.1, 0.2])
    rows = Halfspace(rng.normal(size=(3, 2)), rng.normal(size=3) * 0.1)
    moved = lag.rows(rows, r)
    for u in rng.normal(size=(5, 2)) * 0.2:
        for j, rj in enumerate(r):
            want = rows.a[j] @ lag.placed(u, rj) - rows.b[j]
            assert moved.a[j] @ u - moved.b[j] == pytest.approx(want, abs=1e-12)
    with pytest.raises(ValueError, match="remaining times"):
        lag.gains([-0.01])
    # a touchdown due now, late in the step: the foot lands where it is, whatever the command
    late = lag._replace(phase=1.2)
    np.testing.assert_allclose(late.placed([0.9, -0.4], 0.0), late.u_force - late.error, atol=1e-15)


def test_no_lag_left_is_the_commanded_filter():
    """At lift-off on the reference (phase 0, no error, at rest) the foot lands on the command:
    the filter's decision is the one without the model."""
    obstacle, model = CircleObstacle((1.6, 0.2), 0.3), MODELS["fixed"]
    lag = SwingLag(WN, 0.0, np.zeros(2), np.zeros(2), [0.3, 0.2], U_NOM)
    args = (STATE, U_NOM, R_NOM, obstacle, 0.9, model, R_MIN, R_MAX, LIMITS, 0.0, "left")
    plain = choose_step(*args, w_t=W_T)
    modelled = choose_step(*args, w_t=W_T, lag=lag)
    np.testing.assert_allclose(modelled.u, plain.u, atol=1e-12)
    assert modelled.r == plain.r and plain.placed is None
    np.testing.assert_allclose(modelled.landing, modelled.u, atol=1e-12)


def test_late_decision_commands_past_the_landing():
    """Late in the swing the filter commands beyond the footstep it needs: the landing, not the
    command, meets the row."""
    obstacle, model = CircleObstacle((1.6, 0.2), 0.3), MODELS["fixed"]
    lag = SwingLag(WN, 0.8, np.zeros(2), np.zeros(2), [0.3, -0.2], U_NOM)
    args = (STATE, U_NOM, R_NOM, obstacle, 0.9, model, R_MIN, R_MAX, LIMITS, 0.0, "left")
    plain = choose_step(*args, w_t=1e6)
    modelled = choose_step(*args, w_t=1e6, lag=lag)
    assert plain.active and plain.slack == 0.0 and modelled.slack == 0.0
    a, b = plain.row
    assert a @ modelled.landing >= b - 1e-12  # the landing meets the commanded filter's row
    assert np.linalg.norm(modelled.u - U_NOM) > np.linalg.norm(plain.u - U_NOM)


@pytest.mark.slow
def test_walk_lands_where_the_model_predicts():
    from experiments.timing_arms import ARMS  # noqa: PLC0415
    from testbed.study.trial import TrialConfig, trial_fn  # noqa: PLC0415 (imports mujoco)

    cfg = TrialConfig(dmax=0.2, alpha=0.99, steps=15, audit_states=0, **ARMS["aware_lag"].changes)
    rec = trial_fn(cfg.to_dict(), 0, np.random.SeedSequence(0, spawn_key=(0,)))
    placed = np.asarray(rec["timed_u_placed"], dtype=float)
    predicted = np.linalg.norm(placed - np.asarray(rec["timed_u_landing"]), axis=1)
    commanded = np.linalg.norm(placed - np.asarray(rec["timed_u_final"]), axis=1)
    ok = np.isfinite(predicted)
    assert ok.sum() >= 12
    assert np.median(predicted[ok]) < 0.3 * np.median(commanded[ok])
