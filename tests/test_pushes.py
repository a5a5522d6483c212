"""Pushes: the HLIP image against numerical integration, the force's impulse, the sampling law."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.integrate import solve_ivp

from controllers import hlip
from testbed.sim.pushes import (
    Push,
    PushConfig,
    hlip_image,
    position_gain_range,
    push_force,
    sample_push,
)

LAM = hlip.HlipConfig().lam  # 1/s, z0 = 0.62 m
T_SSP = 0.33


def _integrated_image(push: Push, lam: float, t_ssp: float) -> np.ndarray:
    """LIP ``c'' = lam^2 c + a(t)`` from zero, a = dv / duration on [t0, t1], integrated to t_ssp.

    The LIP is linear, so the push's effect on the pre-impact state is this zero-start response.
    """
    t0, t1 = push.start, push.start + push.duration
    acc = push.dv / push.duration

    def rhs(force):
        return lambda t, x: np.concatenate([x[2:], lam**2 * x[:2] + force])

    x = np.zeros(4)  # [c_x, c_y, v_x, v_y]; zero before the push starts
    for (a, b), force in (((t0, t1), acc), ((t1, t_ssp), np.zeros(2))):
        if b > a:
            x = solve_ivp(rhs(force), (a, b), x, method="DOP853", rtol=1e-13, atol=1e-15).y[:, -1]
    return x


@pytest.mark.parametrize("seed", range(5))
def test_hlip_image_matches_integration(seed):
    rng = np.random.default_rng(seed)
    config = PushConfig(dmax=0.3, t_ssp=T_SSP)
    for _ in range(4):
        push = sample_push(rng, config)
        np.testing.assert_allclose(
            hlip_image(push, LAM, T_SSP), _integrated_image(push, LAM, T_SSP), rtol=0, atol=1e-9
        )


def test_hlip_image_edge_starts_and_linearity():
    dv = np.array([0.2, -0.1])
    for start in (0.0, T_SSP - 0.05):  # earliest start, and a push ending exactly at the impact
        push = Push(start, 0.05, dv)
        np.testing.assert_allclose(
            hlip_image(push, LAM, T_SSP), _integrated_image(push, LAM, T_SSP), rtol=0, atol=1e-9
        )
    a, b = (
        hlip_image(Push(0.1, 0.05, dv), LAM, T_SSP),
        hlip_image(Push(0.1, 0.05, 2 * dv), LAM, T_SSP),
    )
    np.testing.assert_allclose(b, 2 * a, rtol=1e-15)
    # A vanishing duration is an impulse dv at t0: dc = dv sinh(lam (T - t0)) / lam, dv' = dv
    # cosh(...)
    imp = hlip_image(Push(0.1, 1e-7, dv), LAM, T_SSP)
    tau = T_SSP - 0.1
    np.testing.assert_allclose(
        imp, np.concatenate([dv * np.sinh(LAM * tau) / LAM, dv * np.cosh(LAM * tau)]), rtol=1e-5
    )


def test_push_force_impulse_is_m_dv():
    rng = np.random.default_rng(0)
    config = PushConfig(dmax=0.25)
    for mass in (30.6, 12.345, 1.0):
        for _ in range(50):
            push = sample_push(rng, config)
            force = push_force(push, mass)
            assert force.shape == (3,) and force[2] == 0.0
            np.testing.assert_allclose(
                force[:2] * push.duration, mass * push.dv, rtol=4e-16, atol=0
            )


N_MC = 40_000


@pytest.fixture(scope="module")
def samples():
    config = PushConfig(dmax=0.2, duration=0.05, t_ssp=T_SSP)
    rng = np.random.default_rng(12345)
    pushes = [sample_push(rng, config) for _ in range(N_MC)]
    dv = np.array([p.dv for p in pushes])
    start = np.array([p.start for p in pushes])
    return config, dv, start, np.array([p.duration for p in pushes])


def test_sample_push_moments(samples):
    """Tolerances: 5 standard errors of each Monte-Carlo mean (seeded, so this is deterministic)."""
    config, dv, start, duration = samples
    dmax, n = config.dmax, len(dv)
    r2 = np.sum(dv**2, axis=1)
    assert np.all(r2 <= dmax**2 * (1 + 1e-12))
    # ||dv||^2 = dmax^2 U with U uniform: mean dmax^2 / 2, sd dmax^2 / sqrt(12)
    assert abs(r2.mean() - dmax**2 / 2) < 5 * dmax**2 / np.sqrt(12 * n)
    # Components: mean 0, var dmax^2 / 4, uncorrelated.
    sd_comp = dmax / 2
    assert np.all(np.abs(dv.mean(axis=0)) < 5 * sd_comp / np.sqrt(n))
    np.testing.assert_allclose(
        dv.var(axis=0), dmax**2 / 4, rtol=5 * np.sqrt(2 / 3) * 2 / np.sqrt(n) + 0.01
    )
    assert abs(np.mean(dv[:, 0] * dv[:, 1])) < 5 * dmax**2 / 6 / np.sqrt(n)
    # Uniform angle: the first circular moments vanish (sd of cos(k theta) is 1/sqrt(2)).
    theta = np.arctan2(dv[:, 1], dv[:, 0])
    for k in (1, 2, 3):
        assert abs(np.mean(np.cos(k * theta))) < 5 / np.sqrt(2 * n)
        assert abs(np.mean(np.sin(k * theta))) < 5 / np.sqrt(2 * n)
    assert stats.kstest((theta + np.pi) / (2 * np.pi), "uniform").pvalue > 1e-3
    # Uniform in the disk: (r / dmax)^2 is uniform on [0, 1].
    assert stats.kstest(r2 / dmax**2, "uniform").pvalue > 1e-3
    # Start uniform in [0, T_SSP - duration]: the push ends before the planned impact.
    assert np.all(duration == config.duration)
    hi = config.t_ssp - config.duration
    assert start.min() >= 0 and start.max() <= hi
    assert stats.kstest(start / hi, "uniform").pvalue > 1e-3
    assert abs(start.mean() - hi / 2) < 5 * hi / np.sqrt(12 * n)


def test_sample_push_is_reproducible_and_zero_dmax():
    a = [sample_push(np.random.default_rng(3), PushConfig(0.1)) for _ in range(2)]
    assert a[0].start == a[1].start and np.array_equal(a[0].dv, a[1].dv)
    p = sample_push(np.random.default_rng(3), PushConfig(0.0))
    assert np.array_equal(p.dv, np.zeros(2))


def test_push_given_not_started_is_the_scenarios_push_conditioned():
    """``sample_push(..., earliest)``: the law of the scenario's push given ``start >= earliest``,
    against its definition (rejection from the scenario's draws, two-sample KS) and its closed form
    (start uniform on ``[earliest, T - duration]``, ``dv`` still uniform in the disk)."""
    config, earliest, n = PushConfig(dmax=0.2, t_ssp=T_SSP), 0.23, 4000
    hi = config.t_ssp - config.duration
    rng = np.random.default_rng(21)
    drawn = [sample_push(rng, config, earliest) for _ in range(n)]
    start = np.array([p.start for p in drawn])
    dv = np.array([p.dv for p in drawn])
    kept = [p for p in (sample_push(rng, config) for _ in range(30 * n)) if p.start >= earliest]
    assert len(kept) > n  # about (hi - earliest) / hi = 18 % of the draws
    ref_start = np.array([p.start for p in kept])
    ref_dv = np.array([p.dv for p in kept])
    assert start.min() >= earliest and start.max() <= hi
    assert stats.kstest((start - earliest) / (hi - earliest), "uniform").pvalue > 1e-3
    assert stats.ks_2samp(start, ref_start).pvalue > 1e-3
    r2, theta = np.sum(dv**2, axis=1) / config.dmax**2, np.arctan2(dv[:, 1], dv[:, 0])
    assert stats.kstest(r2, "uniform").pvalue > 1e-3
    assert stats.kstest((theta + np.pi) / (2 * np.pi), "uniform").pvalue > 1e-3
    assert stats.ks_2samp(r2, np.sum(ref_dv**2, axis=1) / config.dmax**2).pvalue > 1e-3
    assert abs(stats.pearsonr(start, r2).statistic) < 5 / np.sqrt(n)  # independent of the start
    # earliest = 0 is the scenario's draw, bit for bit; outside the window is refused.
    a = sample_push(np.random.default_rng(4), config)
    b = sample_push(np.random.default_rng(4), config, 0.0)
    assert a.start == b.start and np.array_equal(a.dv, b.dv)
    for bad in (-0.01, hi + 0.01):
        with pytest.raises(ValueError, match="earliest"):
            sample_push(rng, config, bad)


def test_position_gain_range_bounds_random_pushes():
    config = PushConfig(dmax=0.3, t_ssp=T_SSP)
    lo, hi = position_gain_range(LAM, config)
    assert 0 < lo < hi
    rng = np.random.default_rng(1)
    gains = []
    for _ in range(2000):
        push = sample_push(rng, config)
        norm = np.linalg.norm(push.dv)
        if norm > 1e-6:
            gains.append(np.linalg.norm(hlip_image(push, LAM, T_SSP)[:2]) / norm)
    gains = np.array(gains)
    assert np.all(gains >= lo * (1 - 1e-12)) and np.all(gains <= hi * (1 + 1e-12))
    assert gains.min() < lo * 1.05 and gains.max() > hi * 0.95  # the range is tight
    # The direction of d_p is that of dv (each axis is its own LIP).
    push = Push(0.1, 0.05, np.array([0.3, -0.4]))
    d = hlip_image(push, LAM, T_SSP)
    assert abs(d[0] * push.dv[1] - d[1] * push.dv[0]) < 1e-15
