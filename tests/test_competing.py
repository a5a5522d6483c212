"""Competing-risk cumulative incidence: exact counts, a hand-computed example, simulation truth."""

import warnings
from fractions import Fraction

import numpy as np
import pytest
from lifelines import AalenJohansenFitter
from scipy import stats

from testbed.stats.competing import aalen_johansen, cumulative_incidence, event_times


def rec(outcome, steps, first=None):
    return {"outcome": outcome, "first_unsafe": first, "steps_completed": steps}


def simulate(n, K, h1, h2, censor, rng):
    """Per step s = 0..K: unsafe w.p. h1, else fall w.p. h2 (given neither yet); "short" trials are
    cut at a uniform step before K with probability ``censor``."""
    out = []
    for _ in range(n):
        cut = int(rng.integers(0, K)) if rng.random() < censor else K
        r = rec("safe", K)
        for s in range(K + 1):
            if s > cut:
                r = rec("short", cut)
                break
            u = rng.random()
            if u < h1:
                r = rec("unsafe", K, s)
                break
            if u < h1 + h2 and s >= 1:  # a fall at s means steps_completed = s - 1
                r = rec("fall", s - 1)
                break
        out.append(r)
    return out


def test_no_censoring_equals_counts_exactly():
    rng = np.random.default_rng(5)
    K = 25
    records = [r for r in simulate(3000, K, 0.004, 0.01, 0.0, rng) if r["outcome"] != "short"]
    n = len(records)
    ci = cumulative_incidence(records, K)
    times, events = event_times(records, K)
    for k in (0, 3, 10, K):
        assert ci.unsafe[k] == pytest.approx(np.sum((events == 1) & (times <= k)) / n, abs=1e-12)
        assert ci.fall[k] == pytest.approx(np.sum((events == 2) & (times <= k)) / n, abs=1e-12)
        either = np.sum((events > 0) & (times <= k)) / n
        assert ci.falls_as_failures[k] == pytest.approx(either, abs=1e-12)
    assert ci.unsafe[K] == pytest.approx(ci.n_unsafe / n, abs=1e-12) and ci.n_unsafe > 20
    assert ci.n_fall > 100 and ci.n_censored_early == 0
    np.testing.assert_allclose(ci.falls_as_failures, ci.unsafe + ci.fall, atol=1e-12)
    # without censoring the AJ variance is the binomial F (1 - F) / n: compare the half-width
    f = ci.unsafe[K]
    half = (ci.unsafe_high[K] - ci.unsafe_low[K]) / (2 * stats.norm.ppf(0.975))
    assert half == pytest.approx(np.sqrt(f * (1 - f) / n), rel=0.03)
    assert ci.unsafe_low[K] < f < ci.unsafe_high[K]
    at_k = ci.summary()  # the estimates at K
    assert at_k.pop("unsafe_cif_ci") == [ci.unsafe_low[K], ci.unsafe_high[K]]
    assert at_k == pytest.approx(
        {
            "unsafe_cif": ci.n_unsafe / n,
            "fall_cif": ci.n_fall / n,
            "falls_as_failures": (ci.n_unsafe + ci.n_fall) / n,
            "censored_early": 0,
        },
        abs=1e-12,
    )


def test_hand_computed_example_with_censoring():
    K = 6
    records = [
        rec("unsafe", 6, 1),  # event 1 at 1
        rec("short", 2),  # censored at 2
        rec("fall", 2),  # event 2 at 3
        rec("unsafe", 6, 3),  # event 1 at 3 (tied with the fall)
        rec("unsafe", 6, 4),  # event 1 at 4
        rec("short", 4),  # censored at 4: at risk at 4
        rec("safe", 6),
        rec("unsafe", 6, 0),  # event 1 at 0
    ]
    F = Fraction
    # s=0: n=8, d1=1; s=1: n=7, d1=1; s=3: n=5, d1=d2=1; s=4: n=3, d1=1
    s0, s1, s3, s4 = F(7, 8), F(6, 8), F(6, 8) * F(3, 5), F(6, 8) * F(3, 5) * F(2, 3)
    f1 = [F(1, 8), F(1, 8) + s0 / 7]
    f1 += [f1[1], f1[1] + s1 / 5]
    f1 += [f1[3] + s3 / 3] * 3
    f2 = [0, 0, 0] + [s1 / 5] * 4
    surv = [s0, s1, s1, s3, s4, s4, s4]
    assert f1[-1] == F(11, 20) and f2[-1] == F(3, 20) and 1 - surv[-1] == F(7, 10)
    ci = cumulative_incidence(records, K)
    np.testing.assert_allclose(ci.unsafe, [float(x) for x in f1], atol=1e-12)
    np.testing.assert_allclose(ci.fall, [float(x) for x in f2], atol=1e-12)
    np.testing.assert_allclose(ci.falls_as_failures, [float(1 - x) for x in surv], atol=1e-12)
    assert ci.n_unsafe == 4 and ci.n_fall == 1 and ci.n_censored_early == 2
    assert ci.unsafe[K] > 4 / 8  # the naive count undercounts when trials are censored early


def test_matches_lifelines_called_directly():
    """Against a direct lifelines fit (its default jitter of ties across types, seed 123), with the
    censorings kept strictly between steps so that the jitter cannot reorder them."""
    rng = np.random.default_rng(11)
    K = 15
    records = simulate(800, K, 0.02, 0.03, 0.3, rng)
    times, events = event_times(records, K)
    durations = times + 0.5 * (events == 0)  # censored after the events of its step
    state = np.random.get_state()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fit = AalenJohansenFitter(seed=123).fit(durations + 1.0, events, event_of_interest=1)
    np.random.set_state(state)
    idx = fit.cumulative_density_.index.to_numpy()
    at = np.searchsorted(idx, np.arange(K + 1) + 1.5, side="right") - 1
    theirs = fit.cumulative_density_.to_numpy()[at, 0]
    np.testing.assert_allclose(cumulative_incidence(records, K).unsafe, theirs, atol=1e-12)
    np.testing.assert_allclose(aalen_johansen(times, events, K)[0], theirs, atol=1e-12)


def test_against_simulation_truth():
    """Constant step hazards (h1 at steps 0..K, h2 at 1..K), 40 % of trials cut at random:
    F_1(K) = h1 + (1 - h1) h1 (1 - (1 - h)^K) / h, F_2(K) = (1 - h1) h2 (1 - (1 - h)^K) / h."""
    K, h1, h2, n = 20, 0.01, 0.02, 6000
    rng = np.random.default_rng(2024)
    records = simulate(n, K, h1, h2, 0.4, rng)
    # step 0: only unsafe (a fall needs a step); steps 1..K: both
    surv0 = 1 - h1
    true_f1 = h1 + surv0 * h1 * (1 - (1 - h1 - h2) ** K) / (h1 + h2)
    true_f2 = surv0 * h2 * (1 - (1 - h1 - h2) ** K) / (h1 + h2)
    ci = cumulative_incidence(records, K)
    se = (ci.unsafe_high[K] - ci.unsafe_low[K]) / (2 * stats.norm.ppf(0.975))
    assert abs(ci.unsafe[K] - true_f1) < 4 * se
    assert abs(ci.fall[K] - true_f2) < 4 * np.sqrt(true_f2 * (1 - true_f2) / (0.7 * n))
    assert ci.n_censored_early > 1000
    # without censoring, dropping fallen trials from the denominator estimates F_1 / (1 - F_2)
    plain = cumulative_incidence(simulate(n, K, h1, h2, 0.0, rng), K)
    dropped = plain.n_unsafe / (n - plain.n_fall)
    ratio = true_f1 / (1 - true_f2)
    assert abs(dropped - ratio) < 4 * np.sqrt(ratio * (1 - ratio) / ((1 - true_f2) * n))
    assert dropped - true_f1 > 10 * se
    assert abs(plain.unsafe[K] - true_f1) < 4 * np.sqrt(true_f1 * (1 - true_f1) / n)


def test_deterministic_no_warning_and_rng_untouched():
    rng = np.random.default_rng(9)
    records = simulate(400, 10, 0.03, 0.05, 0.2, rng)
    np.random.seed(77)
    before = np.random.get_state()[1].copy()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        a = cumulative_incidence(records, 10)
        b = cumulative_incidence(records, 10)
    np.testing.assert_array_equal(np.random.get_state()[1], before)
    for field in ("unsafe", "unsafe_low", "unsafe_high", "fall", "falls_as_failures"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert np.all(a.unsafe_low <= a.unsafe) and np.all(np.diff(a.unsafe) >= 0)
    zero = a.unsafe == 0
    assert np.all(a.unsafe_low[zero] == 0) and np.all(np.isnan(a.unsafe_high[zero]))
    assert np.all(a.unsafe[~zero] <= a.unsafe_high[~zero])


def test_event_coding():
    K = 5
    records = [
        rec("unsafe", 5, 0),
        rec("diverged", 1),
        rec("fall", 7),
        rec("unsafe", 9, 8),
        rec("short", 9),
        rec("safe", 5),
    ]
    times, events = event_times(records, K)
    np.testing.assert_array_equal(times, [0, 2, 5, 5, 5, 5])  # events after K: censored at K
    np.testing.assert_array_equal(events, [1, 2, 0, 0, 0, 0])


@pytest.mark.parametrize(
    "records",
    [
        [],
        [rec("ok", 3)],
        [rec("unsafe", 3, None)],
        [rec("safe", -1)],
        [rec("unsafe", 3, -2)],
        [{"outcome": "safe"}],
    ],
)
def test_input_validation(records):
    with pytest.raises(ValueError):
        cumulative_incidence(records, 5)
