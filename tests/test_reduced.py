"""Reduced-order Figure 1 Monte-Carlo: against a per-trial reference loop, seeds, and the published
numbers."""

import dataclasses

import numpy as np
import pytest
from scipy import integrate, stats

from controllers import dtcbf, hlip
from testbed.reduced import disturbances
from testbed.reduced import model as reduced

SC = reduced.Scenario()
K = SC.steps

# The paper code's published Figure 1 numbers at K = 75, 1000 trials (reference-facts.md), legacy
# model.
PUBLISHED = {  # (alpha, dmax): (failure rate, Freedman bound)
    (0.9, 0.001): (0.0, 0.998),
    (0.9, 0.01): (0.297, 1.0),
    (0.9, 0.05): (0.840, 1.0),
    (0.9, 0.1): (0.883, 1.0),
    (0.95, 0.001): (0.0, 0.0065),
    (0.95, 0.01): (0.001, 0.934),
    (0.95, 0.05): (0.458, 0.997),
    (0.95, 0.1): (0.658, 0.999),
    (0.999, 0.001): (0.0, 0.0),
    (0.999, 0.01): (0.0, 1.3e-24),
    (0.999, 0.05): (0.0, 0.0193),
    (0.999, 0.1): (0.032, 0.323),
}


def _draws(dist, dmax, trials, steps, seed_seq):
    """The disturbances (trials, K, 4) `simulate` draws from ``seed_seq``: one ``sample`` of all
    trials per step, in step order."""
    d = disturbances.make_disturbance(dist, dmax)
    rng = np.random.default_rng(seed_seq)
    out = np.empty((trials, steps, 4))
    for k in range(steps):
        out[:, k] = d.sample(rng, trials)
    return out


def _reference_loop(scenario, alpha, d, legacy):
    """Plain per-trial loop with the library's small functions: nominal, projection, x' = Ax + Bu +
    Dd."""
    m = reduced.model(scenario, legacy)
    obs = scenario.obstacle
    trials, steps, _ = d.shape
    paths = np.empty((trials, steps + 1, 2))
    for i in range(trials):
        x = scenario.initial_state()
        paths[i, 0] = x[hlip.P]
        for k in range(steps):
            u_nom = hlip.velocity_tracking_step(x, np.asarray(scenario.v_des), m.a, m.b)
            u, _ = dtcbf.project_footstep(x, u_nom, obs, alpha, m.A, m.B)
            x = m.A @ x + m.B @ u + m.D @ d[i, k]
            paths[i, k + 1] = x[hlip.P]
    return paths


def test_scenario_constants():
    assert K == 75
    x0 = SC.initial_state()
    assert SC.obstacle.signed_distance(x0[hlip.P]) == pytest.approx(0.88856, abs=1e-5)
    lam = np.sqrt(9.81 / 0.62)
    np.testing.assert_allclose(x0[2:4], 0.0165)
    np.testing.assert_allclose(x0[4:6], lam * np.tanh(lam * 0.33 / 2) * 0.0165)


@pytest.mark.parametrize("legacy", [False, True])
@pytest.mark.parametrize("dist", ["box", "ball"])
def test_vectorized_equals_reference_loop(legacy, dist):
    d = _draws(dist, 0.05, 6, K, np.random.SeedSequence(7))
    res = reduced.simulate(SC, 0.95, 0.05, 6, dist, disturbances=d, legacy=legacy)
    ref = _reference_loop(SC, 0.95, d, legacy)
    np.testing.assert_allclose(res.paths, ref, rtol=0, atol=1e-12)
    h_ref = SC.obstacle.signed_distance(ref)
    np.testing.assert_allclose(res.h, h_ref, atol=1e-12)
    first = np.maximum.accumulate(h_ref < 0, axis=1)
    np.testing.assert_array_equal(res.failures, first.sum(axis=0))


def test_internal_randomness_is_one_draw_per_step():
    ss = np.random.SeedSequence(11)
    a = reduced.simulate(SC, 0.9, 0.05, 300, "truncnorm", ss)
    b = reduced.simulate(
        SC,
        0.9,
        0.05,
        300,
        "truncnorm",
        disturbances=_draws("truncnorm", 0.05, 300, K, ss),
    )
    np.testing.assert_array_equal(a.failures, b.failures)
    np.testing.assert_array_equal(a.paths, b.paths)


@pytest.mark.parametrize("legacy", [False, True])
def test_undisturbed_never_fails_and_hbar_condition_holds(legacy):
    res = reduced.simulate(SC, 0.9, 0.0, 3, "ball", np.random.SeedSequence(0), legacy=legacy)
    assert res.failures.max() == 0 and res.bound().max() == 0.0
    np.testing.assert_array_equal(res.paths[0], res.paths[2])  # nothing random
    p, h = res.paths[0], res.h[0]
    e = SC.obstacle.normal(p[:-1])
    hbar_next = np.einsum("ki,ki->k", e, p[1:] - SC.obstacle.rho) - SC.obstacle_radius
    assert np.all(hbar_next >= 0.9 * h[:-1] - 1e-12)
    assert np.all(h[1:] >= hbar_next - 1e-12)  # the halfspace is conservative
    assert res.active.max() > 0  # the filter did act (the nominal walks into the obstacle)
    assert (
        p[-1, 1] > SC.obstacle_center[1] + 0.5
    )  # and the robot slides around the disk's upper side


def test_exact_and_legacy_differ():
    d = _draws("box", 0.01, 200, K, np.random.SeedSequence(3))
    ex = reduced.simulate(SC, 0.9, 0.01, 200, "box", disturbances=d)
    lg = reduced.simulate(SC, 0.9, 0.01, 200, "box", disturbances=d, legacy=True)
    assert np.abs(ex.paths - lg.paths).max() > 0.1
    ex0 = reduced.simulate(SC, 0.9, 0.0, 1, "box", np.random.SeedSequence(0))
    lg0 = reduced.simulate(SC, 0.9, 0.0, 1, "box", np.random.SeedSequence(0), legacy=True)
    assert np.abs(ex0.paths - lg0.paths).max() > 0.05
    # Before the filter acts, exact undisturbed walking is on the period-1 orbit with pre-impact
    # velocity v_des: steps of u* = 2 v_des / sigma1 (mean speed 0.088 m/s, below the pre-impact 0.1
    # m/s).
    sigma1, _ = hlip.orbit_constants(SC.hlip)
    first_active = int(np.argmax(ex0.active > 0))
    assert first_active >= 3
    np.testing.assert_allclose(
        np.diff(ex0.paths[0, 1 : first_active + 1], axis=0), 2 * 0.1 / sigma1, rtol=1e-9
    )


def test_same_seed_same_numbers_and_cells_independent_of_order():
    g1 = reduced.run_grid(SC, alphas=(0.9, 0.95), dmaxs=(0.01, 0.05), trials=200, seed=5)
    g2 = reduced.run_grid(SC, alphas=(0.95, 0.9), dmaxs=(0.05, 0.01), trials=200, seed=5)
    g3 = reduced.run_grid(SC, alphas=(0.9,), dmaxs=(0.05,), trials=200, seed=5)
    for key, r in g1.items():
        np.testing.assert_array_equal(r.failures, g2[key].failures)
        np.testing.assert_array_equal(r.paths, g2[key].paths)
    np.testing.assert_array_equal(g3[(0.9, 0.05)].h_min, g1[(0.9, 0.05)].h_min)
    other = reduced.run_grid(SC, alphas=(0.9,), dmaxs=(0.05,), trials=200, seed=6)[(0.9, 0.05)]
    assert not np.array_equal(other.h_min, g1[(0.9, 0.05)].h_min)
    # Different cells draw different streams.
    root = np.random.SeedSequence(5)
    draws = [np.random.default_rng(reduced.cell_seed(root, a, d)).random(4) for a, d in g1]
    assert len({tuple(x) for x in draws}) == len(draws)


def test_legacy_reproduces_published_numbers():
    """All 12 cells at 1000 trials: rates compatible with the published ones, bounds to ~3
    digits."""
    grid = reduced.run_grid(SC, trials=1000, seed=0, legacy=True, n_paths=1)
    for (alpha, dmax), (rate, bound) in PUBLISHED.items():
        res = grid[(alpha, dmax)]
        ours = int(res.failures[-1])
        theirs = round(rate * 1000)
        p = stats.fisher_exact([[ours, 1000 - ours], [theirs, 1000 - theirs]]).pvalue
        assert p > 1e-3, (alpha, dmax, ours, theirs)
        b = res.bound()[-1]
        if bound == 1.0:
            assert b > 0.9995
        elif bound > 1e-3:
            assert b == pytest.approx(bound, rel=2e-3, abs=5e-4)
        else:
            assert b == pytest.approx(bound, rel=0.05, abs=1e-30)


def test_freedman_curve_and_validation():
    res = reduced.simulate(SC, 0.999, 0.1, 10, "box", np.random.SeedSequence(0))
    bnd = res.bound()
    assert bnd[0] == 0 and np.all(np.diff(bnd) >= 0) and bnd[-1] == pytest.approx(0.323, abs=1e-3)
    with pytest.raises(ValueError, match="trials"):
        reduced.simulate(SC, 0.9, 0.1, 0, "box", np.random.SeedSequence(0))
    with pytest.raises(ValueError, match="alpha"):
        reduced.simulate(SC, 1.5, 0.1, 5, "box", np.random.SeedSequence(0))
    with pytest.raises(ValueError, match="shape"):
        reduced.simulate(SC, 0.9, 0.1, 5, "box", disturbances=np.zeros((5, 3, 4)))
    with pytest.raises(ValueError, match="seed_seq"):
        reduced.simulate(SC, 0.9, 0.1, 5, "box")


# --------------------------------------------------------------------------------------------------
# Disturbance distributions.


@pytest.mark.parametrize("name", disturbances.DISTRIBUTIONS)
def test_disturbance_support_mean_and_moments(name):
    d = disturbances.make_disturbance(name, 0.1)
    x = d.sample(np.random.default_rng(0), 200_000)
    assert x.shape == (200_000, 4)
    np.testing.assert_allclose(x.mean(axis=0), 0.0, atol=1e-3)
    mean, max_norm, mean_sq = d.position_moments()
    for part in (x[:, :2], x[:, 2:]):
        r = np.hypot(part[:, 0], part[:, 1])
        assert r.max() <= max_norm + 1e-15
        assert r.mean() == pytest.approx(mean, rel=5e-3)
        assert (r**2).mean() == pytest.approx(mean_sq, rel=1e-2)
    delta, sigma = d.delta_sigma()
    expected = {
        "box": (0.2, 0.1 / np.sqrt(3)),
        "ball": (0.5 / 3, 0.1 / np.sqrt(2)),
        "truncnorm": (mean + 0.1, np.sqrt(mean_sq)),
    }[name]
    np.testing.assert_allclose((delta, sigma), expected, rtol=1e-12)


def test_truncnorm_moments_by_quadrature_and_shape():
    s, radius = 0.05, 0.1
    pdf = lambda r: r * np.exp(-(r**2) / (2 * s**2))  # noqa: E731 (unnormalized truncated Rayleigh)
    z = integrate.quad(pdf, 0, radius)[0]
    mean, mean_sq = disturbances.truncated_rayleigh_moments(s, radius)
    assert mean == pytest.approx(integrate.quad(lambda r: r * pdf(r), 0, radius)[0] / z, rel=1e-12)
    assert mean_sq == pytest.approx(
        integrate.quad(lambda r: r * r * pdf(r), 0, radius)[0] / z, rel=1e-12
    )
    # Each component of the (untruncated) Gaussian has std dmax / 2: check one quantile of a
    # component.
    x = disturbances.make_disturbance("truncnorm", 0.1).sample(np.random.default_rng(1), 200_000)
    r = np.hypot(x[:, 0], x[:, 1])
    cdf_half = (1 - np.exp(-(0.05**2) / (2 * s**2))) / (1 - np.exp(-2.0))  # P(r <= dmax / 2)
    assert (r <= 0.05).mean() == pytest.approx(cdf_half, abs=5e-3)


def test_disturbance_validation():
    with pytest.raises(ValueError, match="box, ball, truncnorm"):
        disturbances.make_disturbance("gauss", 0.1)
    for bad in (-0.1, np.inf, np.nan):
        with pytest.raises(ValueError, match="dmax"):
            disturbances.make_disturbance("box", bad)
    with pytest.raises(ValueError, match="dmax"):
        disturbances.BallDisturbance(-1.0)
    assert (
        disturbances.make_disturbance("ball", 0.0).sample(np.random.default_rng(0), 3).max() == 0.0
    )
    assert dataclasses.is_dataclass(disturbances.make_disturbance("ball", 0.1))
