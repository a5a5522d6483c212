"""Anytime-valid confidence sequence for a Bernoulli rate (Robbins' beta-binomial mixture).

Used by ``--trials auto``, which adds trials in batches until a verdict is decided: a fixed-n
interval (Clopper-Pearson) looked at after every batch loses its coverage (optional stopping), a
confidence sequence does not.

Construction. With ``S_n`` failures in ``n`` i.i.d. Bernoulli(p) trials and a Beta(a, b)
mixing prior,

    M_n(p) = B(a + S_n, b + n - S_n) / B(a, b) / (p^S_n (1 - p)^(n - S_n)),

the ratio of the beta-binomial marginal likelihood to the likelihood at p, is a nonnegative
martingale under p with ``M_0 = 1`` (a mixture of the likelihood-ratio martingales
``prod (r/p)^x ((1-r)/(1-p))^(1-x)`` over r ~ Beta(a, b)). By Ville's inequality
``P(exists n : M_n(p) >= 1/alpha) <= alpha``, so

    C_n = {p : M_n(p) < 1/alpha},  alpha = 1 - level,

covers p at every n simultaneously with probability >= level; so does the running intersection of
``C_1..C_n``, which may therefore be used and is never wider. ``log M_n(p)`` is convex in p with its
minimum at ``S_n / n``, where ``M_n <= 1`` (the marginal likelihood is at most the maximum
likelihood), so ``C_n`` is an interval whose ends solve ``log M_n(p) = log(1/alpha)``; they are
found by brentq in ``u = log p``, so tiny rates keep their relative accuracy (an upper end near 1
is accurate to the resolution of a double near 1). The lower end is 0 when ``S_n = 0`` (then
``M_n(p) -> B(a, b + n) / B(a, b) < 1`` as p -> 0), the upper end 1 when ``S_n = n``.

Prior. Any fixed, data-independent (a, b) gives a valid sequence; the prior sets where it is tight.
Intervals at level 0.95 (measured; Clopper-Pearson at fixed n for scale, not time-uniform):

    a, b        (0, 500)          (5, 500)          (150, 500)        (0, 50000)
    CP          [0, 0.0074]       [0.0033, 0.0232]  [0.2601, 0.3423]  [0, 7.4e-05]
    0.5, 0.5    [0, 0.0133]       [0.0012, 0.0348]  [0.2309, 0.3758]  [0, 1.80e-04]
    1, 1        [0, 0.0183]       [0.0009, 0.0379]  [0.2328, 0.3736]  [0, 2.76e-04]
    1, 10       [0, 0.0138]       [0.0015, 0.0319]  [0.2282, 0.3790]  [0, 2.30e-04]
    0.5, 5      [0, 0.0106]       [0.0016, 0.0312]  [0.2296, 0.3774]  [0, 1.53e-04]
    0.5, 50     [0, 0.0084]       [0.0019, 0.0292]  [0.1818, 0.4396]  [0, 1.29e-04]
    1, 100      [0, 0.0095]       [0.0021, 0.0281]  [0.1550, 0.4790]  [0, 1.84e-04]

With no events the upper end is about ``(log(1/alpha) + a log((b + n) / b)) / n``, so a small ``a``
(mass near 0, as in Jeffreys' a = 1/2) matters most for rare events. The default ``a = 0.5, b = 5``
(prior mean 0.09) is sized for the rare failure rates this testbed measures: 20-40 % narrower than
the uniform prior at few events, about as wide as Jeffreys' at rates ~0.3, where the priors
concentrated at small p (b = 50, 100) are 75-120 % wider.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize, special

from testbed.stats import LEVEL
from testbed.stats.estimation import check_level
from testbed.stats.verdict import VACUOUS, check_bound, check_counts, check_ratio

PRIOR_A = 0.5  # Beta(a, b) mixing prior of the default confidence sequence
PRIOR_B = 5.0


def log_mixture_martingale(p, successes, trials, a: float = PRIOR_A, b: float = PRIOR_B):
    """``log M_n(p)`` of the module doc, broadcast over ``p``, ``successes = S_n``, ``trials = n``.

    Natural log: ``log B(a + S, b + n - S) - log B(a, b) - S log p - (n - S) log(1 - p)``, with
    scipy's betaln / xlogy / xlog1py (exact zeros at ``S = 0`` or ``S = n``).
    """
    p = np.asarray(p, dtype=float)
    s = np.asarray(successes, dtype=float)
    n = np.asarray(trials, dtype=float)
    log_marginal = special.betaln(a + s, b + n - s) - special.betaln(a, b)
    return log_marginal - special.xlogy(s, p) - special.xlog1py(n - s, -p)


def _ends(s: int, n: int, a: float, b: float, log_bar: float) -> tuple[float, float]:
    """Ends of ``{p : log M_n(p) < log_bar}``: roots on either side of ``s / n`` (brentq in log p).

    With ``c = log B(a + s, b + n - s) - log B(a, b) < 0`` and ``f(u) = log M_n(e^u) - log_bar``:
    ``f`` decreases below ``u = log(s / n)`` and increases above, ``f(log(s / n)) < 0``. Brackets:
    lower, ``-(n - s) log(1 - p) >= 0`` gives ``f > 0`` once ``s u < c - log_bar``; upper,
    ``-s log p >= 0`` gives ``f > 0`` once ``(n - s) log(1 - p) < c - log_bar``, pushed beyond
    ``s / n`` (``1 - p`` divided by 10 until ``f > 0``) when needed.
    """
    c = float(special.betaln(a + s, b + n - s) - special.betaln(a, b))

    def f(u: float) -> float:
        return c - s * u - float(special.xlog1py(n - s, -np.exp(u))) - log_bar

    # a point of the set inside (0, 1): the MLE, or for s = 0 a p <= 1/2 with
    # -n log(1 - p) <= 2 n p <= (log_bar - c) / 2, so that f <= (c - log_bar) / 2 < 0
    u_mid = np.log(s / n) if s > 0 else np.log(min(0.5, (log_bar - c) / (4.0 * n)))
    low = 0.0
    if s > 0:
        u_lo = min((c - log_bar) / s - 1.0, u_mid - 1.0)
        low = float(np.exp(optimize.brentq(f, u_lo, u_mid, xtol=1e-300, rtol=1e-14)))
    if s == n:
        return low, 1.0
    q = min(np.exp((c - log_bar) / (n - s) - 1.0), 0.5 * (1.0 - np.exp(u_mid)))  # 1 - p
    while f(np.log1p(-q)) <= 0.0:
        q /= 10.0
    high = float(np.exp(optimize.brentq(f, u_mid, np.log1p(-q), xtol=1e-300, rtol=1e-14)))
    return low, high


def beta_binomial_cs(
    successes, trials, level: float = LEVEL, a: float = PRIOR_A, b: float = PRIOR_B
):
    """The confidence sequence's interval ``C_n = {p : M_n(p) < 1/(1 - level)}`` at ``(S_n, n)``.

    Args:
      successes: ``S_n``, the count of events (failures of the system under test); array-like of
        ints.
      trials: ``n >= 1``, broadcast against ``successes``.
      level: coverage, simultaneously over all n.
      a, b: the Beta(a, b) mixing prior (> 0), fixed before seeing data.

    Returns:
      ``(low, high)`` arrays (floats for scalar inputs); ``low = 0`` when ``S_n = 0``, ``high = 1``
      when ``S_n = n``.
    """
    level = check_level(level)
    if not (a > 0 and b > 0):
        raise ValueError(f"prior parameters must be > 0, got a={a}, b={b}")
    s, n = np.broadcast_arrays(np.asarray(successes), np.asarray(trials))
    if not (np.issubdtype(s.dtype, np.integer) and np.issubdtype(n.dtype, np.integer)):
        raise ValueError("successes and trials must be integers")
    if np.any(n < 1) or np.any(s < 0) or np.any(s > n):
        raise ValueError("need 0 <= successes <= trials and trials >= 1")
    log_bar = -np.log1p(-level)
    low, high = np.empty(s.shape), np.empty(s.shape)
    for idx in np.ndindex(s.shape):
        low[idx], high[idx] = _ends(int(s[idx]), int(n[idx]), a, b, log_bar)
    if low.ndim == 0:
        return float(low), float(high)
    return low, high


def running_cs(outcomes, level: float = LEVEL, a: float = PRIOR_A, b: float = PRIOR_B):
    """Running intersection of ``C_1..C_n``, n = 1..N, for a 0/1 sequence in trial order.

    Args:
      outcomes: length-N sequence of 0/1 (1 = event), in the order the trials were run.

    Returns:
      ``(low, high)``, arrays of length N: ``max`` of the lower and ``min`` of the upper ends so
      far. Valid simultaneously over n at ``level`` like ``C_n`` itself.
    """
    x = np.asarray(outcomes).ravel()
    if x.size == 0 or not np.all((x == 0) | (x == 1)):
        raise ValueError("outcomes must be a non-empty 0/1 sequence")
    s = np.cumsum(x.astype(np.int64))
    n = np.arange(1, x.size + 1)
    low, high = beta_binomial_cs(s, n, level, a, b)
    return np.maximum.accumulate(low), np.minimum.accumulate(high)


def sequential_verdict(
    bound: float,
    successes: int,
    trials: int,
    level: float = LEVEL,
    ratio: float = 2.0,
    a: float = PRIOR_A,
    b: float = PRIOR_B,
) -> str:
    """Anytime-valid analogue of :func:`testbed.stats.verdict.classify_bound`, to check after each
    batch.

    With ``[low, high]`` the sequence's interval at ``(successes, trials)`` (pass the running
    intersection's ends through :func:`running_cs` for the same guarantee with a tighter set):

    * ``"violated"``: ``low > bound``;
    * ``"vacuous"``: ``bound >= VACUOUS`` (0.5) and not violated;
    * ``"holds"``: ``high < ratio * bound``: the data confidently exclude rates of ``ratio`` times
      the bound or more (the sequential counterpart of "the test has power against ratio x bound");
    * ``"undecided"``: otherwise; add trials.

    Each of "violated" and "holds" is wrong with probability at most ``1 - level`` whenever the loop
    stops, because the sequence covers the true rate at all n at once.
    """
    bound, ratio = check_bound(bound), check_ratio(ratio)
    successes, trials = check_counts(successes, trials)
    low, high = beta_binomial_cs(successes, trials, level, a, b)
    if low > bound:
        return "violated"
    if bound >= VACUOUS:
        return "vacuous"
    if high < ratio * bound:
        return "holds"
    return "undecided"
