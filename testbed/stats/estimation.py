"""Bias, delta and sigma of Thm. 3 estimated from step-to-step residuals, with one-sided confidence
bounds.

Notation. At step k the model predicts the conditional mean ``h_hat_{k+1}`` of ``h(x_{k+1})`` and
the simulation realizes ``h(x_{k+1})``; the residual is ``r_k = h(x_{k+1}) - h_hat_{k+1}``. Write
``b_k = E[h_{k+1} | F_k] - h_hat_{k+1}`` for the model's bias at step k. The quantities Thm. 3 needs
are

* ``c``: since the controller enforces ``h_hat_{k+1} >= alpha h_k``, the general condition
  ``E[h_{k+1} | F_k] >= alpha h_k - c`` holds with ``c = max(0, -inf_k b_k)``;
* ``delta``: ``E[h_{k+1} | F_k] - h_{k+1} = b_k - r_k <= delta``;
* ``sigma``: ``Var(h_{k+1} | F_k) = Var(r_k | F_k) <= sigma^2``.

What pooled residuals can and cannot say (read before using the numbers):

* The pooled mean residual estimates the *average* bias, not its infimum over states; the pooled
  variance estimates the *average* conditional variance (plus the spread of the bias), not its
  supremum. A state- dependent variance shows up in :func:`binned_variance`; the real check of the
  suprema is the audit (re-simulating saved states under fresh pushes), summarized by
  :func:`testbed.stats.audit.audit_conditional`.
* No finite sample bounds a true maximum without assumptions. ``delta_upper`` is therefore a
  confidence bound on a high *quantile* of the downward deviation, and the probability mass above it
  (``delta_mass``) is reported with it.
* With ``groups`` (trial ids) every bound treats trials, not steps, as the independent units,
  because steps within a trial are dependent in general.

Methods (each bound holds at ``level`` on its own; for a joint statement over the three, Bonferroni:
pass ``level = 1 - (1 - joint) / 3``):

* bias: one-sided Student-t bound on the pooled mean with a cluster-robust (CR1) standard error over
  trials when grouped (``m - 1`` degrees of freedom, m units), the usual ``s / sqrt(n)`` otherwise;
  ``bias_lower`` is the lower bound and ``c_upper = max(0, -bias_lower)``. (The t bound was
  preferred to the bootstrap here: same asymptotics, slightly better small-sample coverage.)
* sigma: BCa bootstrap of the pooled standard deviation (primary, distribution-free, asymptotic);
  ``sigma_upper_chi2 = sqrt((n-1) s^2 / chi2.ppf(1-level, n-1))`` is reported as the alternative,
  exact only for i.i.d. normal residuals (it undercovers for heavy-tailed residuals and ignores
  grouping).
* delta: distribution-free order statistics. The downward deviation of unit u (a step, or a whole
  trial when grouped: its worst step) is ``D_u = b - min r`` over the unit. With ``p = delta_mass``,
  ``delta_upper = mean_upper - X_(j)``, where ``mean_upper`` is the level-(1 - beta/2) t upper bound
  of the mean and ``X_(j)`` is the j-th smallest of the units' minimum residuals, j the largest
  index with ``P(Binomial(m, p) >= j) >= 1 - beta/2`` (beta = 1 - level). Then, with confidence >=
  level, ``P(D_u > delta_upper) <= p``, for any distribution of i.i.d. units (a constant bias is
  assumed; a state-dependent bias is what the audit measures). The default ``delta_mass=None`` picks
  the smallest boundable mass ``p* = 1 - (beta/2)^(1/m)`` (about ``3.7 / m`` at level 0.95), at
  which ``X_(1)`` is the sample minimum; a smaller mass is not boundable and gives
  ``delta_upper = inf``.

The bootstrap draws from a fixed ``seed``, so the estimator is a pure function of its inputs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy import stats

from testbed.stats import LEVEL

_N_BOOT = 2000  # bootstrap resamples
_ROUNDING = 1e-12  # slack on binomial tail probabilities compared at exact equality
_BATCH_ELEMENTS = 4_000_000  # resample-index elements per batch (bounds memory)


@dataclass(frozen=True)
class ResidualStats:
    """Point estimates and one-sided upper/lower confidence bounds from residuals (see module
    doc)."""

    n: int  # residuals used
    n_units: int  # independent units: trials when grouped, else steps
    level: float  # confidence level of each bound
    bias_hat: float  # mean residual
    bias_lower: float  # one-sided lower confidence bound of the mean residual
    c_upper: (
        float  # max(0, -bias_lower): the c of E[h_{k+1}|F_k] >= alpha h_k - c, for the average bias
    )
    delta_hat: float  # max(mean - r): largest downward deviation seen
    delta_upper: (
        float  # upper confidence bound of the (1 - delta_mass)-quantile of the deviation, or inf
    )
    delta_mass: (
        float  # probability mass (per step or per trial, see delta_scope) allowed above delta_upper
    )
    delta_scope: str  # "step" (ungrouped) or "trial" (grouped: the worst step of a trial)
    sigma_hat: float  # sample standard deviation of the residuals
    sigma_upper: float  # primary upper bound: BCa bootstrap
    sigma_upper_chi2: float  # alternative: chi-square bound (i.i.d. normal residuals)
    bias_method: str
    delta_method: str
    sigma_method: str


def check_level(level: float) -> float:
    """``level`` as a float, if it is a confidence level in (0, 1); a ValueError otherwise."""
    level = float(level)
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")
    return level


def _group_sums(r: np.ndarray, groups) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per-unit count, sum, sum of squares and minimum of ``r`` (one unit per residual when
    ungrouped)."""
    if groups is None:
        return np.ones_like(r), r, r * r, r
    g = np.asarray(groups).ravel()
    if g.shape != r.shape:
        raise ValueError(f"groups has {g.size} entries for {r.size} residuals")
    _, inv = np.unique(g, return_inverse=True)
    n_units = int(inv.max()) + 1
    count = np.bincount(inv, minlength=n_units).astype(float)
    s1 = np.bincount(inv, weights=r, minlength=n_units)
    s2 = np.bincount(inv, weights=r * r, minlength=n_units)
    low = np.full(n_units, np.inf)
    np.minimum.at(low, inv, r)
    return count, s1, s2, low


def _mean_std(n, s1, s2):
    """Pooled mean and sample std from (possibly weighted) unit sums; works along the last axis."""
    n_tot = n.sum(axis=-1)
    mean = s1.sum(axis=-1) / n_tot
    ss = s2.sum(axis=-1) - n_tot * mean**2
    var = np.maximum(ss, 0.0) / np.maximum(n_tot - 1.0, 1.0)
    return mean, np.sqrt(var)


def _bca_bound(
    theta_hat: float, boot: np.ndarray, jack: np.ndarray, level: float, upper: bool
) -> float:
    """One-sided BCa bound (Efron 1987) from bootstrap replicates and jackknife (leave-one-unit-out)
    values."""
    frac = np.mean(boot < theta_hat) + 0.5 * np.mean(boot == theta_hat)
    frac = np.clip(frac, 1.0 / (boot.size + 1), boot.size / (boot.size + 1))
    z0 = stats.norm.ppf(frac)
    d = jack.mean() - jack
    denom = 6.0 * np.sum(d * d) ** 1.5
    a = np.sum(d**3) / denom if denom > 0 else 0.0
    z = stats.norm.ppf(level if upper else 1.0 - level)
    shifted = z0 + (z0 + z) / (1.0 - a * (z0 + z))
    return float(np.quantile(boot, stats.norm.cdf(shifted)))


def _bootstrap(count, s1, s2, n_boot: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Bootstrap replicates of the pooled (mean, std), resampling whole units with replacement."""
    m = count.size
    rng = np.random.default_rng(seed)
    means, stds = np.empty(n_boot), np.empty(n_boot)
    batch = max(1, _BATCH_ELEMENTS // m)
    for start in range(0, n_boot, batch):
        stop = min(n_boot, start + batch)
        idx = rng.integers(0, m, size=(stop - start, m))  # (batch, m)
        means[start:stop], stds[start:stop] = _mean_std(count[idx], s1[idx], s2[idx])
    return means, stds


def _jackknife(count, s1, s2) -> tuple[np.ndarray, np.ndarray]:
    """Leave-one-unit-out pooled (mean, std), computed from totals in O(m)."""
    n_j = count.sum() - count
    mean_j = (s1.sum() - s1) / n_j
    ss_j = (s2.sum() - s2) - n_j * mean_j**2
    return mean_j, np.sqrt(np.maximum(ss_j, 0.0) / np.maximum(n_j - 1.0, 1.0))


def order_statistic_index(m: int, mass: float, confidence: float) -> int:
    """Largest j (1-based) with P(Binomial(m, mass) >= j) >= confidence, or 0 if none exists.

    The j-th smallest of m i.i.d. draws is then a lower confidence bound, at ``confidence``, of
    their ``mass``-quantile, whatever their distribution.
    """
    j = np.arange(1, m + 1)
    # At the smallest boundable mass p* = 1 - (1 - confidence)^(1/m) the probability for j = 1
    # equals the confidence exactly, and rounding in p* and in binom.sf decided the comparison
    # either way (0 for 1380 of m = 1..3000: delta_upper = inf at e.g. 500 trials). A 1e-12 slack on
    # the confidence settles the ties.
    ok = stats.binom.sf(j - 1, m, mass) >= confidence - _ROUNDING
    return int(j[ok].max()) if ok.any() else 0


def estimate_residual_stats(
    residuals,
    level: float = LEVEL,
    groups=None,
    *,
    delta_mass: float | None = None,
    n_boot: int = _N_BOOT,
    seed: int = 0,
) -> ResidualStats:
    """Estimate bias, c, delta and sigma with one-sided confidence bounds (methods in the module
    doc).

    Args:
      residuals: realized minus predicted ``h``, any shape (flattened); must be finite.
      level: confidence level of each bound, in (0, 1).
      groups: optional trial id per residual (same size); trials become the independent units.
      delta_mass: probability mass (per unit) allowed above ``delta_upper``; None: the smallest
        boundable.
      n_boot: bootstrap resamples.
      seed: bootstrap seed (fixed, so the result is a function of the inputs).

    Returns:
      A :class:`ResidualStats`.
    """
    level = check_level(level)
    r = np.asarray(residuals, dtype=float).ravel()
    if r.size < 2:
        raise ValueError(f"need at least 2 residuals, got {r.size}")
    if not np.all(np.isfinite(r)):
        raise ValueError("residuals must be finite")
    count, s1, s2, unit_min = _group_sums(r, groups)
    m = count.size
    if m < 2:
        raise ValueError("need at least 2 groups (trials) to bound anything")
    # Shift-invariant statistics: centre first so the sums of squares do not cancel.
    shift = r.mean()
    s2 = s2 - 2.0 * shift * s1 + shift**2 * count
    s1 = s1 - shift * count
    mean_c, std = _mean_std(count, s1, s2)
    mean = float(mean_c + shift)
    _, boot_std = _bootstrap(count, s1, s2, n_boot, seed)
    _, jack_std = _jackknife(count, s1, s2)
    beta = 1.0 - level
    # Cluster-robust (CR1) standard error of the pooled mean; the usual s / sqrt(n) when ungrouped.
    se = np.sqrt(np.sum((s1 - mean_c * count) ** 2) / count.sum() ** 2 * m / (m - 1))
    bias_lower = mean - stats.t.ppf(level, m - 1) * se
    mean_upper = mean + stats.t.ppf(1.0 - beta / 2, m - 1) * se
    sigma_upper = _bca_bound(std, boot_std, jack_std, level, upper=True)
    sigma_chi2 = float(np.sqrt((r.size - 1) * std**2 / stats.chi2.ppf(beta, r.size - 1)))

    if delta_mass is None:
        delta_mass = float(1.0 - (beta / 2) ** (1.0 / m))
    elif not 0.0 < delta_mass < 1.0:
        raise ValueError(f"delta_mass must be in (0, 1), got {delta_mass}")
    j = order_statistic_index(m, delta_mass, 1.0 - beta / 2)
    delta_upper = mean_upper - np.sort(unit_min)[j - 1] if j > 0 else np.inf
    scope = "trial" if groups is not None else "step"
    unit = "trials" if groups is not None else "steps"
    return ResidualStats(
        n=int(r.size),
        n_units=int(m),
        level=level,
        bias_hat=mean,
        bias_lower=float(bias_lower),
        c_upper=float(max(0.0, -bias_lower)),
        delta_hat=float(mean - r.min()),
        delta_upper=float(delta_upper),
        delta_mass=float(delta_mass),
        delta_scope=scope,
        sigma_hat=float(std),
        sigma_upper=float(sigma_upper),
        sigma_upper_chi2=sigma_chi2,
        bias_method=f"one-sided {level:g} Student-t bound, cluster-robust standard error over {m} "
        f"{unit}",
        delta_method=(
            f"order statistic {j} of {m} per-{scope} minimum residuals (binomial, "
            f"distribution-free) below a {1 - beta / 2:g} t upper bound of the mean; mass "
            f"{delta_mass:.3g} per {scope} above"
        ),
        sigma_method=(
            f"one-sided {level:g} BCa bootstrap ({n_boot} resamples over {m} {unit}) of the "
            "pooled std; chi-square alternative assumes i.i.d. normal residuals"
        ),
    )


class BinnedVariance(NamedTuple):
    """Residual mean and variance per covariate bin."""

    edges: np.ndarray  # (B + 1,) bin edges
    count: np.ndarray  # (B,) residuals per bin
    mean: np.ndarray  # (B,) mean residual (nan where count < 1)
    var: np.ndarray  # (B,) sample variance (nan where count < 2)
    var_upper: np.ndarray  # (B,) one-sided 0.95 chi-square upper bound (i.i.d. normal within a bin)


def binned_variance(residuals, covariate, bins=10) -> BinnedVariance:
    """Residual variance against a covariate (e.g. h_k or push phase), to show state dependence.

    The pooled variance is an average over states; this shows how far the per-state variance spreads
    around it. It is a diagnostic: the supremum of Var(h_{k+1} | F_k) is checked by the audit.

    Args:
      residuals: (n,) residuals.
      covariate: (n,) covariate value per residual.
      bins: number of equal-count bins (quantile edges), or an increasing array of edges.

    Returns:
      A :class:`BinnedVariance`; values outside the edges are dropped, the last bin is closed.
    """
    r = np.asarray(residuals, dtype=float).ravel()
    x = np.asarray(covariate, dtype=float).ravel()
    if r.shape != x.shape:
        raise ValueError(f"residuals ({r.size}) and covariate ({x.size}) differ in size")
    if np.ndim(bins) == 0:
        edges = np.unique(np.quantile(x, np.linspace(0.0, 1.0, int(bins) + 1)))
    else:
        edges = np.asarray(bins, dtype=float)
        if edges.ndim != 1 or edges.size < 2 or np.any(np.diff(edges) <= 0):
            raise ValueError(
                "bin edges must be a strictly increasing 1-D array of at least 2 values"
            )
    which = np.searchsorted(edges, x, side="right") - 1
    which[x == edges[-1]] = edges.size - 2
    keep = (which >= 0) & (which < edges.size - 1)
    nb = edges.size - 1
    count = np.bincount(which[keep], minlength=nb).astype(float)
    s1 = np.bincount(which[keep], weights=r[keep], minlength=nb)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = s1 / count
        dev = r[keep] - mean[which[keep]]
        var = np.bincount(which[keep], weights=dev * dev, minlength=nb) / (count - 1.0)
        var = np.where(count >= 2, var, np.nan)
        mean = np.where(count >= 1, mean, np.nan)
        dof = np.maximum(count - 1.0, 1.0)
        var_upper = np.where(count >= 2, dof * var / stats.chi2.ppf(0.05, dof), np.nan)
    return BinnedVariance(edges, count.astype(int), mean, var, var_upper)
