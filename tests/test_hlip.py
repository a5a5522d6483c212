"""HLIP step-to-step maps against numerical integration of the LIP ODE."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controllers import hlip

Z0, T_SSP, G = 0.62, 0.33, 9.81
CFG = hlip.HlipConfig(Z0, T_SSP, 0.0, G)


def _integrate_step(x, u, z0, t_ssp, t_dsp, g):
    """Impact (c -> c - u), DSP at constant velocity, then SSP integrated with scipy."""
    lam2 = g / z0
    c, v = x[0] - u, x[1]
    c += v * t_dsp
    sol = solve_ivp(
        lambda t, s: [s[1], lam2 * s[0]],
        (0.0, t_ssp),
        [c, v],
        rtol=1e-12,
        atol=1e-13,
        method="DOP853",
    )
    return sol.y[:, -1]


@pytest.mark.parametrize("t_dsp", [0.0, 0.1])
@pytest.mark.parametrize("z0,t_ssp", [(Z0, T_SSP), (0.9, 0.4)])
def test_step_map_matches_integration(z0, t_ssp, t_dsp):
    a, b = hlip.step_matrices(hlip.HlipConfig(z0, t_ssp, t_dsp, G))
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, u = rng.normal(size=2) * 0.2, rng.normal() * 0.2
        np.testing.assert_allclose(
            a @ x + b[:, 0] * u, _integrate_step(x, u, z0, t_ssp, t_dsp, G), atol=1e-9
        )


def test_paper_code_matrix_is_the_documented_bug():
    a_exact, _ = hlip.step_matrices(CFG)
    a_legacy, _ = hlip.paper_code_step_matrices(CFG)
    np.testing.assert_allclose(a_exact, [[1.99258, 0.43328], [6.85556, 1.99258]], atol=1e-5)
    np.testing.assert_allclose(a_legacy, [[1.99258, 0.61134], [7.92599, 1.99258]], atol=1e-5)
    assert np.linalg.det(a_exact) == pytest.approx(1.0, abs=1e-12)
    assert np.linalg.det(a_legacy) == pytest.approx(-0.875, abs=1e-3)
    # The legacy map disagrees with the ODE; the exact one does not.
    x, u = np.array([0.05, 0.3]), 0.1
    truth = _integrate_step(x, u, Z0, T_SSP, 0.0, G)
    b_legacy = hlip.paper_code_step_matrices(CFG)[1]
    assert np.abs(a_legacy @ x + b_legacy[:, 0] * u - truth).max() > 1e-2


def test_eigenvalues_are_exp_plus_minus_lambda_t():
    a, _ = hlip.step_matrices(CFG)
    lam = np.sqrt(G / Z0)
    np.testing.assert_allclose(
        np.sort(np.linalg.eigvals(a).real), np.exp([-lam * T_SSP, lam * T_SSP]), rtol=1e-12
    )


@pytest.mark.parametrize("t_dsp", [0.0, 0.1])
def test_deadbeat_gain_is_nilpotent(t_dsp):
    cfg = hlip.HlipConfig(Z0, T_SSP, t_dsp, G)
    a, b = hlip.step_matrices(cfg)
    k = hlip.deadbeat_gain(cfg)
    closed = a + b @ k[None, :]
    np.testing.assert_allclose(closed @ closed, 0.0, atol=1e-12)


def test_period1_orbit_is_a_fixed_point_with_sigma1_slope():
    x, u = hlip.period1_orbit(0.3, CFG)
    assert _integrate_step(x, u, Z0, T_SSP, 0.0, G) == pytest.approx(x, abs=1e-9)
    sigma1, _ = hlip.orbit_constants(CFG)
    assert x[1] / x[0] == pytest.approx(sigma1, rel=1e-9)
    assert x[0] == pytest.approx(u / 2, rel=1e-9)


def test_period2_orbit_alternates_with_sigma2_slope():
    x1, x2, u1, u2 = hlip.period2_orbit(0.1, 0.2, CFG)
    y = _integrate_step(x1, u1, Z0, T_SSP, 0.0, G)
    np.testing.assert_allclose(y, x2, atol=1e-9)
    np.testing.assert_allclose(_integrate_step(y, u2, Z0, T_SSP, 0.0, G), x1, atol=1e-9)
    x1, _, _, _ = hlip.period2_orbit(0.0, 0.2, CFG)
    _, sigma2 = hlip.orbit_constants(CFG)
    assert x1[1] / x1[0] == pytest.approx(sigma2, rel=1e-9)


def test_planar_model_global_position_is_foot_plus_offset():
    a, b, d = hlip.planar_matrices()
    rng = np.random.default_rng(1)
    x, u = rng.normal(size=6) * 0.1, rng.normal(size=2) * 0.1
    y = a @ x + b @ u
    foot = x[hlip.P] - x[hlip.C]
    np.testing.assert_allclose(y[hlip.P], foot + u + y[hlip.C], atol=1e-12)


@pytest.mark.parametrize("bad", [dict(z0=-1.0), dict(t_ssp=0.0), dict(t_dsp=-0.1), dict(z0=np.nan)])
def test_bad_parameters_raise(bad):
    args = dict(z0=Z0, t_ssp=T_SSP, t_dsp=0.0, g=G) | bad
    with pytest.raises(ValueError):
        hlip.step_matrices(hlip.HlipConfig(**args))


@pytest.mark.parametrize("pole", [0.0, 0.3, 0.7])
def test_stepping_gain_places_both_poles(pole):
    a, b = hlip.step_matrices(CFG)
    k = hlip.stepping_gain(CFG, pole=pole)
    np.testing.assert_allclose(np.linalg.eigvals(a + b @ k[None, :]), [pole, pole], atol=1e-6)
    if pole == 0.0:
        np.testing.assert_allclose(k, hlip.deadbeat_gain(CFG), atol=1e-12)
    with pytest.raises(ValueError):
        hlip.stepping_gain(CFG, pole=1.0)
