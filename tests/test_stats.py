"""Clopper-Pearson intervals against scipy's binomtest."""

import numpy as np
import pytest
from scipy import stats

from testbed.stats.binomial import clopper_pearson


@pytest.mark.parametrize("k,n", [(0, 10), (3, 10), (10, 10), (17, 5000), (0, 1)])
def test_matches_binomtest(k, n):
    low, high = clopper_pearson(k, n)
    ci = stats.binomtest(k, n).proportion_ci(method="exact")
    assert low == pytest.approx(ci.low, abs=1e-12)
    assert high == pytest.approx(ci.high, abs=1e-12)


def test_vectorized_and_bad_input():
    low, high = clopper_pearson(np.array([0, 5]), 10)
    assert low.shape == (2,) and np.all(low <= high)
    with pytest.raises(ValueError):
        clopper_pearson(3, 0)
