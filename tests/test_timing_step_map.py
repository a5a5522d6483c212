"""The timed step map (controllers.timing.step_map) against integration of the LIP ODE, the HLIP
pre-impact map, and the (tau, 1/tau) form."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controllers import hlip
from controllers.timing.step_map import (
    dsp_window_image,
    flow_window_image,
    lip_flow_tau,
    next_state,
    push_image,
    tau_form,
)
from testbed.sim.pushes import Push, hlip_image

CFG = hlip.HlipConfig()
LAM = CFG.lam
COM, VEL, FOOT = np.array([0.31, -0.42]), np.array([0.52, 0.23]), np.array([0.2, -0.35])
R_GRID = np.linspace(0.0, 0.45, 10)  # remaining single-support times, s (0.1 s past T_SSP)


def ode_next(com, vel, foot, u, r, s, t_dsp, accel=np.zeros(2), window=(0.0, 0.0)):
    """Global COM position and velocity at the next sample by integrating the hybrid LIP ODE
    (single support about ``foot``, constant-velocity double support, single support about
    ``foot + u``) with ``accel`` added over the absolute ``window``."""
    t_next = r + t_dsp
    end = t_next + s
    phases = [(0.0, r, foot), (r, t_next, None), (t_next, end, foot + u)]
    breaks = sorted({0.0, r, t_next, end, *np.clip(window, 0.0, end)})
    y = np.concatenate([com, vel])
    for lo, hi in zip(breaks[:-1], breaks[1:]):
        if hi <= lo:
            continue
        mid = 0.5 * (lo + hi)
        pivot = next(f for a, b, f in phases if a <= mid <= b)
        a = accel if window[0] <= mid <= window[1] else np.zeros(2)

        def rhs(_t, y, pivot=pivot, a=a):
            pull = np.zeros(2) if pivot is None else LAM**2 * (y[:2] - pivot)
            return np.concatenate([y[2:], pull + a])

        sol = solve_ivp(rhs, (lo, hi), y, method="DOP853", rtol=1e-12, atol=1e-13)
        assert sol.success
        y = sol.y[:, -1]
    return y[:2], y[2:]


def mapped(u, r, s, t_dsp):
    ns = next_state(COM, VEL, FOOT, r, s, LAM, t_dsp)
    return ns.const + ns.gain @ u


@pytest.mark.parametrize("t_dsp", [0.0, 0.1])
@pytest.mark.parametrize("s", [0.0, 0.12, 0.33])
def test_map_matches_ode_for_every_duration(t_dsp, s):
    u = np.array([0.23, -0.27])
    x = next_state(COM, VEL, FOOT, R_GRID, s, LAM, t_dsp)  # vectorized over r
    for i, r in enumerate(R_GRID):
        p, v = ode_next(COM, VEL, FOOT, u, r, s, t_dsp)
        x3 = x.const[i] + x.gain[i] @ u
        np.testing.assert_allclose(x3[0:2], p, atol=1e-9, rtol=0)
        np.testing.assert_allclose(x3[2:4], p - (FOOT + u), atol=1e-9, rtol=0)
        np.testing.assert_allclose(x3[4:6], v, atol=1e-9, rtol=0)


WINDOWS = [  # absolute push windows (s after the sampling instant) relative to r, T_DSP, s
    lambda r, td, s: (0.3 * r, 0.3 * r + 0.05),  # inside the first single support (if it fits)
    lambda r, td, s: (max(r - 0.02, 0.0), r + 0.03),  # across the impact (and the DSP)
    lambda r, td, s: (r + 0.25 * td, r + 0.75 * td),  # inside the DSP
    lambda r, td, s: (r + td + 0.01, r + td + 0.06),  # in the next single support, maybe cut
    lambda r, td, s: (0.0, r + td + s + 0.2),  # over everything, past the next sample
]


@pytest.mark.parametrize("t_dsp", [0.0, 0.1])
@pytest.mark.parametrize("window", range(len(WINDOWS)))
def test_push_image_matches_ode_over_any_window(t_dsp, window):
    u, s, accel = np.array([0.18, 0.21]), 0.2, np.array([3.0, -4.0])
    for r in R_GRID:
        t0, t1 = WINDOWS[window](r, t_dsp, s)
        p, v = ode_next(COM, VEL, FOOT, u, r, s, t_dsp, accel, (t0, t1))
        g = push_image(LAM, t_dsp, r, s, t0, t1)
        x3 = mapped(u, r, s, t_dsp)
        np.testing.assert_allclose(x3[0:2] + g[0] * accel, p, atol=1e-9, rtol=0)
        np.testing.assert_allclose(x3[4:6] + g[1] * accel, v, atol=1e-9, rtol=0)


def test_push_image_is_pushes_hlip_image_on_the_scenario_window():
    for start in np.linspace(0.0, 0.28, 8):
        push = Push(start, 0.05, np.array([0.15, -0.1]))
        a = push.dv / push.duration
        d = hlip_image(push, LAM, CFG.t_ssp)
        g = flow_window_image(LAM, start, start + 0.05, CFG.t_ssp)
        np.testing.assert_allclose(np.concatenate([g[0] * a, g[1] * a]), d, atol=1e-15)
        # The same push seen from the step's start with r = T_SSP and the next sample at impact.
        g2 = push_image(LAM, 0.0, CFG.t_ssp, 0.0, start, start + 0.05)
        np.testing.assert_allclose(g2, g, atol=1e-15)


def test_dsp_window_is_constant_acceleration():
    np.testing.assert_allclose(dsp_window_image(0.0, 0.1, 0.1), [0.005, 0.1], atol=1e-16)
    np.testing.assert_allclose(dsp_window_image(0.02, 0.05, 0.1), [0.5 * (0.08**2 - 0.05**2), 0.03])


@pytest.mark.parametrize("t_dsp", [0.0, 0.08])
def test_reduces_to_the_planar_hlip_map(t_dsp):
    cfg = hlip.HlipConfig(t_dsp=t_dsp)
    a_mat, b_mat, _ = hlip.planar_matrices(cfg)
    u = np.array([0.21, -0.24])
    # Sampled at a pre-impact instant (r = 0), next sample at the next pre-impact (s = T_SSP).
    x = np.concatenate([COM, COM - FOOT, VEL])
    ns = next_state(COM, VEL, FOOT, 0.0, cfg.t_ssp, cfg.lam, t_dsp)
    np.testing.assert_allclose(ns.const + ns.gain @ u, a_mat @ x + b_mat @ u, atol=1e-12)
    np.testing.assert_allclose(ns.gain, b_mat, atol=1e-12)
    # Sampled at the step's start (elapsed 0, r = T_SSP): the planar map after the flow to impact.
    c_pre, v_pre = (hlip.lip_flow(cfg.lam, cfg.t_ssp) @ np.stack([COM - FOOT, VEL])).reshape(2, 2)
    x_pre = np.concatenate([FOOT + c_pre, c_pre, v_pre])
    ns = next_state(COM, VEL, FOOT, cfg.t_ssp, cfg.t_ssp, cfg.lam, t_dsp)
    np.testing.assert_allclose(ns.const + ns.gain @ u, a_mat @ x_pre + b_mat @ u, atol=1e-12)


def test_linear_in_tau_and_inverse_tau():
    s, t_dsp = 0.17, 0.05
    k0, k_tau, k_inv = tau_form(COM, VEL, FOOT, s, LAM, t_dsp)
    tau = np.exp(LAM * R_GRID)
    const = next_state(COM, VEL, FOOT, R_GRID, s, LAM, t_dsp).const
    np.testing.assert_allclose(k0 + tau[:, None] * k_tau + k_inv / tau[:, None], const, atol=1e-12)
    # k_tau is the DCM's part and k_inv the converging mode's: a state on the converging mode
    # (xi0 = 0) has no tau term.
    vel_conv = -LAM * (COM - FOOT)
    _, k_tau0, _ = tau_form(COM, vel_conv, FOOT, s, LAM, t_dsp)
    np.testing.assert_allclose(k_tau0, 0.0, atol=1e-14)
    # Not linear in r itself: the second difference over an even r grid does not vanish.
    assert np.abs(np.diff(const[:, 0], 2)).max() > 1e-3


def test_lip_flow_tau_is_lip_flow():
    t = np.linspace(0.0, 0.5, 11)
    np.testing.assert_allclose(
        lip_flow_tau(LAM, np.exp(LAM * t)), hlip.lip_flow(LAM, t), atol=1e-13
    )


def test_bad_times_raise():
    with pytest.raises(ValueError, match="r must be"):
        next_state(COM, VEL, FOOT, -0.1, 0.2, LAM)
    with pytest.raises(ValueError, match="s must be"):
        next_state(COM, VEL, FOOT, 0.1, np.nan, LAM)
    with pytest.raises(ValueError, match="t0 <= t1"):
        push_image(LAM, 0.0, 0.2, 0.2, 0.1, 0.05)
    with pytest.raises(ValueError, match="push window"):
        flow_window_image(LAM, 0.1, 0.4, 0.3)
