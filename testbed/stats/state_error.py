"""The model's per-state error at audited states: how much of the spread of the audit's means is
the states' own conditional-mean error and how much is the audit's sampling noise, and what it
costs the certificate's per-state test (testbed.stats.certify.state_pass).

Each audited state ``i`` has ``N`` fresh-push samples ``y_ij`` of ``h_{k+1}`` and the model's
prediction ``h_hat_i``. Its error is ``b_i = E[y | x_i] - h_hat_i``. The one-way random-effects
ANOVA (equal ``N``) separates the spread of the means ``ybar_i - h_hat_i`` into the within-state
variance (the mean square within, ``MSW``, the push noise) and the between-state variance of
``b_i``, estimated without bias by ``(MSB - MSW) / N`` (the method of moments; clipped at 0).

`flag_profile` is the share of states the certificate's test does not confirm at each ``b*``
(at the best ``sigma``), for the samples as they are and for the counterfactual in which every
state has the same error, the pooled mean (each state's samples shifted so that its mean is
``h_hat_i + mean_i(ybar_i - h_hat_i)``): the difference is what the per-state spread costs.

What the certificate can afford (docs/certified-bound.md, section 5, "Fourth"): `affordable` picks
the largest ``b*`` whose any-audit floor (testbed.stats.floors.any_audit_floors) is below 0.5,
`share_limit` is the share of states a bound below 0.5 allows unconfirmed there with every state
audited, and `below_share` / `needed_sd` relate that share to the between-state sd (normal
errors: an approximation in the tail). `cv_predictions` and `explained_share` measure how much of
the states' errors a regression on some features removes, out of fold (ridge; folds by trial).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from scipy import stats

from testbed.stats.certify import state_pass


class VarianceComponents(NamedTuple):
    """Per-state errors of one set of audited states, all in the units of h."""

    states: int  # M
    pushes: int  # N samples per state
    mean: float  # mean over states of ybar_i - h_hat_i
    sd_means: float  # sd (ddof 1) over states of ybar_i - h_hat_i
    within_sd: float  # sqrt(MSW): the pushes' sd about each state's mean
    between_sd: float  # sqrt(max(0, (MSB - MSW) / N)): the sd of the states' own errors b_i
    between_ci: tuple[float, float]  # bootstrap interval of between_sd (states resampled)


def _check(samples, h_hat) -> tuple[np.ndarray, np.ndarray]:
    y = np.asarray(samples, dtype=float)
    h = np.asarray(h_hat, dtype=float)
    if y.ndim != 2 or y.shape[0] < 3 or y.shape[1] < 2 or h.shape != (y.shape[0],):
        raise ValueError(
            f"need samples (M >= 3, N >= 2) and h_hat (M,), got {y.shape} and {h.shape}"
        )
    if not (np.all(np.isfinite(y)) and np.all(np.isfinite(h))):
        raise ValueError("samples and h_hat must be finite (stopped-process samples)")
    return y, h


def _between_sd(errors: np.ndarray) -> np.ndarray:
    """``sqrt(max(0, (MSB - MSW) / N))`` of ``errors`` (..., M, N) along the state axis ``-2``."""
    n = errors.shape[-1]
    msw = errors.var(axis=-1, ddof=1).mean(axis=-1)
    msb = n * errors.mean(axis=-1).var(axis=-1, ddof=1)
    return np.sqrt(np.maximum(0.0, (msb - msw) / n))


def variance_components(
    samples, h_hat, level: float = 0.9, resamples: int = 2000, seed: int = 0
) -> VarianceComponents:
    """The one-way ANOVA of the module doc; ``between_ci``: percentile bootstrap at ``level`` over
    states (scipy.stats.bootstrap, ``resamples`` draws from ``numpy.random.default_rng(seed)``;
    ``resamples=0``: no interval, NaN)."""
    y, h = _check(samples, h_hat)
    err = y - h[:, None]
    means = err.mean(axis=1)
    ci = (float("nan"), float("nan"))
    if resamples > 0:
        boot = stats.bootstrap(
            (np.arange(len(err)),),
            lambda idx, axis=-1: _between_sd(err[np.asarray(idx, dtype=int)]),
            n_resamples=resamples,
            confidence_level=level,
            method="percentile",
            vectorized=True,
            rng=np.random.default_rng(seed),
        ).confidence_interval
        ci = (float(boot.low), float(boot.high))
    return VarianceComponents(
        states=len(err),
        pushes=err.shape[1],
        mean=float(means.mean()),
        sd_means=float(means.std(ddof=1)),
        within_sd=float(np.sqrt(err.var(axis=1, ddof=1).mean())),
        between_sd=float(_between_sd(err)),
        between_ci=ci,
    )


def common_error(samples, h_hat) -> np.ndarray:
    """The counterfactual samples: each state's shifted so that its error is the pooled mean."""
    y, h = _check(samples, h_hat)
    err = y.mean(axis=1) - h
    return y - (err - err.mean())[:, None]


def flag_profile(samples, h_hat, biases, sigmas, level: float) -> np.ndarray:
    """(B,) share of states not confirmed by `state_pass` at each ``b*`` of ``biases``, at the
    ``sigma`` of ``sigmas`` that confirms the most."""
    y, h = _check(samples, h_hat)
    ok = state_pass(y, h, np.asarray(biases, float), np.asarray(sigmas, float) ** 2, level)
    return (~ok).mean(axis=2).min(axis=1)


def affordable(floors, target: float = 0.5) -> int | None:
    """Index of the largest ``b*`` of the certificate's grid (ascending) whose any-audit floor
    (testbed.stats.floors.any_audit_floors) is below ``target``; None if none is."""
    hit = np.flatnonzero(np.asarray(floors, dtype=float) < target)
    return int(hit[-1]) if hit.size else None


def share_limit(floor: float, K: int, state_level: float, target: float = 0.5) -> float:
    """The largest share ``x`` of visited states left unconfirmed that a certificate below
    ``target`` allows, with every one of a trial's ``K - 1`` states audited (the smallest state
    mass for a given ``x``: ``(1 - (1 - x)^(K - 1)) / state_level``, states flagged independently)
    and the rest of the bound at ``floor``: ``1 - (1 - state_level (target - floor))^(1/(K-1))``
    (0 when ``floor >= target``)."""
    room = state_level * (target - floor)
    return float(1.0 - (1.0 - room) ** (1.0 / (K - 1))) if room > 0 else 0.0


def below_share(mean: float, between_sd: float, bias: float) -> float:
    """Share of states whose own error is below ``-bias`` if the errors are normal with the
    ANOVA's ``mean`` and ``between_sd`` (an approximation: what an audit with infinitely many
    pushes per state would find)."""
    if between_sd <= 0:
        return float(mean < -bias)
    return float(stats.norm.cdf((-bias - mean) / between_sd))


def needed_sd(mean: float, bias: float, share: float) -> float:
    """The between-state sd at which normal errors with ``mean`` fall below ``-bias`` in just
    ``share`` of states (`below_share`'s inverse in the sd): ``(mean + bias) / z_(1 - share)``;
    0 when ``mean + bias <= 0`` (no sd is small enough) or ``share <= 0``."""
    if share <= 0 or mean + bias <= 0:
        return 0.0
    return float((mean + bias) / stats.norm.ppf(1.0 - share))


def intra_class_correlation(values, groups) -> float:
    """ICC(1) of ``values`` within ``groups`` (one-way ANOVA, unequal group sizes, the
    method-of-moments estimator): the share of the variance that the groups (trials) share.
    Near 0, the states of one trial err independently, as `share_limit` takes them to."""
    v, g = np.asarray(values, dtype=float), np.asarray(groups)
    ids, inv, n = np.unique(g, return_inverse=True, return_counts=True)
    k, total = len(ids), len(v)
    if k < 2 or total <= k:
        raise ValueError(f"need at least 2 groups and more values than groups, got {k}, {total}")
    means = np.bincount(inv, weights=v) / n
    msb = np.sum(n * (means - v.mean()) ** 2) / (k - 1)
    msw = np.sum((v - means[inv]) ** 2) / (total - k)
    n0 = (total - np.sum(n**2) / total) / (k - 1)
    return float((msb - msw) / (msb + (n0 - 1) * msw))


PENALTIES = 10.0 ** np.arange(-2, 5)  # ridge penalties tried, on standardized columns


def _ridge(x, y, penalty):
    """(predict) of ridge regression on ``x`` standardized by its own means and sds."""
    mu, sd = x.mean(axis=0), x.std(axis=0)
    sd = np.where(sd > 0, sd, 1.0)
    z = (x - mu) / sd
    coef = np.linalg.solve(z.T @ z + penalty * np.eye(z.shape[1]), z.T @ (y - y.mean()))
    return lambda x_new: y.mean() + ((x_new - mu) / sd) @ coef


def _folds(groups, folds):
    _, rank = np.unique(np.asarray(groups), return_inverse=True)
    return rank % folds


def cv_predictions(x, y, groups, folds: int = 5, penalties=PENALTIES) -> np.ndarray:
    """Out-of-fold predictions of ``y`` from ``x`` by ridge regression, the folds by ``groups``
    (one trial's states in one fold); each outer fold's penalty chosen by an inner grouped
    cross-validation on its training states alone (nested, so the predictions are honest)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    groups = np.asarray(groups)
    if x.ndim != 2 or len(x) != len(y) or len(groups) != len(y):
        raise ValueError(f"need x (M, F), y (M,), groups (M,), got {x.shape}, {y.shape}")
    fold = _folds(groups, folds)
    if len(np.unique(fold)) < 2:
        raise ValueError(f"need at least 2 groups for {folds} folds")
    out = np.empty_like(y)
    for f in np.unique(fold):
        tr, te = fold != f, fold == f
        inner = _folds(groups[tr], folds)
        losses = []
        for p in penalties:
            sq = 0.0
            for g in np.unique(inner):
                a, b = inner != g, inner == g
                sq += np.sum((y[tr][b] - _ridge(x[tr][a], y[tr][a], p)(x[tr][b])) ** 2)
            losses.append(sq)
        out[te] = _ridge(x[tr], y[tr], penalties[int(np.argmin(losses))])(x[te])
    return out


def r_squared(y, predictions) -> float:
    """``1 - sum((y - pred)^2) / sum((y - mean y)^2)``: out of fold, the cross-validated R^2."""
    y, p = np.asarray(y, dtype=float), np.asarray(predictions, dtype=float)
    return float(1.0 - np.sum((y - p) ** 2) / np.sum((y - y.mean()) ** 2))


def explained_share(errors, predictions, noise_var: float, between_var: float) -> float:
    """Share of the between-state variance that out-of-fold ``predictions`` remove:
    ``1 - (mean squared error - noise_var) / between_var``, with ``noise_var`` the part of each
    error that is the pushes' noise (``MSW / N``); 0 for no better than the mean, 1 for all."""
    e = np.asarray(errors, dtype=float) - np.asarray(predictions, dtype=float)
    if not between_var > 0:
        return float("nan")
    return float(1.0 - (np.mean(e**2) - noise_var) / between_var)
