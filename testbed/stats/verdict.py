"""Verdict on a probability bound from a Monte-Carlo count: violated, vacuous, untestable, holds.

A bound ``B`` on ``P(unsafe within K steps)`` is compared with ``failures`` out of ``trials`` i.i.d.
trials. With ``[L(k, n), U(k, n)]`` the two-sided ``level`` Clopper-Pearson interval
(:func:`testbed.stats.binomial.clopper_pearson`), the verdict is the first that applies of

* ``"violated"``: ``L(failures, trials) > B``; the data contradict the bound at the one-sided error
  ``(1 - level) / 2``, whatever the size of ``B``;
* ``"vacuous"``: ``B >= VACUOUS`` (= 0.5): a bound this large says nothing worth testing;
* ``"untestable"``: ``power(B, trials) < POWER``: with this many trials even a true rate of
  ``RATIO * B`` would be detected with probability below ``POWER``, so not seeing a violation is no
  evidence that the bound holds;
* ``"holds"``: otherwise.

Power. The test rejects "rate <= B" when ``L(k, n) > B``. Because ``L(k, n)`` increases in ``k``,
the rejection region is ``k >= k*(n)``, ``k*(n) = min{k <= n : L(k, n) > B}`` (no rejection is
possible, power 0, when the set is empty). Against a true rate ``q = min(1, RATIO * B)`` the power
is ``P(Binomial(n, q) >= k*(n))`` (``scipy.stats.binom.sf``). ``k*`` is found exactly by bisection
on the monotone ``L(., n)``, evaluated with the same ``clopper_pearson`` the verdict uses, so the
power and the verdict agree to the last count. A test at ``level = 0.95`` rejects a true bound with
probability at most 2.5 %.

All rates are probabilities per trial (dimensionless); ``core_hours`` is in hours of one CPU core.
"""

from __future__ import annotations

import math
import operator
from dataclasses import asdict, dataclass

import numpy as np
from scipy import stats

from testbed.stats import LEVEL
from testbed.stats.binomial import clopper_pearson
from testbed.stats.estimation import check_level

VACUOUS = 0.5  # bounds at or above this are not worth testing
RATIO = 2.0  # the power is computed against a true rate of RATIO * bound (capped at 1)
POWER = 0.8  # power below which a bound counts as untestable with the trials at hand
BOUND_KINDS = ("certified", "plugin", "analytic")  # the bounds each run judges; the headline first


def check_bound(bound: float) -> float:
    """``bound`` as a float; ValueError unless it is a finite probability in [0, 1]."""
    bound = float(bound)
    if not (math.isfinite(bound) and 0.0 <= bound <= 1.0):
        raise ValueError(f"bound must be a finite probability in [0, 1], got {bound}")
    return bound


def _check_int(value, name: str) -> int:
    try:
        return operator.index(value)
    except TypeError:
        raise ValueError(f"{name} must be an integer, got {value!r}") from None


def check_counts(failures, trials) -> tuple[int, int]:
    """``(failures, trials)`` as ints; ValueError unless ``0 <= failures <= trials`` and
    ``trials >= 1``."""
    failures, trials = _check_int(failures, "failures"), _check_int(trials, "trials")
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials}")
    if not 0 <= failures <= trials:
        raise ValueError(f"need 0 <= failures <= trials, got failures={failures}, trials={trials}")
    return failures, trials


def check_ratio(ratio: float) -> float:
    """``ratio`` (true rate / bound of the power calculation) as a float; ValueError unless it is
    finite and > 1."""
    ratio = float(ratio)
    if not (math.isfinite(ratio) and ratio > 1.0):
        raise ValueError(f"ratio must be a finite number > 1, got {ratio}")
    return ratio


def _cp_low(k, n, level: float) -> np.ndarray:
    return clopper_pearson(k, n, level)[0]


def _k_star(bound: float, n: np.ndarray, level: float) -> np.ndarray:
    """``min{k <= n : L(k, n) > bound}`` elementwise over ``n``; ``n + 1`` where no such k exists.

    Bisection with the invariant ``L(lo, n) <= bound < L(hi, n)`` (``L(0, n) = 0 <= bound``;
    ``hi = n + 1`` is a sentinel that counts as above). ``L(k, n)`` increases in k, so this is
    exact.
    """
    lo, hi = np.zeros_like(n), n + 1
    while np.any(hi - lo > 1):
        mid = (lo + hi) // 2
        above = (mid > n) | (_cp_low(np.minimum(mid, n), n, level) > bound)
        hi, lo = np.where(above, mid, hi), np.where(above, lo, mid)
    return hi


def power(bound: float, trials, level: float = LEVEL, ratio: float = RATIO):
    """Power ``P(Binomial(n, q) >= k*(n))``, ``q = min(1, ratio * bound)``, of ``L(k, n) > bound``.

    Args:
      bound: the bound ``B`` in [0, 1].
      trials: ``n >= 1``, an int (returns a float) or an array of ints (returns an array).
      level: two-sided Clopper-Pearson level.
      ratio: the alternative is a true rate ``ratio * B`` (> 1).

    Returns:
      The power; 0 where no failure count can reject (``L(n, n) = ((1 - level)/2)^(1/n) <= B``).
    """
    bound, level, ratio = check_bound(bound), check_level(level), check_ratio(ratio)
    n = np.asarray(trials)
    if not np.issubdtype(n.dtype, np.integer) or np.any(n < 1):
        raise ValueError(f"trials must be integers >= 1, got {trials!r}")
    n = n.astype(np.int64)
    k = _k_star(bound, n, level)
    out = np.where(k <= n, stats.binom.sf(k - 1, n, min(1.0, ratio * bound)), 0.0)
    return float(out) if out.ndim == 0 else out


def trials_to_test(
    bound: float,
    level: float = LEVEL,
    ratio: float = RATIO,
    power_target: float = POWER,
    n_max: int = 10**9,
) -> int | None:
    """Smallest ``n`` with ``power(bound, n) >= power_target``; None for ``bound`` outside (0, 0.5).

    The power is not monotone in n (the binomial is discrete), so the search runs over "teeth": with
    ``N(k)`` the largest ``n >= k`` with ``L(k, n) > B`` (``k - 1`` if none), ``k*(n) = k`` exactly
    for ``n`` in ``T_k = [max(N(k-1) + 1, k), N(k)]``, because ``L(k, n)`` decreases in ``n`` and
    increases in ``k``; the teeth partition the n with ``k*`` defined, in increasing order of n.
    Inside a tooth the power ``P(Bin(n, q) >= k)`` increases in n, so its maximum is at
    ``n = N(k)``, and the first tooth whose maximum reaches the target contains the answer, found
    there by bisection (monotone, exact). ``N(k)`` is found by doubling for an upper end in n and
    bisection (``L(k, .)`` is monotone), for a batch of k at a time, the batch doubling until a
    tooth qualifies. The power tends to 1 (q > B), so this ends. About 20 vectorized passes for
    ``B = 1e-5`` (a few ms).

    Returns:
      The smallest n, or None if ``bound <= 0``, ``bound >= VACUOUS`` or the answer exceeds
      ``n_max``.
    """
    bound, level, ratio = check_bound(bound), check_level(level), check_ratio(ratio)
    if not 0.0 < power_target < 1.0:
        raise ValueError(f"power_target must be in (0, 1), got {power_target}")
    if bound <= 0.0 or bound >= VACUOUS:
        return None
    q = min(1.0, ratio * bound)
    if n_max * q < power_target:  # power <= P(Bin(n, q) >= 1) <= n q: unreachable for n <= n_max
        return None
    cap = 2 * int(n_max) + 2  # N(k) beyond cap only matters as "> n_max" (also keeps int64 safe)
    k_first, batch, n_prev = 1, 64, 0  # n_prev = N(k_first - 1)
    while n_prev < n_max:
        k = np.arange(k_first, k_first + batch, dtype=np.int64)
        valid = _cp_low(k, k, level) > bound
        lo = k.copy()
        hi = 2 * k
        while np.any(grow := valid & (hi < cap) & (_cp_low(k, hi, level) > bound)):
            hi = np.where(grow, np.minimum(2 * hi, cap), hi)
        beyond = valid & (_cp_low(k, hi, level) > bound)  # N(k) >= cap: truncated to cap
        while np.any(step := valid & ~beyond & (hi - lo > 1)):
            mid = (lo + hi) // 2
            ok = _cp_low(k, mid, level) > bound
            lo, hi = np.where(step & ok, mid, lo), np.where(step & ~ok, mid, hi)
        n_top = np.where(beyond, cap, np.where(valid, lo, k - 1))  # N(k), or cap if larger
        start = np.maximum(np.concatenate(([n_prev], n_top[:-1])) + 1, k)
        reach = (n_top >= start) & (stats.binom.sf(k - 1, n_top, q) >= power_target)
        if np.any(reach):
            j = int(np.argmax(reach))
            kj, lo_n, hi_n = int(k[j]), int(start[j]) - 1, int(n_top[j])  # power(hi_n) >= target
            while hi_n - lo_n > 1:
                mid = (lo_n + hi_n) // 2
                if stats.binom.sf(kj - 1, mid, q) >= power_target:
                    hi_n = mid
                else:
                    lo_n = mid
            return hi_n if hi_n <= n_max else None
        n_prev, k_first, batch = int(n_top[-1]), k_first + batch, 2 * batch
    return None


def tightness(bound: float, failures: int, trials: int, level: float = LEVEL):
    """How many times the bound exceeds the failure rate: ``(B / rate, B / U, B / L)``.

    ``rate = failures / trials`` and ``[L, U]`` its Clopper-Pearson interval, so the true ratio
    ``B / p`` lies in ``[B / U, B / L]`` whenever ``p`` lies in ``[L, U]``. With no failures
    ``rate = L = 0``: the ratio and the upper end are ``inf`` (``nan`` for the undefined ``0 / 0``
    when also ``B = 0``).
    """
    bound, level = check_bound(bound), check_level(level)
    failures, trials = check_counts(failures, trials)
    low, high = (float(x) for x in clopper_pearson(failures, trials, level))

    def ratio_of(p: float) -> float:
        if p > 0.0:
            return bound / p
        return math.inf if bound > 0.0 else math.nan

    return ratio_of(failures / trials), ratio_of(high), ratio_of(low)


def classify_bound(bound: float, failures: int, trials: int, level: float = LEVEL) -> str:
    """The verdict (violated, vacuous, untestable or holds) on the bound ``B`` against
    ``failures / trials`` (see the module doc)."""
    bound, level = check_bound(bound), check_level(level)
    failures, trials = check_counts(failures, trials)
    if float(_cp_low(failures, trials, level)) > bound:
        return "violated"
    if bound >= VACUOUS:
        return "vacuous"
    if power(bound, trials, level) < POWER:
        return "untestable"
    return "holds"


@dataclass(frozen=True)
class Verdict:
    """Everything :func:`judge` decides and measures (rates per trial, core_hours in hours)."""

    verdict: str  # violated, vacuous, untestable or holds
    bound: float
    failures: int
    trials: int
    level: float
    rate: float  # failures / trials
    ci_low: float  # two-sided Clopper-Pearson interval of the rate
    ci_high: float
    power: float  # power(bound, trials, level)
    trials_to_test: int | None  # trials for power >= POWER (None: vacuous, zero bound, too many)
    tightness: float  # bound / rate (inf with no failures)
    tightness_low: float  # bound / ci_high
    tightness_high: float  # bound / ci_low (inf with no failures)
    core_hours: float | None  # trials_to_test * seconds_per_trial / 3600 (None when unknown)

    def to_dict(self) -> dict:
        """Plain-JSON dict: infinite or undefined (nan) floats are written as None, never inf."""
        out = asdict(self)
        for key, value in out.items():
            if isinstance(value, float) and not math.isfinite(value):
                out[key] = None
        return out


def judge(
    bound: float,
    failures: int,
    trials: int,
    level: float = LEVEL,
    seconds_per_trial: float | None = None,
) -> Verdict:
    """The verdict with the rate, its interval, power, trials needed, tightness and cost.

    Args:
      bound: the bound ``B`` in [0, 1] on the per-trial failure probability.
      failures, trials: the Monte-Carlo count (``0 <= failures <= trials``, ``trials >= 1``).
      level: two-sided Clopper-Pearson level.
      seconds_per_trial: wall-clock seconds of one trial on one core, for ``core_hours``.
    """
    verdict = classify_bound(bound, failures, trials, level)
    low, high = (float(x) for x in clopper_pearson(failures, trials, level))
    need = trials_to_test(bound, level)
    ratio, t_low, t_high = tightness(bound, failures, trials, level)
    hours = None
    if need is not None and seconds_per_trial is not None:
        hours = need * float(seconds_per_trial) / 3600.0
    return Verdict(
        verdict=verdict,
        bound=float(bound),
        failures=int(failures),
        trials=int(trials),
        level=float(level),
        rate=failures / trials,
        ci_low=low,
        ci_high=high,
        power=power(bound, trials, level),
        trials_to_test=need,
        tightness=ratio,
        tightness_low=t_low,
        tightness_high=t_high,
        core_hours=hours,
    )


def judge_kinds(
    bounds: dict,
    unsafe: int,
    worst: int,
    trials: int,
    level: float = LEVEL,
    seconds_per_trial: float | None = None,
) -> dict[str, tuple[Verdict, Verdict] | None]:
    """`judge` for each bound kind of one run or cell, against two counts.

    Args:
      bounds: ``{kind: bound}`` for every kind in ``BOUND_KINDS``; a bound that is not finite (NaN:
        not computed) gives None for its kind.
      unsafe: the unsafe count (falls competing: a fall ends a trial before it can be unsafe).
      worst: unsafe, falls and divergences together (falls counted as failures).
      trials, level, seconds_per_trial: as in `judge`.

    Returns:
      ``{kind: (verdict against unsafe, verdict against worst) or None}``.
    """
    out = {}
    for kind in BOUND_KINDS:
        b = float(bounds[kind])
        out[kind] = (
            (
                judge(b, unsafe, trials, level, seconds_per_trial),
                judge(b, worst, trials, level, seconds_per_trial),
            )
            if math.isfinite(b)
            else None
        )
    return out
