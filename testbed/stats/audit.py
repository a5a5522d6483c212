"""Assumption audit: the true conditional mean and variance of h_{k+1} at saved states of the full
body.

Thm. 3 needs, at every step, ``E[h_{k+1} | F_k] >= alpha h_k - c`` and
``Var(h_{k+1} | F_k) <= sigma^2``. Pooled residuals only estimate averages over states
(testbed.stats.estimation); here a trial's full simulation state ``x_k`` (``Walker.snapshot``:
``mj_getState`` of the physics plus the controller's memory) is saved right after impact ``k - 1``,
before the push of step ``k`` is drawn, and the step is re-simulated under ``N`` fresh pushes from
the same distribution (``Walker.restore`` and a fresh push stream; the timing-aware arm's states
are its commits instead, testbed.study.commit_audit). The N values of ``h(x_{k+1})``
estimate the conditional mean and variance at that very state; ``summarize`` checks them state by
state against the DTCBF condition and the sigma bounds (`audit_conditional`: t intervals for the
mean, Bonett intervals for the variance).

A re-simulated step that ends in a fall has no ``x_{k+1}``; it is recorded as NaN and counted apart.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import NamedTuple

import numpy as np
from scipy import stats

from testbed.stats import LEVEL
from testbed.stats.estimation import check_level


def resimulate_step(walker, snap, k: int, n_pushes: int, rng: np.random.Generator, obstacle):
    """``h(x_{k+1})`` under ``n_pushes`` fresh pushes from the saved state ``snap`` of ``x_k``.

    Args:
      walker: the trial's `testbed.sim.walk.Walker` (its state is overwritten).
      snap: ``walker.snapshot()`` taken right after impact ``k - 1`` (``len(events) == k``).
      k: step index of the saved state.
      n_pushes: fresh pushes (one re-simulation each).
      rng: generator of the fresh pushes (drawn in sequence, so the audit is deterministic).
      obstacle: the disk of h.

    Returns:
      (samples, outcomes): ``h(x_{k+1})`` per push (NaN where the robot fell), and the walk outcome
      per push ("ok", "fall", "diverged").
    """
    samples, outcomes = [], []
    for _ in range(n_pushes):
        walker.restore(snap)
        walker.rng = rng
        walker.run_until(k + 1)
        events = walker.controller.events
        if len(events) > k:
            samples.append(float(obstacle.signed_distance(events[k].x_pre[:2])))
            outcomes.append("ok")
        else:
            samples.append(float("nan"))
            outcomes.append(walker.plant.outcome or "short")
    return samples, outcomes


class SigmaCheck(NamedTuple):
    """One sigma bound checked state by state (`audit_conditional`)."""

    sigma: float  # the bound, m
    frac_var_exceeded: float  # share of states whose variance exceeds sigma^2 with confidence
    frac_var_exceeded_point: float  # share whose estimated variance exceeds sigma^2

    def to_dict(self) -> dict:
        return {
            "sigma": self.sigma,
            "frac_var_exceeded": self.frac_var_exceeded,
            "frac_var_exceeded_point": self.frac_var_exceeded_point,
        }


@dataclass(frozen=True)
class AuditSummary:
    """`summarize`'s result: the audited states and, where there are enough of them, the share
    that violates each checked condition. Fields that were not computed are None (``note`` says
    why) and are left out of `to_dict`."""

    states: int  # complete audited states (no re-simulated fall)
    pushes_per_state: int  # fresh pushes per state
    resimulated_falls: int  # re-simulated steps that ended in a fall
    level: float  # confidence level of the per-state intervals
    states_with_falls: int | None = None  # audited states with at least one re-simulated fall
    note: str | None = None  # why the checks were not computed
    ks: list[int] | None = None  # step index of each complete state
    frac_mean_violated: float | None = None  # E[h'] < alpha h_k with confidence
    frac_mean_violated_point: float | None = None  # the same, point estimate
    frac_mean_violated_with_c: float | None = None  # E[h'] < alpha h_k - c with confidence
    frac_mean_violated_with_c_point: float | None = None
    c: float | None = None  # the general condition's drift, m
    bias_mean: float | None = None  # mean over states of E[h'] - h_hat, m
    bias_min: float | None = None  # m
    bias_max: float | None = None  # m
    std_mean: float | None = None  # mean over states of sd(h'), m
    std_max: float | None = None  # m
    max_down: float | None = None  # largest downward deviation from a state's mean, m
    sigma_checks: dict[str, SigmaCheck] | None = None  # by the sigma bound's name
    method: str | None = None  # the intervals used

    def to_dict(self) -> dict:
        """JSON-able, as ``results.json`` stores it under ``audit``."""
        out = {}
        for field in fields(self):
            value = getattr(self, field.name)
            if value is None:
                continue
            if field.name == "sigma_checks":
                value = {name: check.to_dict() for name, check in value.items()}
            out[field.name] = value
        return out


def summarize(
    records: list[dict],
    alpha: float,
    sigmas: dict[str, float],
    c: float = 0.0,
    level: float = LEVEL,
) -> AuditSummary:
    """Audit summary over all audited states of all trials.

    Args:
      records: trial records (testbed.study.trial.run_trial) with their ``audit`` lists.
      alpha: DTCBF rate.
      sigmas: named sigma bounds to check, e.g. ``{"estimated": 0.02, "analytic": 0.015}``.
      c: the general condition's drift; the condition checked is also
        ``E[h_{k+1}|F_k] >= alpha h_k - c``.
      level: confidence level of the per-state intervals.

    Returns:
      An `AuditSummary`: number of states and of pushes, the re-simulated falls, and per check the
      fraction of states that violate it (point estimate, and "with confidence"), plus the largest
      bias and downward deviation seen.
    """
    rows = [a for r in records if "error" not in r for a in r.get("audit", [])]
    if not rows:
        return AuditSummary(
            states=0,
            pushes_per_state=0,
            resimulated_falls=0,
            level=level,
            note="no audited states (dmax = 0, K < 2, or every audited trial ended early)",
        )
    samples = np.array([a["samples"] for a in rows], dtype=float)
    falls = int(np.sum(~np.isfinite(samples)))
    keep = np.all(np.isfinite(samples), axis=1)
    counts = AuditSummary(
        states=int(keep.sum()),
        pushes_per_state=int(samples.shape[1]),
        resimulated_falls=falls,
        level=level,
        states_with_falls=int((~keep).sum()),
    )
    if keep.sum() == 0 or samples.shape[1] < 5:
        return replace(counts, note="too few complete audited states (need >= 5 pushes per state)")
    y = samples[keep]
    h_now = np.array([a["h_k"] for a in rows])[keep]
    pred = np.array([a["h_hat"] for a in rows])[keep]
    first = audit_conditional(y, h_now, alpha, pred, 1.0, level)  # mean checks (sigma unused)
    checks = {}
    for name, sigma in sigmas.items():
        if not (np.isfinite(sigma) and sigma > 0):
            continue
        res = audit_conditional(y, h_now, alpha, pred, sigma, level)
        checks[name] = SigmaCheck(
            sigma=float(sigma),
            frac_var_exceeded=res.frac_var_exceeded,
            frac_var_exceeded_point=res.frac_var_exceeded_point,
        )
    mean = first.mean
    half = first.mean_high - first.mean
    return replace(
        counts,
        ks=[int(a["k"]) for a, ok in zip(rows, keep) if ok],
        frac_mean_violated=first.frac_mean_violated,
        frac_mean_violated_point=first.frac_mean_violated_point,
        frac_mean_violated_with_c=float(np.mean(mean + half < alpha * h_now - c)),
        frac_mean_violated_with_c_point=float(np.mean(mean < alpha * h_now - c)),
        c=float(c),
        bias_mean=float(np.mean(first.bias)),
        bias_min=float(np.min(first.bias)),
        bias_max=float(np.max(first.bias)),
        std_mean=float(np.mean(np.sqrt(first.var))),
        std_max=float(np.max(np.sqrt(first.var))),
        max_down=first.max_down_overall,
        sigma_checks=checks,
        method=first.method,
    )


@dataclass(frozen=True)
class AuditResult:
    """Per-state conditional mean/variance of h_{k+1} from fresh-push re-simulation, and
    summaries."""

    level: float
    n_samples: int  # N fresh pushes per state
    mean: np.ndarray  # (M,) estimated E[h_{k+1} | F_k]
    mean_low: np.ndarray  # (M,) two-sided t interval at `level`
    mean_high: np.ndarray  # (M,)
    var: np.ndarray  # (M,) estimated Var(h_{k+1} | F_k)
    var_low: np.ndarray  # (M,) two-sided Bonett interval at `level`
    var_high: np.ndarray  # (M,)
    bias: np.ndarray  # (M,) mean - predicted_mean
    max_down: np.ndarray  # (M,) max over samples of (mean - h_{k+1})
    mean_violated: np.ndarray  # (M,) bool: mean_high < alpha h_k (violated with confidence)
    mean_violated_point: np.ndarray  # (M,) bool: mean < alpha h_k
    var_exceeded: np.ndarray  # (M,) bool: var_low > sigma_bound^2 (exceeded with confidence)
    var_exceeded_point: np.ndarray  # (M,) bool: var > sigma_bound^2
    frac_mean_violated: float
    frac_mean_violated_point: float
    frac_var_exceeded: float
    frac_var_exceeded_point: float
    max_down_overall: float  # largest downward deviation seen over all states
    method: str


def bonett_variance_interval(samples, level: float = LEVEL) -> tuple[np.ndarray, np.ndarray]:
    """Two-sided kurtosis-adjusted interval for the variance along the last axis (Bonett 2006).

    Distribution-free to first order (it uses the sample kurtosis instead of assuming normality) and
    accurate from about 20 samples.

    Args:
      samples: (..., N) samples, N >= 5.
      level: confidence level.

    Returns:
      ``(low, high)`` arrays of shape (...,).
    """
    y = np.asarray(samples, dtype=float)
    n = y.shape[-1]
    if n < 5:
        raise ValueError(f"need at least 5 samples per state, got {n}")
    z = stats.norm.ppf(0.5 + level / 2)
    var = y.var(axis=-1, ddof=1)
    trimmed = stats.trim_mean(y, 1.0 / (2.0 * np.sqrt(n - 4)), axis=-1)
    ss = np.sum((y - y.mean(axis=-1, keepdims=True)) ** 2, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        kurt = n * np.sum((y - trimmed[..., None]) ** 4, axis=-1) / ss**2
        c = n / (n - z)
        se = c * np.sqrt(np.maximum(kurt - (n - 3.0) / n, 0.0) / (n - 1.0))
        low = np.exp(np.log(c * var) - z * se)
        high = np.exp(np.log(c * var) + z * se)
    zero = var == 0
    return np.where(zero, 0.0, low), np.where(zero, 0.0, high)


def audit_conditional(
    samples_per_state, h_now, alpha, predicted_mean, sigma_bound, level=LEVEL
) -> AuditResult:
    """Check the DTCBF expectation condition and the variance bound state by state.

    For each audited state k, ``samples_per_state[k]`` holds h_{k+1} under N fresh pushes from the
    same saved state. The condition is E[h_{k+1} | F_k] >= alpha h_k; the variance bound is
    Var(h_{k+1} | F_k) <= sigma_bound^2. "With confidence" flags use two-sided ``level`` intervals
    (t for the mean, Bonett for the variance), so a state that satisfies the condition is flagged
    with probability at most (1 - level)/2; over M states expect about M (1 - level)/2 false flags.

    Args:
      samples_per_state: (M, N) samples of h_{k+1}.
      h_now: (M,) h(x_k) of each state.
      alpha: DTCBF rate in (0, 1].
      predicted_mean: (M,) model prediction h_hat_{k+1}.
      sigma_bound: the sigma to check (> 0).
      level: confidence level of the intervals.

    Returns:
      An :class:`AuditResult`.
    """
    level = check_level(level)
    y = np.asarray(samples_per_state, dtype=float)
    if y.ndim != 2:
        raise ValueError(f"samples_per_state must be (M, N), got shape {y.shape}")
    m_states, n = y.shape
    h_now = np.broadcast_to(np.asarray(h_now, dtype=float), (m_states,))
    pred = np.broadcast_to(np.asarray(predicted_mean, dtype=float), (m_states,))
    if not np.all(np.isfinite(y)):
        raise ValueError("samples must be finite")
    mean = y.mean(axis=1)
    var = y.var(axis=1, ddof=1)
    half = stats.t.ppf(0.5 + level / 2, n - 1) * np.sqrt(var / n)
    var_low, var_high = bonett_variance_interval(y, level)
    target = float(alpha) * h_now
    bound2 = float(sigma_bound) ** 2
    mean_violated = mean + half < target
    mean_violated_point = mean < target
    var_exceeded = var_low > bound2
    var_exceeded_point = var > bound2
    max_down = np.max(mean[:, None] - y, axis=1)
    return AuditResult(
        level=level,
        n_samples=n,
        mean=mean,
        mean_low=mean - half,
        mean_high=mean + half,
        var=var,
        var_low=var_low,
        var_high=var_high,
        bias=mean - pred,
        max_down=max_down,
        mean_violated=mean_violated,
        mean_violated_point=mean_violated_point,
        var_exceeded=var_exceeded,
        var_exceeded_point=var_exceeded_point,
        frac_mean_violated=float(mean_violated.mean()),
        frac_mean_violated_point=float(mean_violated_point.mean()),
        frac_var_exceeded=float(var_exceeded.mean()),
        frac_var_exceeded_point=float(var_exceeded_point.mean()),
        max_down_overall=float(max_down.max()),
        method=(
            f"per state: two-sided {level:g} t interval for the mean, two-sided {level:g} Bonett "
            f"(kurtosis-adjusted) interval for the variance, {n} samples"
        ),
    )
