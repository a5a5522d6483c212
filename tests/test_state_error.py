"""testbed.stats.state_error against ground truth: closed forms, and a Monte-Carlo coverage study
of the between-state sd (states with known errors plus push noise)."""

import numpy as np
import pytest
from scipy import stats

from testbed.stats.state_error import (
    affordable,
    below_share,
    common_error,
    cv_predictions,
    explained_share,
    flag_profile,
    intra_class_correlation,
    needed_sd,
    r_squared,
    share_limit,
    variance_components,
)


def states(rng, m, n, between, within, mean=0.0):
    """(samples, h_hat): m states with errors ~ N(mean, between^2), n pushes of sd ``within``."""
    h_hat = rng.uniform(0.2, 1.0, m)
    b = mean + between * rng.standard_normal(m)
    return h_hat[:, None] + b[:, None] + within * rng.standard_normal((m, n)), h_hat


def test_closed_form_anova():
    # two states, errors -1 and +1 exactly, pushes +-1 about them: MSW = 4/3 (ddof 1), the
    # means' sd is sqrt(2), MSB = 4 * 2 = 8, between = sqrt((8 - 4/3) / 4) = sqrt(5/3).
    y = np.array([[-2.0, 0.0, -2.0, 0.0], [0.0, 2.0, 0.0, 2.0], [-1.0, 1.0, -1.0, 1.0]])
    h = np.zeros(3)
    c = variance_components(y, h, resamples=200)
    means = np.array([-1.0, 1.0, 0.0])
    msw = 4.0 / 3.0
    msb = 4 * means.var(ddof=1)
    assert c.states == 3 and c.pushes == 4
    assert c.mean == pytest.approx(0.0)
    assert c.sd_means == pytest.approx(1.0)
    assert c.within_sd == pytest.approx(np.sqrt(msw))
    assert c.between_sd == pytest.approx(np.sqrt((msb - msw) / 4))


def test_no_interval_without_resamples():
    rng = np.random.default_rng(4)
    y, h = states(rng, 50, 8, 0.01, 0.02)
    full, bare = variance_components(y, h, resamples=200), variance_components(y, h, resamples=0)
    assert bare._replace(between_ci=full.between_ci) == full  # the same point estimates
    assert np.all(np.isnan(bare.between_ci))


def test_r_squared_closed_form():
    y = np.array([1.0, 2.0, 3.0, 4.0])
    assert r_squared(y, y) == 1.0 and r_squared(y, np.full(4, 2.5)) == 0.0
    assert r_squared(y, y + 1.0) == pytest.approx(1.0 - 4.0 / 5.0)


def test_no_between_spread_is_clipped_to_zero():
    y = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, 1.0]]) + np.array([[0.1], [0.2], [0.3]])
    c = variance_components(y, np.array([0.1, 0.2, 0.3]), resamples=200)
    assert c.between_sd == 0.0  # MSB 0 < MSW
    assert c.within_sd == pytest.approx(np.sqrt(0.5))


def test_between_sd_interval_covers_the_truth():
    # 60 replications of 200 states x 16 pushes (between 15 mm, within 25 mm, the cells' sizes):
    # the 90% interval covers the true 15 mm in 54 of 60 on average; below 46 has probability
    # about 1e-3 (binomial), and the estimates' mean is within 4 of their standard errors.
    rng = np.random.default_rng(11)
    covered, est = 0, []
    for rep in range(60):
        y, h = states(rng, 200, 16, 0.015, 0.025, mean=0.003)
        c = variance_components(y, h, resamples=500, seed=rep)
        covered += c.between_ci[0] <= 0.015 <= c.between_ci[1]
        est.append(c.between_sd)
    assert stats.binom.cdf(covered, 60, 0.9) > 1e-3, covered
    est = np.array(est)
    assert abs(est.mean() - 0.015) < 4 * est.std(ddof=1) / np.sqrt(len(est))


def test_naive_sd_of_means_overstates_the_between_spread():
    # the point of the decomposition: the means' sd holds the pushes' noise, within / sqrt(N)
    rng = np.random.default_rng(3)
    y, h = states(rng, 2000, 16, 0.010, 0.040)
    c = variance_components(y, h, resamples=200)
    assert c.sd_means == pytest.approx(np.sqrt(0.010**2 + 0.040**2 / 16), rel=0.05)
    assert c.between_sd == pytest.approx(0.010, rel=0.1)


def test_common_error_keeps_the_pushes_and_sets_every_error_to_the_mean():
    rng = np.random.default_rng(5)
    y, h = states(rng, 50, 8, 0.02, 0.01, mean=-0.004)
    z = common_error(y, h)
    err = z.mean(axis=1) - h
    assert np.allclose(err, (y.mean(axis=1) - h).mean())
    assert np.allclose(z - z.mean(axis=1, keepdims=True), y - y.mean(axis=1, keepdims=True))
    assert variance_components(z, h, resamples=200).between_sd == 0.0


def test_flag_profile_closed_form():
    # 10 states: 4 with error -30 mm, 6 with +10 mm, pushes +-1 mm (N = 16). The one-sided 0.9
    # test confirms mean >= h_hat - b* once b* exceeds -error + t(0.9, 15) sd / 4.
    n = 16
    noise = np.tile([-0.001, 0.001], n // 2)
    err = np.r_[np.full(4, -0.030), np.full(6, 0.010)]
    h = np.linspace(0.3, 0.9, 10)
    y = h[:, None] + err[:, None] + noise[None, :]
    margin = stats.t.ppf(0.9, n - 1) * noise.std(ddof=1) / np.sqrt(n)
    biases = np.array([0.0, 0.030 + 0.5 * margin, 0.030 + 2 * margin])
    share = flag_profile(y, h, biases, np.array([0.01]), 0.9)
    assert share.tolist() == [0.4, 0.4, 0.0]
    # a sigma grid too small for the pushes' variance flags every state
    assert flag_profile(y, h, biases, np.array([1e-5]), 0.9).tolist() == [1.0, 1.0, 1.0]


def test_affordable_and_the_share_a_certificate_allows():
    assert affordable([0.2, 0.4, 0.6, 0.45]) == 3  # the largest b* below 0.5, not the first run
    assert affordable([0.5, 0.7]) is None
    # closed form: with x = share_limit, a full audit's state mass (1 - (1 - x)^(K-1)) / l fills
    # exactly the room left, target - floor
    for floor, K, level in ((0.3, 75, 0.9), (0.1, 20, 0.8)):
        x = share_limit(floor, K, level)
        assert (1 - (1 - x) ** (K - 1)) / level == pytest.approx(0.5 - floor)
    assert share_limit(0.5, 75, 0.9) == 0.0 and share_limit(0.7, 75, 0.9) == 0.0
    # K = 75, floor 0.4: about 0.1 * 0.9 / 74, 0.12%
    assert share_limit(0.4, 75, 0.9) == pytest.approx(0.09 / 74, rel=0.05)


def test_needed_sd_inverts_below_share():
    for mean, bias, share in ((0.003, 0.005, 1e-3), (-0.002, 0.02, 0.05)):
        sd = needed_sd(mean, bias, share)
        assert below_share(mean, sd, bias) == pytest.approx(share)
    assert needed_sd(-0.01, 0.005, 0.01) == 0.0 and needed_sd(0.0, 0.005, 0.0) == 0.0


def test_below_share_is_the_normal_tail():
    assert below_share(0.0, 1.0, 1.6448536) == pytest.approx(0.05)
    assert below_share(0.003, 0.01, 0.002) == pytest.approx(stats.norm.cdf(-0.5))
    assert below_share(-0.01, 0.0, 0.005) == 1.0 and below_share(0.0, 0.0, 0.005) == 0.0


@pytest.mark.parametrize(
    "samples, h_hat",
    [
        (np.zeros((2, 4)), np.zeros(2)),  # too few states
        (np.zeros((5, 1)), np.zeros(5)),  # too few pushes
        (np.zeros((5, 4)), np.zeros(4)),  # h_hat of the wrong length
        (np.full((5, 4), np.nan), np.zeros(5)),  # not finite
    ],
)
def test_bad_inputs(samples, h_hat):
    with pytest.raises(ValueError):
        variance_components(samples, h_hat)


def regression_case(rng, m=600, f=8, between=0.015, noise=0.006, linear=True):
    """Errors b_i + noise_i with b_i linear in x_i (linear) or independent of it, 6 states per
    trial; returns x, errors, groups."""
    x = rng.standard_normal((m, f))
    beta = rng.standard_normal(f)
    b = x @ beta if linear else rng.standard_normal(m)
    b = between * (b - b.mean()) / b.std()
    return x, b + noise * rng.standard_normal(m), np.repeat(np.arange(m // 6), 6)


def test_cv_predictions_recover_a_linear_error_and_nothing_else():
    rng = np.random.default_rng(8)
    x, err, groups = regression_case(rng)
    pred = cv_predictions(x, err, groups)
    share = explained_share(err, pred, 0.006**2, 0.015**2)
    assert share == pytest.approx(1.0, abs=0.05)  # all of the between part, out of fold
    # features that carry no information explain nothing (out of fold: not even the noise)
    x0, err0, groups0 = regression_case(rng, linear=False)
    share0 = explained_share(err0, cv_predictions(x0, err0, groups0), 0.006**2, 0.015**2)
    assert abs(share0) < 0.05


def test_cv_predictions_are_out_of_fold():
    # one trial's states share an error no feature carries: an in-fold fit would learn it through
    # the trial's own indicator columns; grouped folds cannot
    rng = np.random.default_rng(9)
    groups = np.repeat(np.arange(60), 5)
    trial_error = rng.standard_normal(60)[groups]
    x = (groups[:, None] == np.arange(60)[None, :]).astype(float)  # one-hot trial columns
    pred = cv_predictions(x, trial_error, groups)
    r2 = 1 - np.sum((trial_error - pred) ** 2) / np.sum((trial_error - trial_error.mean()) ** 2)
    assert r2 < 0.05


def test_intra_class_correlation_against_a_known_trial_effect():
    # trial effect sd 1, state noise sd 2: ICC = 1 / (1 + 4) = 0.2; unequal trial sizes
    rng = np.random.default_rng(12)
    sizes = rng.integers(5, 15, 400)
    groups = np.repeat(np.arange(400), sizes)
    values = rng.standard_normal(400)[groups] + 2.0 * rng.standard_normal(groups.size)
    assert intra_class_correlation(values, groups) == pytest.approx(0.2, abs=0.04)
    independent = rng.standard_normal(groups.size)
    assert abs(intra_class_correlation(independent, groups)) < 0.03
    with pytest.raises(ValueError):
        intra_class_correlation([1.0, 2.0], [0, 1])


def test_cv_predictions_bad_inputs():
    with pytest.raises(ValueError):
        cv_predictions(np.zeros((10, 2)), np.zeros(9), np.arange(10))
    with pytest.raises(ValueError):
        cv_predictions(np.zeros((10, 2)), np.zeros(10), np.zeros(10))  # one group
