"""Binomial confidence intervals for Monte-Carlo failure rates."""

from __future__ import annotations

import numpy as np
from scipy import stats

from testbed.stats import LEVEL


def clopper_pearson(failures, trials, level: float = LEVEL):
    """Exact (Clopper-Pearson) two-sided interval for a binomial proportion, vectorized.

    Args:
      failures: count(s) of failures, array-like of ints.
      trials: count(s) of trials (>= 1), broadcast against ``failures``.
      level: confidence level in (0, 1).

    Returns:
      ``(low, high)`` arrays of the broadcast shape; ``low = 0`` at zero failures and ``high = 1``
      when every trial failed.
    """
    k, n = np.broadcast_arrays(np.asarray(failures, dtype=float), np.asarray(trials, dtype=float))
    if np.any(n < 1) or np.any(k < 0) or np.any(k > n):
        raise ValueError("need 0 <= failures <= trials and trials >= 1")
    tail = (1.0 - level) / 2.0
    with np.errstate(invalid="ignore"):
        low = np.where(k > 0, stats.beta.ppf(tail, k, n - k + 1), 0.0)
        high = np.where(k < n, stats.beta.ppf(1.0 - tail, k + 1, n - k), 1.0)
    return low, high
