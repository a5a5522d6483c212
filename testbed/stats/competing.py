"""Falls as a competing risk: the cumulative incidence of "unsafe" when a fall ends the trial first.

Events on the integer step axis k = 0..K of one trial (``records`` from :mod:`testbed.study.trial`):

* ``"unsafe"``: event 1 at ``k = first_unsafe`` (``h(x_k) < 0``, possibly at k = 0);
* ``"fall"`` / ``"diverged"``: event 2 at ``k = steps_completed + 1`` (the walk ends before it
  reaches ``x_{steps_completed + 1}``, so it can no longer become unsafe);
* ``"safe"``: no event by K, censored at K; ``"short"``: censored at ``steps_completed`` (observed
  through that step, then the time limit ran out).

An event after K counts as censored at K. A trial censored at step c was seen through step c, so it
is at risk for events at k <= c (censoring after events at the same step).

Which rate the verdict should use. The Freedman bound is a statement about the barrier process h of
the stopped process: a fall ends the trial before h can go negative, so what it bounds is
``P(unsafe at some k <= K before falling)`` = ``F_1(K)``, the cumulative incidence of "unsafe" with
falls competing. Its estimator is Aalen-Johansen,

    F_1(t) = sum_{s <= t} S(s-) d_1(s) / n(s),   S(t) = prod_{s <= t} (1 - d(s) / n(s)),

with ``n(s)`` trials at risk at step s, ``d_j(s)`` events of type j there, ``d = d_1 + d_2`` and S
the Kaplan-Meier survival from either event. Without censoring ``F_1(K) = #unsafe / n`` exactly,
i.e. the plain failure fraction (and its Clopper-Pearson interval) is the right rate. Counting falls
as failures estimates ``1 - S(K) = F_1(K) + F_2(K) >= F_1(K)``, an upper bound, reported beside.
Dropping fallen trials from the denominator (``#unsafe / (n - #fall)``) estimates
``F_1 / (1 - F_2)``, the rate among trials that did not fall, above ``F_1`` by the factor
``1 / (1 - F_2)``; treating falls as censoring (Kaplan-Meier of "unsafe") estimates the rate in a
world without falls, also above ``F_1``. Both are biased for what the bound covers; neither is
offered here.

lifelines and ties. ``lifelines.AalenJohansenFitter`` jitters event times that tie across types
(uniform shifts of ``+-1e-4``, with numpy's global RNG) and warns. Here the estimate is made exact
and deterministic: step k is passed as time ``k + 1`` for events and ``k + 1.5`` for censorings (so
a jitter never moves an event past a censoring at the same step, and no event sits at lifelines'
reserved time 0), the jitter uses a fixed ``seed`` (numpy's global RNG state is restored afterwards)
and the step function is read at ``k + 1.25``, after all jittered events of step k. This is exact:
within a block of ``d`` tied events with ``n`` at risk, the i-th event in any order adds
``S(s-) (n - i)/n / (n - i) = S(s-) / n``, so the block adds ``S(s-) d_1 / n``, and the survival
after it is ``S(s-) (n - d) / n``, as in the tied formula. ``cumulative_incidence`` checks
lifelines' numbers against that closed form (:func:`aalen_johansen`). The confidence interval is
lifelines' (Greenwood-type variance, log(-log) transform), on the jittered times; within-tie order
moves it slightly (the seed fixes it). It is undefined where the estimate is 0 (there
``unsafe_low = 0`` and ``unsafe_high = nan``) and after the last trial at risk has an event (nan).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from testbed.stats import LEVEL
from testbed.stats.estimation import check_level

CENSORED, UNSAFE, FALL = 0, 1, 2  # event codes
OUTCOMES = ("safe", "unsafe", "fall", "diverged", "short")
_EXACT_TOL = 1e-9  # lifelines vs closed form (rounding only)


@dataclass(frozen=True)
class CumulativeIncidence:
    """Per-step estimates over ``steps = 0..K`` (probabilities per trial, dimensionless)."""

    K: int
    trials: int
    level: float
    steps: np.ndarray  # 0..K
    unsafe: np.ndarray  # F_1(k): P(unsafe by step k, before any fall), Aalen-Johansen (lifelines)
    unsafe_low: np.ndarray  # lifelines' pointwise level interval of F_1 (see the module doc)
    unsafe_high: np.ndarray
    fall: np.ndarray  # F_2(k): P(fall or divergence by step k, before any unsafe step)
    falls_as_failures: np.ndarray  # 1 - S(k) = F_1 + F_2: unsafe or fallen by k (>= F_1)
    n_unsafe: int  # events of type 1 by K
    n_fall: int  # events of type 2 by K
    n_censored_early: int  # "short" trials censored before K

    def summary(self) -> dict:
        """The estimates at the horizon K, JSON-able (``results.json``'s ``competing``)."""
        K = self.K
        return {
            "unsafe_cif": float(self.unsafe[K]),
            "unsafe_cif_ci": [float(self.unsafe_low[K]), float(self.unsafe_high[K])],
            "fall_cif": float(self.fall[K]),
            "falls_as_failures": float(self.falls_as_failures[K]),
            "censored_early": self.n_censored_early,
        }


def event_times(records, K: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer event/censoring step and event code (0, 1, 2) of each record (see the module doc)."""
    K = int(K)
    if K < 0:
        raise ValueError(f"K must be >= 0, got {K}")
    times, events = [], []
    for i, r in enumerate(records):
        outcome, done = r.get("outcome"), r.get("steps_completed")
        if outcome not in OUTCOMES:
            raise ValueError(f"record {i}: outcome must be one of {OUTCOMES}, got {outcome!r}")
        if not isinstance(done, (int, np.integer)) or done < 0:
            raise ValueError(f"record {i}: steps_completed must be an int >= 0, got {done!r}")
        if outcome == "unsafe":
            t, e = r.get("first_unsafe"), UNSAFE
            if not isinstance(t, (int, np.integer)) or t < 0:
                raise ValueError(f"record {i}: unsafe needs first_unsafe an int >= 0, got {t!r}")
        elif outcome in ("fall", "diverged"):
            t, e = int(done) + 1, FALL
        else:
            t, e = (K if outcome == "safe" else min(int(done), K)), CENSORED
        if t > K:
            t, e = K, CENSORED
        times.append(int(t))
        events.append(e)
    if not times:
        raise ValueError("no records")
    return np.array(times, dtype=np.int64), np.array(events, dtype=np.int64)


def aalen_johansen(times, events, K: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closed-form discrete-time Aalen-Johansen estimate on steps 0..K, ties handled exactly.

    Args:
      times: integer step of each trial's event or censoring (0..K).
      events: 0 (censored), 1 or 2.

    Returns:
      ``(F_1, F_2, S)`` arrays of length K + 1: ``F_j(k) = sum_{s <= k} S(s-1) d_j(s) / n(s)`` and
      the Kaplan-Meier survival from either event ``S(k) = prod_{s <= k} (1 - d(s) / n(s))``, with
      ``n(s) = #{times >= s}``.
    """
    t, e = np.asarray(times, dtype=np.int64), np.asarray(events, dtype=np.int64)
    size = int(K) + 1
    leaving = np.bincount(t, minlength=size)[:size]
    at_risk = t.size - np.concatenate(([0], np.cumsum(leaving)[:-1]))
    d1 = np.bincount(t[e == UNSAFE], minlength=size)[:size]
    d2 = np.bincount(t[e == FALL], minlength=size)[:size]
    safe_n = np.maximum(at_risk, 1)
    surv = np.cumprod(1.0 - (d1 + d2) / safe_n)
    lagged = np.concatenate(([1.0], surv[:-1]))
    return np.cumsum(lagged * d1 / safe_n), np.cumsum(lagged * d2 / safe_n), surv


def _step_lookup(index: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Right-continuous step function with jumps at sorted ``index`` evaluated at ``at``."""
    return values[np.searchsorted(index, at, side="right") - 1]


def _lifelines_cif(times, events, K: int, cause: int, level: float, seed: int, variance: bool):
    """lifelines' Aalen-Johansen for ``cause``, read at the steps (module doc: the time shift)."""
    # lazy: lifelines (pandas) adds ~0.45 s to the bad-input exit of CLIs that import this module
    from lifelines import AalenJohansenFitter  # noqa: PLC0415

    durations = times + 1.0 + 0.5 * (events == CENSORED)
    at = np.arange(K + 1) + 1.25
    state = np.random.get_state()
    try:
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message="Tied event times")
            fit = AalenJohansenFitter(seed=seed, alpha=1.0 - level, calculate_variance=variance)
            fit.fit(durations, events, event_of_interest=cause)
    finally:
        np.random.set_state(state)
    index = fit.cumulative_density_.index.to_numpy(dtype=float)
    cif = _step_lookup(index, fit.cumulative_density_.to_numpy(dtype=float)[:, 0], at)
    if not variance:
        return cif, None, None
    ci = fit.confidence_interval_.to_numpy(dtype=float)  # its column labels are swapped: sort
    low, high = _step_lookup(index, ci.min(axis=1), at), _step_lookup(index, ci.max(axis=1), at)
    return cif, np.where(cif == 0.0, 0.0, low), np.where(cif == 0.0, np.nan, high)


def cumulative_incidence(
    records, K: int, level: float = LEVEL, seed: int = 0
) -> CumulativeIncidence:
    """Cumulative incidence of unsafe (falls competing), of falls, and of either, per step 0..K.

    Args:
      records: finished trials (dicts with "outcome", "first_unsafe", "steps_completed"; leave out
        errored trials).
      K: horizon in steps.
      level: level of lifelines' pointwise interval for ``unsafe``.
      seed: lifelines' tie-jitter seed (changes only the interval, slightly; see the module doc).
    """
    level = check_level(level)
    times, events = event_times(records, K)
    f1, f2, surv = aalen_johansen(times, events, K)
    unsafe, low, high = _lifelines_cif(times, events, K, UNSAFE, level, seed, True)
    fall = _lifelines_cif(times, events, K, FALL, level, seed, False)[0]
    if not (
        np.allclose(unsafe, f1, rtol=0, atol=_EXACT_TOL)
        and np.allclose(fall, f2, rtol=0, atol=_EXACT_TOL)
    ):
        raise RuntimeError("lifelines' Aalen-Johansen estimate differs from the closed form")
    return CumulativeIncidence(
        K=int(K),
        trials=int(times.size),
        level=level,
        steps=np.arange(int(K) + 1),
        unsafe=unsafe,
        unsafe_low=low,
        unsafe_high=high,
        fall=fall,
        falls_as_failures=1.0 - surv,
        n_unsafe=int(np.sum(events == UNSAFE)),
        n_fall=int(np.sum(events == FALL)),
        n_censored_early=int(np.sum((events == CENSORED) & (times < K))),
    )
