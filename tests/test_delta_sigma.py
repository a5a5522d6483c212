"""The appendix's constructive delta and sigma (testbed.stats.delta_sigma) against Monte-Carlo
ground truth and quadrature."""

import numpy as np
import pytest

from testbed.stats.delta_sigma import (
    ball_uniform_delta_sigma,
    box_uniform_delta_sigma,
    lipschitz_delta_sigma,
    triangle_delta_sigma,
)

R_OBSTACLE = np.sqrt(2.0) - 0.5  # smallest ||a|| in the delta/sigma checks (m)


def _dist_check(sample_b, min_norm_fn, delta, sigma, rng, n=200_000, radii=(R_OBSTACLE, 1.3, 3.0)):
    """Max over positions a of E[h] - min h and of Var(h) for h = ||a + b|| - r, with MC error
    bars."""
    b = sample_b(rng, n)  # (n, 2)
    for radius in radii:
        for theta in np.linspace(0.0, np.pi / 2, 13):
            a = radius * np.array([np.cos(theta), np.sin(theta)])
            h = np.hypot(a[0] + b[:, 0], a[1] + b[:, 1])
            mean, var = h.mean(), h.var()
            se_mean = h.std() / np.sqrt(n)
            se_var = np.std((h - mean) ** 2) / np.sqrt(n)
            assert mean + 4 * se_mean - min_norm_fn(a) <= delta
            assert var - 4 * se_var <= sigma**2


@pytest.mark.parametrize("dmax", [0.02, 0.1])
def test_box_values_by_monte_carlo(dmax):
    delta, sigma = box_uniform_delta_sigma(dmax)
    box_min = lambda a: np.linalg.norm(a + np.clip(-a, -dmax, dmax))  # noqa: E731, distance from -a to the box
    _dist_check(
        lambda g, n: g.uniform(-dmax, dmax, (n, 2)), box_min, delta, sigma, np.random.default_rng(3)
    )


@pytest.mark.parametrize("dmax", [0.02, 0.1])
def test_box_values_by_quadrature(dmax):
    """Gauss-Legendre on the box resolves Var(h) to ~1e-15; the margin below dmax^2/3 is
    ~(dmax/||a||)^2/60."""
    x, w = np.polynomial.legendre.leggauss(60)
    b1, b2, weight = dmax * x[:, None], dmax * x[None, :], np.outer(w, w) / 4
    ratios = []
    for radius in (R_OBSTACLE, 1.0, 2.0, 10.0):
        for theta in np.linspace(0.0, np.pi / 4, 10):
            h = np.hypot(radius * np.cos(theta) + b1, radius * np.sin(theta) + b2)
            mean = np.sum(weight * h)
            ratios.append(np.sum(weight * (h - mean) ** 2) / (dmax**2 / 3))
            a = radius * np.array([np.cos(theta), np.sin(theta)])
            assert mean - np.linalg.norm(a + np.clip(-a, -dmax, dmax)) <= np.sqrt(
                2
            ) * dmax + dmax**2 / (3 * radius)
    assert max(ratios) < 1.0
    assert (
        max(ratios) > 1.0 - (dmax / R_OBSTACLE) ** 2 / 30
    )  # holds, but barely: the linear term is tight


def _disk(rng, n, dmax):
    r, t = dmax * np.sqrt(rng.random(n)), rng.uniform(0, 2 * np.pi, n)
    return np.column_stack([r * np.cos(t), r * np.sin(t)])


@pytest.mark.parametrize("dmax", [0.02, 0.1])
def test_ball_values_by_monte_carlo(dmax):
    delta, sigma = ball_uniform_delta_sigma(dmax)
    assert (delta, sigma) == pytest.approx((5 / 3 * dmax, dmax / np.sqrt(2)))
    radii = (0.0, 0.5 * dmax, R_OBSTACLE, 3.0)  # the triangle argument needs no ||a|| >= r
    disk_min = lambda a: max(np.linalg.norm(a) - dmax, 0.0)  # noqa: E731
    _dist_check(
        lambda g, n: _disk(g, n, dmax),
        disk_min,
        delta,
        sigma,
        np.random.default_rng(4),
        radii=radii,
    )


def test_triangle_matches_ball_and_holds_for_truncated_gaussian():
    assert triangle_delta_sigma(2 / 30, 0.1, 0.005) == pytest.approx(ball_uniform_delta_sigma(0.1))
    rng = np.random.default_rng(5)
    dmax = 0.1
    b = rng.normal(0.0, 0.05, (600_000, 2))
    b = b[np.linalg.norm(b, axis=1) <= dmax][:200_000]  # radially truncated, still zero mean
    norms = np.linalg.norm(b, axis=1)
    delta, sigma = triangle_delta_sigma(norms.mean(), dmax, np.mean(norms**2))
    _dist_check(
        lambda g, n: b,
        lambda a: max(np.linalg.norm(a) - dmax, 0.0),
        delta,
        sigma,
        rng,
        n=len(b),
        radii=(0.0, 0.05, R_OBSTACLE),
    )


def test_lipschitz_values_by_monte_carlo():
    L, dmax = 2.0, 0.1
    delta, sigma = lipschitz_delta_sigma(L, dmax)
    assert (delta, sigma) == (pytest.approx(0.4), pytest.approx(0.2))
    rng = np.random.default_rng(6)
    # the two-point disturbance +-dmax e on a linear h is Popoviciu's equality case
    d = np.where(rng.random(200_000) < 0.5, -dmax, dmax)
    h = L * d
    assert h.var() == pytest.approx(sigma**2, rel=1e-3) and h.mean() - h.min() <= delta
    for fn in (
        lambda x: L * np.abs(x[:, 0] - 0.03),
        lambda x: L * np.sin(x[:, 0] + x[:, 1]) / np.sqrt(2),
    ):
        x = _disk(rng, 200_000, dmax)
        h = fn(x)
        assert h.mean() - h.min() <= delta and h.var() <= sigma**2


def test_box_delta_below_triangle_value():
    e_norm = 0.1 * (np.sqrt(2) + np.arcsinh(1.0)) / 3  # E||b|| on the box, ~0.765 dmax
    rng = np.random.default_rng(8)
    assert np.linalg.norm(rng.uniform(-0.1, 0.1, (400_000, 2)), axis=1).mean() == pytest.approx(
        e_norm, rel=2e-3
    )
    delta_tri, sigma_tri = triangle_delta_sigma(e_norm, np.sqrt(2) * 0.1, 2 / 3 * 0.01)
    delta_box, sigma_box = box_uniform_delta_sigma(0.1)
    assert (
        delta_tri == pytest.approx(0.21794, abs=1e-4)
        and delta_box < delta_tri
        and sigma_box < sigma_tri
    )
