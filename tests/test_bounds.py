"""Bounds against closed forms, limits and Monte-Carlo ground truth (the constructive delta and
sigma: tests/test_delta_sigma.py)."""

import warnings

import numpy as np
import pytest

from testbed.stats import bounds
from testbed.stats.binomial import clopper_pearson
from testbed.stats.bounds import (
    PHI,
    corollary1_bound,
    fan_grama_liu,
    fan_grama_liu_bound,
    freedman,
    freedman_bound,
    freedman_curve,
    issf_floor,
    issf_safe_level,
    largest_horizon,
    least_conservative_alpha,
    prop1_conditions,
    ville_bound,
)

SQRT3 = np.sqrt(3.0)


# ------------------------------------------------------------- Freedman's H: closed forms and edges
@pytest.mark.parametrize("lam", [0.1, 1.0, 2.5, 10.0, 300.0])
def test_freedman_at_xi_squared_equal_lam(lam):
    assert freedman(lam, np.sqrt(lam)) == pytest.approx(0.5 ** (2 * lam) * np.exp(lam), rel=1e-12)


@pytest.mark.parametrize(
    "lam,xi,expected",
    [
        (1.0, 1.0, np.e / 4),
        (2.0, 1.0, np.e**2 / 27),
        (1.0, 2.0, 0.8**5 * np.e),
        (3.0, 0.5, (1 / 13) ** 3.25 * np.e**3),
    ],
)
def test_freedman_hand_computed(lam, xi, expected):
    assert freedman(lam, xi) == pytest.approx(expected, rel=1e-12)


def test_freedman_edges_and_types():
    assert freedman(0.0, 1.0) == 1.0 and freedman(-3.0, 0.0) == 1.0
    assert freedman(1.0, 0.0) == 0.0 and freedman(np.inf, 1.0) == 0.0
    assert isinstance(freedman(1.0, 1.0), float)
    out = freedman(np.array([[1.0], [2.0]]), np.array([0.5, 1.0, 2.0]))
    assert out.shape == (2, 3)


def test_freedman_huge_and_tiny_arguments_no_warnings():
    lam = np.array([0.0, 1e-12, 1e-3, 1.0, 1e3, 1e6, 1e12])
    xi = np.array([0.0, 1e-300, 1e-12, 1e-3, 1.0, 1e3, 1e6, 1e12])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = freedman(lam[:, None], xi[None, :])
        fgl = fan_grama_liu(lam[:, None], xi[None, :], 1e3)
    for arr in (out, fgl):
        assert np.all(np.isfinite(arr)) and np.all((arr >= 0) & (arr <= 1))
    assert out[-1, -1] == pytest.approx(
        np.exp(-0.5), rel=1e-9
    )  # lam = 1e12, xi^2 = 1e24: Gaussian regime


def test_freedman_gaussian_and_poisson_limits():
    # xi^2 >> lam: H -> exp(-lam^2 / (2 xi^2)); xi -> 0: H ~ (e xi^2 / lam)^lam
    assert freedman(3.0, 1e4) == pytest.approx(np.exp(-9 / 2e8), rel=1e-12)
    assert np.log(freedman(5.0, 1e-4)) == pytest.approx(5 * np.log(np.e * 1e-8 / 5), rel=1e-6)


# ---------------------------------------------------------------- Fan-Grama-Liu
def test_fan_grama_liu_closed_forms():
    n, lam, xi = 10.0, 2.0, 1.0
    expected = ((1 / 3) ** 3 * (10 / 8) ** 8) ** (10 / 11)
    assert fan_grama_liu(lam, xi, n) == pytest.approx(expected, rel=1e-12)
    assert fan_grama_liu(5.0, 2.0, 5) == pytest.approx((4 / 9) ** 5, rel=1e-12)  # lam = n
    assert fan_grama_liu(5.5, 2.0, 5) == 0.0 and fan_grama_liu(0.0, 2.0, 5) == 1.0
    assert fan_grama_liu(2.0, 1.5, np.inf) == pytest.approx(freedman(2.0, 1.5), rel=1e-14)


def test_fan_grama_liu_tends_to_freedman():
    gaps = [freedman(4.0, 2.0) - fan_grama_liu(4.0, 2.0, n) for n in (10, 100, 1e4, 1e8)]
    assert all(g > 0 for g in gaps) and np.all(np.diff(gaps) < 0) and gaps[-1] < 1e-7


def test_fan_grama_liu_hlip_gain():
    kw = dict(h0=0.88856, K=75, delta=0.2, sigma=0.1 / SQRT3, alpha=0.999)
    f, g = freedman_bound(**kw), fan_grama_liu_bound(**kw)
    assert f == pytest.approx(0.3225, abs=1e-4) and g == pytest.approx(0.3163, abs=1e-4)


# ---------------------------------------------------------------- Thm. 3 and its special cases
def test_thm3_dtcbf_closed_form():
    h0, K, delta, sigma, alpha = 2.0, 50, 0.5, 0.1, 0.99
    lam, xi = alpha**K * h0 / delta, sigma * np.sqrt(K) / delta
    assert freedman_bound(h0, K, delta, sigma, alpha=alpha) == pytest.approx(
        freedman(lam, xi), rel=1e-13
    )
    xi_geo = sigma / delta * np.sqrt((1 - alpha ** (2 * K)) / (1 - alpha**2))
    geo = freedman_bound(h0, K, delta, sigma, alpha=alpha, pqv="geometric")
    assert geo == pytest.approx(freedman(lam, xi_geo), rel=1e-13)


def test_thm3_cases_agree_with_general_form():
    h0, K, delta, sigma = 3.0, 40, 0.7, 0.2
    general = freedman_bound(h0, K, delta, sigma, alpha=1.0, c=0.01)
    assert freedman_bound(h0, K, delta, sigma, c=0.01) == general
    assert general == pytest.approx(
        freedman((h0 - 0.01 * K) / delta, sigma * np.sqrt(K) / delta), rel=1e-13
    )
    assert freedman_bound(h0, K, delta, sigma, alpha=0.98) == freedman_bound(
        h0, K, delta, sigma, alpha=0.98, c=0.0
    )
    both = freedman_bound(h0, K, delta, sigma, alpha=0.98, c=0.01)
    lam = (0.98**K * h0 - 0.01 * sum(0.98 ** (K - i) for i in range(1, K + 1))) / delta
    assert both == pytest.approx(freedman(lam, sigma * np.sqrt(K) / delta), rel=1e-12)


def test_geometric_pqv_limit_at_alpha_one():
    lin = freedman_bound(1.0, 100, 0.5, 0.05, alpha=1.0)
    assert freedman_bound(1.0, 100, 0.5, 0.05, alpha=1.0, pqv="geometric") == pytest.approx(
        lin, rel=1e-14
    )
    near = freedman_bound(1.0, 100, 0.5, 0.05, alpha=1 - 1e-13, pqv="geometric")
    assert near == pytest.approx(lin, rel=1e-9)


def test_thm3_broadcasts():
    out = freedman_bound(
        np.array([1.0, 2.0])[:, None], np.array([1, 10, 100]), 0.5, 0.1, alpha=0.99
    )
    assert out.shape == (2, 3) and np.all(np.diff(out, axis=1) >= 0)


@pytest.mark.parametrize(
    "kwargs,name",
    [
        (dict(delta=0.0), "delta"),
        (dict(sigma=-0.1), "sigma"),
        (dict(K=0), "K"),
        (dict(K=2.5), "K"),
        (dict(alpha=0.0), "alpha"),
        (dict(alpha=1.1), "alpha"),
        (dict(c=-1.0), "c"),
        (dict(pqv="square"), "pqv"),
    ],
)
def test_bad_input_names_the_argument(kwargs, name):
    args = dict(h0=1.0, K=10, delta=0.5, sigma=0.1) | kwargs
    with pytest.raises(ValueError, match=name):
        freedman_bound(**args)
    with pytest.raises(ValueError, match=name):
        fan_grama_liu_bound(**args)


def test_other_bad_input():
    with pytest.raises(ValueError, match="B"):
        ville_bound(1.0, 10, 0.0, alpha=0.9)
    with pytest.raises(ValueError, match="not both"):
        ville_bound(1.0, 10, 5.0, alpha=0.9, c=0.1)
    with pytest.raises(ValueError, match="eps"):
        corollary1_bound(1.0, 10, 1.0, 0.5, 0.99, -1.0)
    with pytest.raises(ValueError, match="n"):
        fan_grama_liu(1.0, 1.0, 0)


# ---------------------------------------------------------------- Ville, ISSf, Cor. 1, Prop. 1
def test_ville_closed_forms():
    assert ville_bound(5.0, 10, 10.0, alpha=0.9) == pytest.approx(1 - 0.9**10 * 0.5, rel=1e-14)
    assert ville_bound(5.0, 10, 10.0, c=0.1) == pytest.approx(0.6, rel=1e-14)
    assert ville_bound(20.0, 1, 10.0) == 0.0 and ville_bound(-1.0, 1, 10.0) == 1.0


def test_issf_floor_recursion_and_level():
    k = np.arange(0, 300)
    floor = issf_floor(10.0, k, 1.0, 0.99)
    assert floor[0] == 10.0
    np.testing.assert_allclose(floor[1:], 0.99 * floor[:-1] - 1.0, rtol=1e-12, atol=1e-12)
    assert issf_floor(10.0, 5, 1.0, 1.0) == 5.0 and issf_floor(10.0, 5, 1.0, 0.0) == -1.0
    assert issf_safe_level(1.0, 0.99) == pytest.approx(-100.0)
    assert issf_floor(10.0, 10**6, 1.0, 0.99) == pytest.approx(-100.0)


def test_corollary1_indicator_and_value():
    h0, delta, sigma, alpha = 10.0, 1.0, 1 / SQRT3, 0.99
    floor = issf_floor(h0, 100, delta, alpha)  # -59.7
    assert (
        corollary1_bound(h0, 100, delta, sigma, alpha, -floor + 1e-9) == 0.0
    )  # below the a.s. floor
    assert corollary1_bound(h0, 100, delta, sigma, alpha, -floor - 1e-9) > 0.0
    eps = 5.0
    xi = sigma / delta * np.sqrt((1 - alpha**200) / (1 - alpha**2))
    assert corollary1_bound(h0, 100, delta, sigma, alpha, eps) == pytest.approx(
        freedman(alpha**100 * (h0 + eps) / delta, xi), rel=1e-13
    )
    assert corollary1_bound(h0, 1, delta, sigma, alpha, 0.0) == 0.0  # floor 8.9 > 0


def test_prop1_conditions_boundaries():
    B, delta = 10.0, 1.0
    edge = B - delta / PHI
    assert prop1_conditions(edge, delta, 0.1, 100, B) and not prop1_conditions(
        edge + 1e-9, delta, 0.1, 100, B
    )
    assert prop1_conditions(1.5625, delta, 0.125, 100, B) and not prop1_conditions(
        1.56, delta, 0.125, 100, B
    )
    assert prop1_conditions(np.array([0.5, 2.0]), delta, 0.1, 100, B).tolist() == [False, True]


# ----------------------------------------------------------- Monte-Carlo of h_{k+1} = alpha h_k + d
def _first_passage_rate(rng, h0, alpha, K, n, draw, level=0.0):
    h = np.full(n, float(h0))
    failed = h < level
    for _ in range(K):
        h = alpha * h + draw(rng, n)
        failed |= h < level
    return int(failed.sum())


@pytest.mark.parametrize(
    "h0,alpha,K", [(3.0, 1.0, 50), (2.0, 0.99, 100), (1.0, 0.95, 30), (5.0, 0.995, 200)]
)
def test_monte_carlo_never_exceeds_bounds(h0, alpha, K):
    rng = np.random.default_rng(1234)
    n = 20_000
    fails = _first_passage_rate(rng, h0, alpha, K, n, lambda g, m: g.uniform(-1.0, 1.0, m))
    low, _ = clopper_pearson(fails, n, level=0.999)
    delta, sigma = 1.0, 1 / SQRT3
    assert 0 < fails
    for pqv in ("linear", "geometric"):
        assert low <= fan_grama_liu_bound(h0, K, delta, sigma, alpha=alpha, pqv=pqv)
        assert fan_grama_liu_bound(h0, K, delta, sigma, alpha=alpha, pqv=pqv) <= freedman_bound(
            h0, K, delta, sigma, alpha=alpha, pqv=pqv
        )


def test_monte_carlo_corollary1_categorical():
    rng = np.random.default_rng(7)
    n, K, alpha, h0 = 20_000, 200, 0.99, 10.0
    draw = lambda g, m: np.where(g.random(m) < 1 / 6, -1.0, 0.2)  # noqa: E731, zero mean, Var = 1/5
    for eps in (0.0, 2.0, 5.0):
        fails = _first_passage_rate(rng, h0, alpha, K, n, draw, level=-eps)
        low, _ = clopper_pearson(fails, n, level=0.999)
        assert low <= corollary1_bound(h0, K, 1.0, np.sqrt(0.2), alpha, eps)


# ---------------------------------------------------------------- inverse problems
def test_least_conservative_alpha_hits_eps():
    for pqv in ("linear", "geometric"):
        a = least_conservative_alpha(0.88856, 75, 0.2, 0.1 / SQRT3, 0.35, pqv=pqv)
        assert freedman_bound(0.88856, 75, 0.2, 0.1 / SQRT3, alpha=a, pqv=pqv) == pytest.approx(
            0.35, rel=1e-9
        )
        assert freedman_bound(0.88856, 75, 0.2, 0.1 / SQRT3, alpha=a * (1 - 1e-6), pqv=pqv) > 0.35
    with pytest.raises(ValueError, match="alpha = 1"):
        least_conservative_alpha(0.88856, 75, 0.2, 0.1 / SQRT3, 0.01)
    with pytest.raises(ValueError, match="eps"):
        least_conservative_alpha(1.0, 10, 1.0, 0.1, 1.5)


@pytest.mark.parametrize(
    "kwargs", [dict(alpha=0.999), dict(c=0.001), dict(alpha=0.999, c=0.0005, pqv="geometric")]
)
def test_largest_horizon_is_the_last_k_meeting_eps(kwargs):
    args = (0.88856, 0.2, 0.1 / SQRT3)
    k = largest_horizon(*args, 0.3, **kwargs)
    assert 1 <= k < 10**6
    assert (
        freedman_bound(args[0], k, *args[1:], **kwargs)
        <= 0.3
        < freedman_bound(args[0], k + 1, *args[1:], **kwargs)
    )
    assert largest_horizon(*args, 1e-9, **kwargs) == 0
    assert largest_horizon(*args, 1.0, k_max=1000, **kwargs) == 1000


# ---------------------------------------------------------------- the curve over k = 0..K
def test_freedman_curve_is_the_bound_at_each_horizon():
    curve = freedman_curve(0.88856, 75, 0.2, 0.05, 0.999, c=0.001)
    expected = [freedman_bound(0.88856, k, 0.2, 0.05, alpha=0.999, c=0.001) for k in range(1, 76)]
    assert curve.shape == (76,) and curve[0] == 0.0 and curve[1:].tolist() == expected


@pytest.mark.parametrize(
    "h0, K, delta, sigma, expected",
    [
        (-0.1, 3, 0.2, 0.05, [1.0, 1.0, 1.0, 1.0]),  # unsafe at the start
        (0.0, 3, 0.2, 0.05, [0.0, 1.0, 1.0, 1.0]),  # on the boundary: no bound
        (0.5, 2, np.inf, 0.05, [0.0, 1.0, 1.0]),  # delta unknown
        (0.5, 2, np.nan, 0.05, [0.0, 1.0, 1.0]),
        (0.5, 2, 0.2, np.inf, [0.0, 1.0, 1.0]),  # sigma unknown
        (0.5, 2, 0.0, 0.0, [0.0, 0.0, 0.0]),  # delta = 0: nothing random (dmax = 0)
        (0.5, 0, 0.2, 0.05, [0.0]),  # K = 0
        (-0.5, 0, 0.2, 0.05, [1.0]),
    ],
)
def test_freedman_curve_edge_cases(h0, K, delta, sigma, expected):
    assert freedman_curve(h0, K, delta, sigma, 0.999).tolist() == expected


def test_module_is_self_contained():
    assert bounds.PHI == pytest.approx(0.386294, abs=1e-6)
