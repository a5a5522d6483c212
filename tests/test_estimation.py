"""Coverage of the residual bounds on synthetic residuals with known truth, and the conditional
audit."""

import numpy as np
import pytest
from scipy import stats

from testbed.stats.audit import audit_conditional, bonett_variance_interval
from testbed.stats.binomial import clopper_pearson
from testbed.stats.estimation import binned_variance, estimate_residual_stats, order_statistic_index

_LEVEL = 0.95
_REPS = 200  # Monte-Carlo repetitions per coverage check
_N = 300  # residuals per repetition
_BIAS = -0.3  # true mean residual: the model over-predicts h by 0.3
_N_BOOT = 1000


def _covers(hits: int, reps: int, level: float = _LEVEL) -> bool:
    """Coverage >= level is not rejected: the 99% Clopper-Pearson interval of the hit rate reaches
    it."""
    _, high = clopper_pearson(hits, reps, level=0.99)
    return bool(high >= level)


_NOISES = {
    # name: (sampler, true std, true (1 - p)-quantile of the downward deviation -noise)
    "uniform": (
        lambda rng, size: rng.uniform(-1.0, 1.0, size),
        1.0 / np.sqrt(3.0),
        lambda p: 1.0 - 2.0 * p,
    ),
    "truncnorm": (
        lambda rng, size: stats.truncnorm.rvs(-1.0, 1.0, size=size, random_state=rng),
        stats.truncnorm.std(-1.0, 1.0),
        lambda p: stats.truncnorm.ppf(1.0 - p, -1.0, 1.0),
    ),
}


@pytest.mark.parametrize("name", sorted(_NOISES))
def test_ungrouped_bounds_cover(name):
    sample, sigma, quantile = _NOISES[name]
    rng = np.random.default_rng(7)
    bias_hits = sigma_hits = delta_hits = 0
    for rep in range(_REPS):
        s = estimate_residual_stats(_BIAS + sample(rng, _N), level=_LEVEL, n_boot=_N_BOOT, seed=rep)
        bias_hits += s.bias_lower <= _BIAS
        sigma_hits += s.sigma_upper >= sigma
        delta_hits += s.delta_upper >= quantile(s.delta_mass)
        assert s.c_upper == max(0.0, -s.bias_lower) and s.c_upper > 0.0
    assert _covers(bias_hits, _REPS), bias_hits
    assert _covers(sigma_hits, _REPS), sigma_hits
    assert _covers(delta_hits, _REPS), delta_hits


def _clustered(rng, n_trials, steps):
    """Residuals with a per-trial offset: steps within a trial are correlated (intra-class corr.
    0.5)."""
    offset = rng.uniform(-1.0, 1.0, (n_trials, 1))
    noise = rng.uniform(-1.0, 1.0, (n_trials, steps))
    groups = np.repeat(np.arange(n_trials), steps)
    return (_BIAS + offset + noise).ravel(), groups


def test_grouped_bounds_cover_where_step_bootstrap_fails():
    n_trials, steps = 100, 20
    sigma = np.sqrt(2.0 / 3.0)
    # True (1 - p)-quantile of a trial's worst downward deviation -offset - min(noise), by
    # simulation.
    ref = np.random.default_rng(0)
    worst = -ref.uniform(-1, 1, 200_000) + (1.0 - 2.0 * ref.beta(1, steps, 200_000))
    rng = np.random.default_rng(11)
    hits = {"bias": 0, "sigma": 0, "delta": 0, "bias_iid": 0}
    for rep in range(_REPS):
        r, groups = _clustered(rng, n_trials, steps)
        s = estimate_residual_stats(r, level=_LEVEL, groups=groups, n_boot=_N_BOOT, seed=rep)
        naive = estimate_residual_stats(r, level=_LEVEL, n_boot=200, seed=rep)
        assert s.n == r.size and s.n_units == n_trials and s.delta_scope == "trial"
        hits["bias"] += s.bias_lower <= _BIAS
        hits["sigma"] += s.sigma_upper >= sigma
        hits["delta"] += s.delta_upper >= np.quantile(worst, 1.0 - s.delta_mass)
        hits["bias_iid"] += naive.bias_lower <= _BIAS
    assert _covers(hits["bias"], _REPS), hits
    assert _covers(hits["sigma"], _REPS), hits
    assert _covers(hits["delta"], _REPS), hits
    # Treating correlated steps as independent is overconfident: that is why groups exist.
    assert hits["bias_iid"] / _REPS < 0.85, hits


def test_chi_square_alternative_undercovers_heavy_kurtosis():
    """Mostly quiet steps and a few large pushes: chi-square fails, the bootstrap holds."""
    rng = np.random.default_rng(3)
    sigma = np.sqrt(0.1 / 3 + 0.9 * 0.05**2 / 3)
    boot = chi2 = 0
    for rep in range(_REPS):
        pushed = rng.random(_N) < 0.1
        r = np.where(pushed, rng.uniform(-1, 1, _N), rng.uniform(-0.05, 0.05, _N))
        s = estimate_residual_stats(r, n_boot=_N_BOOT, seed=rep)
        boot += s.sigma_upper >= sigma
        chi2 += s.sigma_upper_chi2 >= sigma
    assert _covers(boot, _REPS), boot
    assert chi2 / _REPS < 0.8, chi2


def test_delta_mass_and_order_statistic():
    # Brute force: the j-th smallest of m draws is below the p-quantile with probability P(Bin(m, p)
    # >= j).
    m, p, conf = 100, 0.05, 0.9
    j = order_statistic_index(m, p, conf)
    assert stats.binom.sf(j - 1, m, p) >= conf > stats.binom.sf(j, m, p)
    assert order_statistic_index(10, 0.01, 0.95) == 0
    r = np.random.default_rng(0).normal(size=500)
    default = estimate_residual_stats(r, n_boot=200)
    assert default.delta_mass == pytest.approx(1 - 0.025 ** (1 / 500))
    assert default.delta_mass == pytest.approx(3.7 / 500, rel=0.01)
    loose = estimate_residual_stats(r, n_boot=200, delta_mass=0.05)
    assert loose.delta_upper < default.delta_upper  # a larger mass above gives a lower bound
    assert estimate_residual_stats(r, n_boot=200, delta_mass=1e-4).delta_upper == np.inf


def test_default_mass_bounds_the_sample_minimum_at_every_sample_size():
    """At the default (smallest boundable) mass the sample minimum is the bound for every m:
    rounding once made the tail-probability comparison fail at about half of all m >= 53
    (delta_upper = inf at 500)."""
    for m in range(1, 3001):
        assert order_statistic_index(m, 1.0 - 0.025 ** (1.0 / m), 0.975) == 1, m
    rng = np.random.default_rng(4)
    for m in (53, 500, 2000):  # sizes that used to give inf
        r = rng.normal(size=m)
        s = estimate_residual_stats(r, n_boot=200)
        assert np.isfinite(s.delta_upper) and s.delta_upper >= s.delta_hat, m
        assert "order statistic 1 of" in s.delta_method
    grouped = estimate_residual_stats(
        rng.normal(size=500 * 75), n_boot=200, groups=np.repeat(np.arange(500), 75)
    )
    assert np.isfinite(grouped.delta_upper) and grouped.delta_scope == "trial"


def test_pure_function_and_input_checks():
    r = np.random.default_rng(1).normal(size=50)
    assert estimate_residual_stats(r) == estimate_residual_stats(r.copy())
    assert estimate_residual_stats(r, seed=1) != estimate_residual_stats(r, seed=2)
    s = estimate_residual_stats(r)
    assert (
        "BCa" in s.sigma_method and "order statistic" in s.delta_method and s.delta_scope == "step"
    )
    with pytest.raises(ValueError, match="finite"):
        estimate_residual_stats(np.r_[r, np.nan])
    with pytest.raises(ValueError, match="at least 2"):
        estimate_residual_stats([1.0])
    with pytest.raises(ValueError, match="groups"):
        estimate_residual_stats(r, groups=np.zeros(3))
    with pytest.raises(ValueError, match="2 groups"):
        estimate_residual_stats(r, groups=np.zeros(50))
    with pytest.raises(ValueError, match="level"):
        estimate_residual_stats(r, level=1.0)


def test_binned_variance_shows_state_dependence():
    rng = np.random.default_rng(2)
    x = rng.uniform(0.0, 1.0, 20_000)
    r = rng.normal(0.0, 0.1 + x)  # std grows with the covariate
    binned = binned_variance(r, x, bins=4)
    assert binned.edges.shape == (5,) and binned.count.sum() == x.size
    assert np.all(np.abs(binned.count - 5000) <= 1)  # equal-count bins
    a, b = 0.1 + binned.edges[:-1], 0.1 + binned.edges[1:]
    assert np.allclose(
        binned.var, (b**3 - a**3) / (3 * (b - a)), rtol=0.06
    )  # bin average of (0.1 + x)^2
    assert np.all(binned.var_upper > binned.var)
    assert np.all(np.diff(binned.var) > 0)
    fixed = binned_variance(r, x, bins=[0.0, 0.5, 2.0, 3.0])
    assert fixed.count.tolist()[2] == 0 and np.isnan(fixed.var[2])
    with pytest.raises(ValueError):
        binned_variance(r, x[:10])


def test_bonett_interval_covers_skewed_variance():
    rng = np.random.default_rng(4)
    y = rng.exponential(1.0, (400, 100))  # true variance 1, skewed and heavy-ish tailed
    low, high = bonett_variance_interval(y, 0.95)
    hits = int(np.sum((low <= 1.0) & (1.0 <= high)))
    assert _covers(hits, y.shape[0]), hits


def test_audit_flags_exactly_the_constructed_violations():
    rng = np.random.default_rng(5)
    m_states, n, alpha, sigma = 40, 400, 0.9, 0.1
    h_now = rng.uniform(0.5, 2.0, m_states)
    true_mean = alpha * h_now + 0.05  # satisfies the condition by 5 standard errors of the mean
    true_std = np.full(m_states, 0.5 * sigma)
    bad_mean = np.arange(0, 8)
    bad_var = np.arange(8, 16)
    true_mean[bad_mean] = alpha * h_now[bad_mean] - 0.05
    true_std[bad_var] = 2.0 * sigma
    y = true_mean[:, None] + true_std[:, None] * rng.standard_normal((m_states, n))
    predicted = alpha * h_now + 0.01
    audit = audit_conditional(y, h_now, alpha, predicted, sigma, level=0.95)
    assert np.flatnonzero(audit.mean_violated).tolist() == bad_mean.tolist()
    assert np.flatnonzero(audit.mean_violated_point).tolist() == bad_mean.tolist()
    assert np.flatnonzero(audit.var_exceeded).tolist() == bad_var.tolist()
    assert np.flatnonzero(audit.var_exceeded_point).tolist() == bad_var.tolist()
    assert audit.frac_mean_violated == pytest.approx(8 / 40)
    assert audit.frac_var_exceeded == pytest.approx(8 / 40)
    assert np.allclose(audit.bias, y.mean(axis=1) - predicted)
    assert np.all((audit.mean_low < true_mean + 0.02) & (true_mean - 0.02 < audit.mean_high))
    assert np.all(audit.max_down > 0) and audit.max_down_overall == audit.max_down.max()
    assert audit.max_down_overall > 3 * 2.0 * sigma  # the pushed states' tails
    with pytest.raises(ValueError):
        audit_conditional(y[0], h_now, alpha, predicted, sigma)
