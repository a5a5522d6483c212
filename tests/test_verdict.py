"""Verdicts, power and trials-to-test against brute force, exact binomial sums and Monte-Carlo."""

import json
import math
import time

import numpy as np
import pytest
from scipy import stats

from testbed.stats.binomial import clopper_pearson
from testbed.stats.verdict import (
    BOUND_KINDS,
    POWER,
    RATIO,
    VACUOUS,
    classify_bound,
    judge,
    judge_kinds,
    power,
    tightness,
    trials_to_test,
)


def brute_power(bound, n, level=0.95, ratio=RATIO):
    """Power by the definition: each failure count 0..n through clopper_pearson, exact pmf."""
    k = np.arange(n + 1)
    reject = clopper_pearson(k, n, level)[0] > bound
    return float(stats.binom.pmf(k[reject], n, min(1.0, ratio * bound)).sum())


@pytest.mark.parametrize(
    "bound,failures,trials,expected",
    [
        (0.1, 30, 100, "violated"),  # CP lower limit of 0.3 is ~0.21
        (0.6, 90, 100, "violated"),  # a violation is reported even for a vacuous bound
        (1e-5, 0, 500, "untestable"),
        (0.05, 0, 500, "holds"),
        (0.99, 3, 100, "vacuous"),
        (0.99, 100, 100, "vacuous"),  # L(100, 100) = 0.025^(1/100) ~ 0.964 < 0.99
        (VACUOUS, 0, 10, "vacuous"),
        (0.05, 0, 20, "untestable"),
        (0.0, 1, 1000, "violated"),
        (0.0, 0, 1000, "untestable"),  # power against rate 0 is 0
    ],
)
def test_issue_cases(bound, failures, trials, expected):
    assert classify_bound(bound, failures, trials) == expected


def test_violation_threshold_is_the_cp_lower_limit():
    n, bound = 400, 0.05
    k = np.arange(n + 1)
    low = clopper_pearson(k, n)[0]
    got = np.array([classify_bound(bound, int(i), n) == "violated" for i in k])
    np.testing.assert_array_equal(got, low > bound)
    assert got.any() and not got.all()


def test_holds_versus_untestable_follows_power():
    bound = 0.05
    n_need = trials_to_test(bound)
    assert classify_bound(bound, 0, n_need) == "holds"
    assert classify_bound(bound, 0, n_need - 1) == "untestable"


@pytest.mark.parametrize("bound", [0.3, 0.05, 0.01, 0.002])
@pytest.mark.parametrize("level", [0.95, 0.9])
def test_power_matches_exact_sum(bound, level):
    ns = np.array([1, 2, 5, 17, 60, 150, 333, 1000])
    got = power(bound, ns, level)
    want = [brute_power(bound, int(n), level) for n in ns]
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
    assert power(bound, 333, level) == pytest.approx(want[6], rel=1e-12, abs=1e-14)


@pytest.mark.parametrize("bound,n", [(0.05, 150), (0.1, 60), (0.01, 1500), (0.3, 12)])
def test_power_against_monte_carlo(bound, n):
    """Simulate the test: Binomial(n, 2 bound) counts, reject when the CP lower limit > bound."""
    draws = 20_000
    rng = np.random.default_rng(12345)
    counts = rng.binomial(n, min(1.0, RATIO * bound), size=draws)
    rejects = int(np.sum(clopper_pearson(counts, n)[0] > bound))
    low, high = clopper_pearson(rejects, draws, 0.99)
    assert low <= power(bound, n) <= high
    assert 0.05 < rejects / draws < 0.99  # a non-trivial power, so the check has teeth


def test_power_edge_cases():
    assert power(0.5, 1) == 0.0  # L(1, 1) = 0.025 <= 0.5: no count rejects
    assert power(0.0, 100) == 0.0  # the alternative rate is 0
    assert power(0.4, 50, ratio=10.0) == pytest.approx(1.0)  # q capped at 1, k* <= n
    n = np.arange(1, 400)
    pw = power(0.05, n)
    assert np.all((pw >= 0) & (pw <= 1))


@pytest.mark.parametrize("bound", [0.05, 0.1, 0.2, 0.3])
def test_trials_to_test_is_smallest_by_brute_force(bound):
    ns = np.arange(1, 3000)
    pw = power(bound, ns)
    first = int(ns[np.argmax(pw >= POWER)])
    assert trials_to_test(bound) == first
    assert brute_power(bound, first) >= POWER > brute_power(bound, first - 1)
    # the power falls back below the target after the first crossing: not monotone in n
    assert np.any((ns > first) & (pw < POWER))


def test_trials_to_test_other_targets_by_brute_force():
    ns = np.arange(1, 4000)
    for bound, level, target in [(0.05, 0.9, 0.5), (0.02, 0.99, 0.9), (0.1, 0.95, 0.95)]:
        pw = power(bound, ns, level)
        want = int(ns[np.argmax(pw >= target)])
        assert trials_to_test(bound, level, power_target=target) == want


def test_trials_to_test_rare_bound_fast_and_locally_minimal():
    trials_to_test(1e-5)  # warm-up (scipy import paths)
    start = time.perf_counter()
    n = trials_to_test(1e-5)
    elapsed = time.perf_counter() - start
    assert elapsed < 0.2  # ~15 ms alone; slack for shared CPUs
    assert power(1e-5, n) >= POWER
    window = np.arange(n - 2000, n)
    assert np.all(power(1e-5, window) < POWER)
    # by the definition, with the counts above 200 (P ~ 1e-80) lumped into the rejection region
    k = np.arange(201)
    for m, above in ((n, True), (n - 1, False)):
        reject = clopper_pearson(k, m)[0] > 1e-5
        pw = stats.binom.pmf(k[reject], m, 2e-5).sum() + stats.binom.sf(200, m, 2e-5)
        assert (pw >= POWER) == above


def test_trials_to_test_none_cases():
    assert trials_to_test(0.0) is None
    assert trials_to_test(VACUOUS) is None
    assert trials_to_test(0.7) is None
    assert trials_to_test(1e-5, n_max=10_000) is None
    assert trials_to_test(0.05, n_max=213) == 213 and trials_to_test(0.05, n_max=212) is None
    assert [trials_to_test(0.05, n_max=m) for m in (50, 214, 300, 10**12)] == [None] + [213] * 3
    assert trials_to_test(1e-12) is None  # n_max q = 2e-3: power <= n q < 0.8 for all n <= n_max


def test_trials_to_test_tiny_bounds_with_large_n_max():
    for bound, n_max in ((1e-8, 10**12), (1e-10, 10**15)):
        n = trials_to_test(bound, n_max=n_max)
        assert power(bound, n) >= POWER > power(bound, n - 1)
        assert trials_to_test(bound, n_max=n - 1) is None


def test_tightness_brackets_ratio():
    for bound, k, n in [(0.05, 3, 500), (0.2, 50, 100), (1e-3, 1, 10_000), (0.01, 400, 400)]:
        ratio, low, high = tightness(bound, k, n)
        ci_low, ci_high = clopper_pearson(k, n)
        assert ratio == pytest.approx(bound * n / k)
        assert low == pytest.approx(bound / ci_high) and high == pytest.approx(bound / ci_low)
        assert low <= ratio <= high
    ratio, low, high = tightness(0.05, 0, 500)
    assert ratio == math.inf and high == math.inf
    assert low == pytest.approx(0.05 / 0.0073506, rel=1e-4)
    ratio, low, high = tightness(0.0, 0, 10)
    assert math.isnan(ratio) and math.isnan(high) and low == 0.0


def test_judge_bundle_and_json():
    v = judge(0.05, 0, 500, seconds_per_trial=36.0)
    assert v.verdict == "holds" and v.trials_to_test == trials_to_test(0.05)
    assert v.core_hours == pytest.approx(v.trials_to_test * 36.0 / 3600.0)
    assert v.power == pytest.approx(brute_power(0.05, 500), rel=1e-12)
    assert (v.ci_low, v.ci_high) == tuple(float(x) for x in clopper_pearson(0, 500))
    d = v.to_dict()
    text = json.dumps(d, allow_nan=False)  # raises on inf / nan
    assert json.loads(text)["tightness"] is None and d["tightness_high"] is None
    assert d["tightness_low"] == pytest.approx(v.tightness_low)
    assert judge(0.05, 0, 500).core_hours is None
    vac = judge(0.99, 2, 100, seconds_per_trial=10.0)
    assert vac.verdict == "vacuous" and vac.trials_to_test is None and vac.core_hours is None
    bad = judge(0.1, 30, 100)
    assert bad.verdict == "violated" and bad.rate == 0.3 and bad.tightness == pytest.approx(1 / 3)
    with pytest.raises(AttributeError):
        bad.verdict = "holds"


@pytest.mark.parametrize(
    "args",
    [
        (-0.1, 0, 10),
        (1.1, 0, 10),
        (float("nan"), 0, 10),
        (float("inf"), 0, 10),
        (0.1, 11, 10),
        (0.1, -1, 10),
        (0.1, 0, 0),
        (0.1, 2.5, 10),
        (0.1, 1, 10.0),
    ],
)
def test_input_validation(args):
    with pytest.raises(ValueError):
        classify_bound(*args)
    with pytest.raises(ValueError):
        judge(*args)


def test_input_validation_level_ratio():
    for level in (0.0, 1.0, 1.5):
        with pytest.raises(ValueError, match="level"):
            classify_bound(0.1, 1, 10, level=level)
    with pytest.raises(ValueError, match="ratio"):
        power(0.1, 10, ratio=1.0)
    with pytest.raises(ValueError, match="trials"):
        power(0.1, 0)
    with pytest.raises(ValueError, match="power_target"):
        trials_to_test(0.1, power_target=1.0)


def test_judge_kinds_judges_each_kind_against_both_counts():
    bounds = {"certified": 0.02, "plugin": 0.3, "analytic": math.nan}
    out = judge_kinds(bounds, unsafe=1, worst=4, trials=200, level=0.95, seconds_per_trial=2.0)
    assert set(out) == set(BOUND_KINDS) and out["analytic"] is None
    for kind in ("certified", "plugin"):
        assert out[kind] == (
            judge(bounds[kind], 1, 200, 0.95, 2.0),
            judge(bounds[kind], 4, 200, 0.95, 2.0),
        )
