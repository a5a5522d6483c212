"""Beta-binomial confidence sequence: time-uniform coverage by simulation, roots, verdicts."""

import numpy as np
import pytest
from scipy import special, stats

from testbed.stats.binomial import clopper_pearson
from testbed.stats.sequential import (
    PRIOR_A,
    PRIOR_B,
    beta_binomial_cs,
    log_mixture_martingale,
    running_cs,
    sequential_verdict,
)
from testbed.stats.verdict import classify_bound

LOG_BAR = np.log(20.0)  # log(1 / alpha) at level 0.95


@pytest.mark.parametrize("p", [0.01, 0.1, 0.3])
def test_time_uniform_coverage(p):
    """P(the sequence ever excludes p over n = 1..500) <= 0.05 (Ville), 2000 simulated streams."""
    streams, length = 2000, 500
    rng = np.random.default_rng(int(p * 1000))
    s = np.cumsum(rng.random((streams, length)) < p, axis=1)
    n = np.arange(1, length + 1)
    ever = np.any(log_mixture_martingale(p, s, n) >= LOG_BAR, axis=1)
    frac = ever.mean()
    assert frac <= 0.05 + 3.0 * np.sqrt(0.05 * 0.95 / streams)


def test_repeated_clopper_pearson_does_not_cover_uniformly():
    """The contrast that motivates the sequence: CP checked at every n misses p far above 5 %."""
    p, streams, length = 0.1, 400, 500
    rng = np.random.default_rng(7)
    s = np.cumsum(rng.random((streams, length)) < p, axis=1)
    low, high = clopper_pearson(s, np.arange(1, length + 1))
    ever = np.any((low > p) | (high < p), axis=1)
    lo99 = clopper_pearson(int(ever.sum()), streams, 0.99)[0]
    assert lo99 > 0.05


def test_martingale_has_mean_one():
    """E_p M_n(p) = sum_s C(n, s) B(a + s, b + n - s) / B(a, b) = 1 exactly (beta-binomial pmf)."""
    for p, n in [(0.1, 50), (0.003, 400), (0.6, 30)]:
        s = np.arange(n + 1)
        mean = np.sum(np.exp(stats.binom.logpmf(s, n, p) + log_mixture_martingale(p, s, n)))
        assert mean == pytest.approx(1.0, rel=1e-10)
    # and the closed form of log M_n against a direct evaluation
    p, s, n, a, b = 0.07, 4, 30, PRIOR_A, PRIOR_B
    direct = special.beta(a + s, b + n - s) / special.beta(a, b) / (p**s * (1 - p) ** (n - s))
    assert np.exp(log_mixture_martingale(p, s, n)) == pytest.approx(direct, rel=1e-12)


def test_running_cs_matches_direct_exclusion():
    """p is outside the running intersection at N iff M_n(p) >= 1/alpha for some n <= N."""
    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(8):
        x = (rng.random(300) < 0.1).astype(int)
        low, high = running_cs(x)
        assert np.all(np.diff(low) >= 0) and np.all(np.diff(high) <= 0)
        s, n = np.cumsum(x), np.arange(1, x.size + 1)
        for p in (0.02, 0.04, 0.1, 0.2, 0.3):
            excluded = bool(np.any(log_mixture_martingale(p, s, n) >= LOG_BAR))
            assert excluded == (not low[-1] <= p <= high[-1])
            seen.add(excluded)
    assert seen == {True, False}


@pytest.mark.parametrize(
    "s,n",
    [(1, 10), (5, 500), (30, 100), (1, 10**7), (0, 500), (0, 10**6), (150, 500), (20, 20), (7, 9)],
)
def test_ends_solve_the_boundary(s, n):
    low, high = beta_binomial_cs(s, n)
    assert 0.0 <= low <= s / n <= high <= 1.0 and low < high
    for end, inside, outside in (
        (low, low * (1 + 1e-6), low * (1 - 1e-6)),
        (high, high * (1 - 1e-6), min(1.0, high * (1 + 1e-6))),
    ):
        if 0.0 < end < 1.0:
            assert log_mixture_martingale(end, s, n) == pytest.approx(LOG_BAR, abs=1e-9)
            assert (
                log_mixture_martingale(inside, s, n)
                < LOG_BAR
                < log_mixture_martingale(outside, s, n)
            )
    assert (low == 0.0) == (s == 0) and (high == 1.0) == (s == n)


def test_vectorized_and_wider_than_clopper_pearson():
    s = np.array([0, 1, 5, 30, 50, 150, 499, 500, 3])
    n = np.array([500, 20, 500, 100, 1000, 500, 500, 500, 10])
    low, high = beta_binomial_cs(s, n)
    for i in range(s.size):
        assert (low[i], high[i]) == beta_binomial_cs(int(s[i]), int(n[i]))
    cp_low, cp_high = clopper_pearson(s, n)
    assert np.all(low <= cp_low) and np.all(high >= cp_high)
    assert np.all((high - low) > (cp_high - cp_low))
    low90, high90 = beta_binomial_cs(s, n, level=0.9)
    assert np.all(low90 >= low) and np.all(high90 <= high)


@pytest.mark.parametrize(
    "bound,s,n,expected",
    [
        (0.1, 30, 100, "violated"),
        (0.6, 95, 100, "violated"),
        (0.05, 0, 500, "holds"),  # high ~ 0.0106 < 0.1
        (1e-5, 0, 500, "undecided"),
        (0.01, 5, 500, "undecided"),
        (0.99, 3, 100, "vacuous"),
        (0.5, 0, 10, "vacuous"),
    ],
)
def test_verdict_cases(bound, s, n, expected):
    assert sequential_verdict(bound, s, n) == expected


def test_verdict_is_more_cautious_than_fixed_n():
    """The sequence is wider than CP, so a sequential violation is always a fixed-n violation."""
    n = 200
    for bound in (0.02, 0.1, 0.3):
        for s in range(0, n + 1, 5):
            seq = sequential_verdict(bound, s, n)
            if seq == "violated":
                assert classify_bound(bound, s, n) == "violated"
            low, high = beta_binomial_cs(s, n)
            assert (seq == "holds") == (low <= bound and high < 2 * bound)


def test_input_validation():
    with pytest.raises(ValueError):
        beta_binomial_cs(3, 2)
    with pytest.raises(ValueError):
        beta_binomial_cs(0, 0)
    with pytest.raises(ValueError):
        beta_binomial_cs(1.5, 10)
    with pytest.raises(ValueError, match="prior"):
        beta_binomial_cs(1, 10, a=0.0)
    with pytest.raises(ValueError, match="level"):
        beta_binomial_cs(1, 10, level=1.0)
    with pytest.raises(ValueError):
        running_cs([0, 1, 2])
    with pytest.raises(ValueError):
        running_cs([])
    with pytest.raises(ValueError):
        sequential_verdict(1.5, 1, 10)
    with pytest.raises(ValueError):
        sequential_verdict(0.1, 11, 10)
