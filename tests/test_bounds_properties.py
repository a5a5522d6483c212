"""Property-based checks of the bounds: monotonicity, orderings, Prop. 1, consistency of special
cases."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from testbed.stats.bounds import (
    corollary1_bound,
    fan_grama_liu,
    fan_grama_liu_bound,
    freedman,
    freedman_bound,
    issf_floor,
    prop1_conditions,
)

FAST = settings(max_examples=200, deadline=None)
pos = st.floats(1e-6, 1e6)
lam_st = st.floats(0.0, 1e4)
xi_st = st.floats(1e-4, 1e4)
alpha_st = st.floats(0.5, 1.0)
steps = st.integers(1, 5000)


@FAST
@given(lam_st, xi_st, st.floats(1.0, 2.0))
def test_freedman_decreasing_in_lam_increasing_in_xi(lam, xi, factor):
    h = freedman(lam, xi)
    assert 0.0 <= h <= 1.0
    assert freedman(lam * factor, xi) <= h * (1 + 1e-12)
    assert freedman(lam, xi * factor) >= h * (1 - 1e-12)


@FAST
@given(st.floats(0.0, 1e3), xi_st, st.integers(1, 10**6))
def test_fan_grama_liu_never_above_freedman(lam, xi, n):
    assert fan_grama_liu(lam, xi, n) <= freedman(lam, xi) * (1 + 1e-12) + 1e-300


@FAST
@given(st.floats(0.0, 50.0), st.floats(0.1, 20.0))
def test_fan_grama_liu_limit_is_freedman(lam, xi):
    assert np.isclose(fan_grama_liu(lam, xi, 1e12), freedman(lam, xi), rtol=1e-6, atol=1e-300)


@FAST
@given(
    st.floats(1e-3, 1e3),
    st.floats(1e-3, 1e2),
    st.floats(1e-4, 1e2),
    st.integers(1, 10**4),
    st.floats(1e-2, 1e3),
)
def test_prop1_freedman_beats_ville(lam, delta, sigma, K, B):
    if prop1_conditions(lam, delta, sigma, K, B):
        assert freedman(lam / delta, sigma * np.sqrt(K) / delta) <= 1 - lam / B + 1e-12


@FAST
@given(st.floats(0.0, 1e3), steps, pos, st.floats(0.0, 1e3), alpha_st)
def test_geometric_pqv_never_looser(h0, K, delta, sigma, alpha):
    lin = freedman_bound(h0, K, delta, sigma, alpha=alpha)
    geo = freedman_bound(h0, K, delta, sigma, alpha=alpha, pqv="geometric")
    assert geo <= lin * (1 + 1e-12)
    assert (
        fan_grama_liu_bound(h0, K, delta, sigma, alpha=alpha, pqv="geometric")
        <= geo * (1 + 1e-12) + 1e-300
    )


@FAST
@given(st.floats(-10.0, 1e3), steps, pos, st.floats(0.0, 1e3), alpha_st, st.floats(0.0, 1.0))
def test_bound_nondecreasing_in_K_and_nonincreasing_in_h0(h0, K, delta, sigma, alpha, c):
    b = freedman_bound(h0, K, delta, sigma, alpha=alpha, c=c)
    assert freedman_bound(h0, K + 1, delta, sigma, alpha=alpha, c=c) >= b * (1 - 1e-12)
    assert freedman_bound(h0 + 1.0, K, delta, sigma, alpha=alpha, c=c) <= b * (1 + 1e-12)


@FAST
@given(st.floats(0.0, 1e3), steps, pos, st.floats(0.0, 1e3), st.floats(0.0, 1.0))
def test_special_cases_match_general_form(h0, K, delta, sigma, c):
    assert freedman_bound(h0, K, delta, sigma, c=c) == freedman_bound(
        h0, K, delta, sigma, alpha=1.0, c=c
    )
    assert freedman_bound(h0, K, delta, sigma) == freedman_bound(
        h0, K, delta, sigma, alpha=1.0, c=0.0
    )
    expected = freedman((h0 - c * K) / delta, sigma * np.sqrt(K) / delta)
    assert np.isclose(freedman_bound(h0, K, delta, sigma, c=c), expected, rtol=1e-9, atol=1e-300)


@FAST
@given(
    st.floats(0.0, 1e3),
    st.integers(1, 2000),
    st.floats(0.1, 10.0),
    st.floats(0.0, 10.0),
    st.floats(0.5, 0.9999),
    st.floats(0.0, 1e3),
)
def test_corollary1_is_geometric_thm3_or_zero(h0, K, delta, sigma, alpha, eps):
    bound = corollary1_bound(h0, K, delta, sigma, alpha, eps)
    thm3 = freedman_bound(h0 + eps, K, delta, sigma, alpha=alpha, pqv="geometric")
    floor = issf_floor(h0, K, delta, alpha)
    assert bound == (thm3 if -eps >= min(h0, floor) else 0.0)


@FAST
@given(
    st.lists(st.floats(-1e12, 1e12), min_size=1, max_size=20),
    st.lists(st.floats(0.0, 1e12), min_size=1, max_size=20),
)
def test_always_finite_probabilities(lams, xis):
    out = freedman(np.array(lams)[:, None], np.array(xis)[None, :])
    assert np.all(np.isfinite(out)) and np.all((out >= 0) & (out <= 1))
