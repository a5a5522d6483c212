"""Probability bounds of Cosner, Culbertson and Ames (Freedman's inequality with DTCBFs).

All functions broadcast over numpy arrays and return a float for all-scalar input. Safety values
``h``, ``delta`` and ``sigma`` share one unit (e.g. meters for a signed distance); ``K`` counts
steps. Paper numbering: Thm. 1 (Ville), Thm. 2 (Freedman), Thm. 3 (main), Prop. 1 (Freedman vs
Ville), Prop. 2 (ISSf), Cor. 1 (Freedman vs ISSf). The appendix's constructive delta and sigma are
in testbed.stats.delta_sigma.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize, special

PHI = 2.0 * np.log(2.0) - 1.0  # Prop. 1's constant, 2 ln 2 - 1 ~ 0.386
_SERIES_T = 1e-3  # below this argument the rate functions use their Taylor series


def _out(x):
    """Returns a float for 0-d results, the array otherwise."""
    x = np.asarray(x, dtype=float)
    return float(x) if x.ndim == 0 else x


def _check(name, value, ok, what):
    if not np.all(ok):
        raise ValueError(f"{name} must be {what}; got {value!r}")


def _rate_freedman(t):
    """G(t) = ((1 + t) log1p(t) - t) / t >= 0, with G(0) = 0 and G(inf) = inf."""
    t = np.asarray(t, dtype=float)
    small = t < _SERIES_T
    ts = np.where(small, t, 0.0)
    series = ts / 2 - ts**2 / 6 + ts**3 / 12 - ts**4 / 20
    tl = np.where(small, 1.0, t)
    with np.errstate(invalid="ignore"):  # t = inf: (1/t + 1) * inf - 1 = inf
        direct = (1.0 / tl + 1.0) * np.log1p(tl) - 1.0
    return np.where(small, series, direct)


def _rate_finite_n(t):
    """G2(t) = (t + (1 - t) log(1 - t)) / t for t in [0, 1], G2(1) = 1; inf for t > 1."""
    t = np.asarray(t, dtype=float)
    small = t < _SERIES_T
    ts = np.where(small, t, 0.0)
    series = ts / 2 + ts**2 / 6 + ts**3 / 12 + ts**4 / 20
    tl = np.clip(np.where(small, 1.0, t), _SERIES_T, 1.0)
    direct = 1.0 + special.xlog1py(1.0 - tl, -tl) / tl
    return np.where(t > 1.0, np.inf, np.where(small, series, direct))


def freedman(lam, xi):
    """Freedman's tail function H(lam, xi) = (xi^2 / (lam + xi^2))^(lam + xi^2) e^lam (Thm. 2).

    Computed as exp(-lam G(lam / xi^2)) with G(t) = ((1 + t) log1p(t) - t) / t, which is stable for
    lam, xi up to 1e300 and never warns.

    Args:
      lam: threshold of the normalized supermartingale (dimensionless); lam <= 0 gives 1.
      xi: square root of the bound on its predictable quadratic variation (dimensionless, >= 0);
        xi = 0 with lam > 0 gives the limit 0.

    Returns:
      H in [0, 1], a float for scalar input, else an array of the broadcast shape.
    """
    lam, v = np.broadcast_arrays(
        np.asarray(lam, dtype=float), np.square(np.asarray(xi, dtype=float))
    )
    pos = lam > 0
    lp = np.where(pos, lam, 1.0)
    with np.errstate(divide="ignore", over="ignore"):
        log_h = -lp * _rate_freedman(lp / v)
    return _out(np.clip(np.where(pos, np.exp(log_h), 1.0), 0.0, 1.0))


def fan_grama_liu(lam, xi, n):
    """Fan, Grama and Liu's (2012, Thm. 2.1) sharpening of Freedman's inequality.

    For a supermartingale W with W_0 = 0, differences <= 1 and predictable quadratic variation <W>_n
    <= xi^2 (the assumptions of Freedman's Thm. 2, with n = K steps), P{max_{k<=n} W_k >= lam} <=
    H_n(lam, xi) = [(xi^2 / (lam + xi^2))^(lam + xi^2) (n / (n - lam))^(n - lam)]^(n / (n + xi^2))
    for 0 <= lam <= n and 0 for lam > n (W_k <= k). This is Hoeffding's (1963, eq. 2.8) bound with
    per-step variance xi^2 / n, and H_n <= H (Freedman) with equality in the limit n -> inf.

    Args:
      lam: threshold (dimensionless); lam <= 0 gives 1.
      xi: PQV bound's square root (dimensionless, >= 0).
      n: number of steps (>= 1; np.inf gives Freedman's H).

    Returns:
      H_n in [0, 1], a float for scalar input, else an array.
    """
    lam, v, n = np.broadcast_arrays(
        np.asarray(lam, dtype=float),
        np.square(np.asarray(xi, dtype=float)),
        np.asarray(n, dtype=float),
    )
    _check("n", n, n > 0, "> 0 (a number of steps)")
    pos = lam > 0
    lp = np.where(pos, lam, 1.0)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        weight = 1.0 / (1.0 + v / n)
        log_h = -weight * lp * (_rate_freedman(lp / v) + _rate_finite_n(lp / n))
        log_h = np.where(np.isnan(log_h), -np.inf, log_h)  # 0 * inf when xi = inf and lam > n
    return _out(np.clip(np.where(pos, np.exp(log_h), 1.0), 0.0, 1.0))


def _geom_sum(q, k):
    """sum_{j=0}^{k-1} q^j for q in [0, 1] and integer k >= 0, stable near q = 1."""
    q, k = np.broadcast_arrays(np.asarray(q, dtype=float), np.asarray(k, dtype=float))
    near = (q >= 0.5) & (q < 1.0)
    qn = np.where(near, q, 0.5)
    stable = np.expm1(k * np.log1p(qn - 1.0)) / (qn - 1.0)
    qf = np.where(q < 0.5, q, 0.0)
    with np.errstate(invalid="ignore"):
        far = (1.0 - qf**k) / (1.0 - qf)
    return np.where(q == 1.0, k, np.where(near, stable, far))


def _check_steps(name, k, minimum):
    k = np.asarray(k, dtype=float)
    _check(name, k, (k >= minimum) & (k == np.round(k)), f"an integer >= {minimum}")
    return k


def _thm3_lam_xi2(h0, K, delta, sigma, alpha, c, pqv):
    """Normalized threshold lam and PQV bound xi^2 of Thm. 3's proof (general condition)."""
    K = _check_steps("K", K, 1)
    delta, sigma = np.asarray(delta, dtype=float), np.asarray(sigma, dtype=float)
    _check("delta", delta, delta > 0, "> 0")
    _check("sigma", sigma, sigma >= 0, ">= 0")
    alpha = np.asarray(1.0 if alpha is None else alpha, dtype=float)
    c = np.asarray(0.0 if c is None else c, dtype=float)
    _check("alpha", alpha, (alpha > 0) & (alpha <= 1), "in (0, 1]")
    _check("c", c, c >= 0, ">= 0")
    lam = (alpha**K * np.asarray(h0, dtype=float) - c * _geom_sum(alpha, K)) / delta
    if pqv == "linear":
        steps = K * np.ones_like(alpha)
    elif pqv == "geometric":
        steps = _geom_sum(alpha**2, K)
    else:
        raise ValueError(f"pqv must be 'linear' or 'geometric'; got {pqv!r}")
    return lam, np.square(sigma / delta) * steps


def _lam_xi(h0, K, delta, sigma, alpha, c, pqv):
    lam, xi2 = _thm3_lam_xi2(h0, K, delta, sigma, alpha, c, pqv)
    return lam, np.sqrt(xi2)


def freedman_bound(h0, K, delta, sigma, alpha=None, c=None, pqv="linear"):
    """Thm. 3: P{min_{k<=K} h_k < 0} <= H(lam, xi).

    Holds if E[h_{k+1} | F_k] >= alpha h_k - c, E[h_k | F_{k-1}] - h_k <= delta and Var(h_{k+1} |
    F_k) <= sigma^2 for all k <= K. Then lam = (alpha^K h0 - sum_{i=1}^K alpha^(K-i) c) / delta and
    xi^2 = K sigma^2 / delta^2 ("linear", the theorem) or xi^2 = sigma^2 (1 - alpha^(2K)) / (delta^2
    (1 - alpha^2)) ("geometric", the tighter sum of the proof).

    Args:
      h0: initial safety value h(x_0) (units of h).
      K: horizon in steps, integer >= 1.
      delta: bound on the downward jump E[h_k | F_{k-1}] - h_k (units of h, > 0).
      sigma: bound on the conditional standard deviation of h (units of h, >= 0).
      alpha: DTCBF rate in (0, 1]; None means 1 (c-martingale case).
      c: c-martingale drift per step (units of h, >= 0); None means 0 (DTCBF case).
      pqv: "linear" or "geometric".

    Returns:
      The bound in [0, 1], float or array.
    """
    return freedman(*_lam_xi(h0, K, delta, sigma, alpha, c, pqv))


def freedman_curve(h0, K, delta, sigma, alpha, c=0.0) -> np.ndarray:
    """Thm. 3's bound at every horizon ``k = 0..K`` (`freedman_bound`), with its edge cases.

    ``curve[0]`` is 1 if ``h0 < 0`` (unsafe at the start) and 0 otherwise. For ``k >= 1`` it is 1
    if ``h0 <= 0`` or delta or sigma is infinite or NaN (no bound known), 0 if ``delta == 0``
    (Thm. 3 needs ``delta > 0``; the studies pass 0 only at ``dmax = 0``, where nothing is random),
    else ``freedman_bound(h0, k, delta, sigma, alpha, c)``. ``K = 0`` gives ``[curve[0]]``.

    Args:
      h0: initial safety value h(x_0) (units of h); K: horizon in steps, integer >= 0.
      delta, sigma, alpha, c: as in `freedman_bound` (c = 0: the DTCBF condition).

    Returns:
      Array (K + 1,) of bounds in [0, 1].
    """
    if h0 < 0:
        return np.ones(K + 1)
    out = np.zeros(K + 1)
    if not (np.isfinite(delta) and np.isfinite(sigma)) or h0 <= 0:
        out[1:] = 1.0
        return out
    if delta > 0 and K > 0:
        out[1:] = freedman_bound(h0, np.arange(1, K + 1), delta, sigma, alpha=alpha, c=c)
    return out


def fan_grama_liu_bound(h0, K, delta, sigma, alpha=None, c=None, pqv="linear"):
    """Thm. 3 with Fan-Grama-Liu's H_n (n = K) in place of Freedman's H; same assumptions and
    arguments.

    Valid because the martingale of Thm. 3's proof satisfies FGL's hypotheses: differences
    alpha^(K-k) (E[h_k | F_{k-1}] - h_k) / delta <= 1 and PQV <= xi^2 over n = K steps.

    Returns:
      The bound in [0, 1], never above ``freedman_bound`` with the same arguments.
    """
    lam, xi = _lam_xi(h0, K, delta, sigma, alpha, c, pqv)
    return fan_grama_liu(lam, xi, np.asarray(K, dtype=float))


def ville_bound(h0, K, B, alpha=None, c=None):
    """Thm. 1 (Ville): P{min_{k<=K} h_k < 0} <= 1 - lam / B for h <= B.

    lam = alpha^K h0 under the DTCBF condition E[h_{k+1} | F_k] >= alpha h_k, or lam = h0 - c K
    under the c-martingale condition E[h_{k+1} | F_k] >= h_k - c. The paper states no Ville bound
    for both at once.

    Args:
      h0: initial safety value (units of h, <= B).
      K: horizon in steps, integer >= 1.
      B: upper bound on h (units of h, > 0).
      alpha: DTCBF rate in (0, 1] (give alpha or c, not both; neither means a supermartingale-type
        h).
      c: c-martingale drift per step (>= 0).

    Returns:
      The bound clipped to [0, 1].
    """
    if alpha is not None and c is not None:
        raise ValueError("ville_bound takes alpha (DTCBF) or c (c-martingale), not both")
    K = _check_steps("K", K, 1)
    B = np.asarray(B, dtype=float)
    _check("B", B, B > 0, "> 0")
    if alpha is not None:
        alpha = np.asarray(alpha, dtype=float)
        _check("alpha", alpha, (alpha > 0) & (alpha <= 1), "in (0, 1]")
        lam = alpha**K * np.asarray(h0, dtype=float)
    else:
        c = np.asarray(0.0 if c is None else c, dtype=float)
        _check("c", c, c >= 0, ">= 0")
        lam = np.asarray(h0, dtype=float) - c * K
    return _out(np.clip(1.0 - lam / B, 0.0, 1.0))


def issf_floor(h0, k, delta, alpha):
    """Prop. 2 (ISSf): the almost-sure floor h_k >= alpha^k h0 - sum_{i<k} alpha^i delta.

    Holds when E[h_{k+1} | F_k] >= alpha h_k and the jump bound delta hold almost surely.

    Args:
      h0: initial safety value (units of h).
      k: step, integer >= 0.
      delta: jump bound (units of h, > 0).
      alpha: DTCBF rate in [0, 1].

    Returns:
      The floor (units of h).
    """
    k = _check_steps("k", k, 0)
    delta, alpha = np.asarray(delta, dtype=float), np.asarray(alpha, dtype=float)
    _check("delta", delta, delta > 0, "> 0")
    _check("alpha", alpha, (alpha >= 0) & (alpha <= 1), "in [0, 1]")
    with np.errstate(invalid="ignore"):
        lead = np.where(k == 0, 1.0, alpha**k)
    return _out(lead * np.asarray(h0, dtype=float) - delta * _geom_sum(alpha, k))


def issf_safe_level(delta, alpha):
    """Prop. 2: the set {h >= -delta / (1 - alpha)} is forward invariant a.s. (-inf at alpha =
    1)."""
    delta, alpha = np.asarray(delta, dtype=float), np.asarray(alpha, dtype=float)
    with np.errstate(divide="ignore"):
        return _out(-delta / (1.0 - alpha))


def corollary1_bound(h0, K, delta, sigma, alpha, eps):
    """Cor. 1: P{min_{k<=K} h_k < -eps} <= H(alpha^K (h0 + eps) / delta, xi_geo) * 1{-eps >= floor}.

    xi_geo = (sigma / delta) sqrt((1 - alpha^(2K)) / (1 - alpha^2)); the indicator uses Prop. 2's
    almost-sure floor min(h0, issf_floor(h0, K, ...)) (the floor is monotone in k, so this is its
    minimum over k <= K; it equals the paper's alpha^K h0 - sum_{i<K} alpha^i delta whenever h0 >=
    -delta/(1-alpha)). Same hypotheses as Thm. 3 with c = 0.

    Args:
      h0, K, delta, sigma, alpha: as in ``freedman_bound``.
      eps: level-set expansion (units of h, >= 0).

    Returns:
      The bound in [0, 1].
    """
    eps = np.asarray(eps, dtype=float)
    _check("eps", eps, eps >= 0, ">= 0")
    h = np.asarray(h0, dtype=float)
    h_shift = h + eps
    bound = freedman_bound(h_shift, K, delta, sigma, alpha=alpha, pqv="geometric")
    floor = np.minimum(h, issf_floor(h, K, delta, alpha))
    return _out(np.where(-eps >= floor, bound, 0.0))


def prop1_conditions(lam, delta, sigma, K, B):
    """Prop. 1's sufficient conditions for H(lam/delta, sigma sqrt(K)/delta) <= 1 - lam/B.

    lam >= 0, lam delta >= sigma^2 K and lam <= B - delta / phi with phi = 2 ln 2 - 1.

    Args:
      lam: unnormalized threshold, e.g. alpha^K h0 (units of h).
      delta, sigma: jump and standard-deviation bounds (units of h).
      K: horizon in steps.
      B: upper bound on h (units of h).

    Returns:
      Boolean (array) of the broadcast shape.
    """
    lam, delta, sigma, K, B = (np.asarray(a, dtype=float) for a in (lam, delta, sigma, K, B))
    ok = (lam >= 0) & (lam * delta >= sigma**2 * K) & (lam <= B - delta / PHI)
    return bool(ok) if ok.ndim == 0 else ok


def least_conservative_alpha(h0, K, delta, sigma, eps, pqv="linear"):
    """Smallest DTCBF rate alpha in (0, 1] whose Thm. 3 bound (c = 0) is <= eps (scalar arguments).

    With pqv="linear" the bound decreases in alpha (lam = alpha^K h0 / delta grows, xi is fixed), so
    the answer solves bound(alpha) = eps. With pqv="geometric" xi grows with alpha too; a random
    scan of 3000 parameter sets found the bound decreasing there as well, but to be safe the
    crossing is bracketed on a grid in K log(alpha) and the first (smallest-alpha) crossing is
    returned.

    Args:
      h0, K, delta, sigma, pqv: as in ``freedman_bound`` (h0 > 0).
      eps: admissible failure probability in (0, 1).

    Returns:
      alpha in (0, 1] (log bound(alpha) = log eps to ~1e-12).

    Raises:
      ValueError: for bad arguments, or when even alpha = 1 gives a bound above eps.
    """
    if not 0 < eps < 1:
        raise ValueError(f"eps must be in (0, 1); got {eps!r}")
    if not h0 > 0:
        raise ValueError(f"h0 must be > 0 (else the bound is 1 for every alpha); got {h0!r}")

    def excess(alpha):  # log bound - log eps, floored so that log never sees 0
        return np.log(
            max(freedman_bound(h0, K, delta, sigma, alpha=alpha, pqv=pqv), 1e-300)
        ) - np.log(eps)

    if excess(1.0) > 0:
        raise ValueError(
            f"even alpha = 1 gives bound {freedman_bound(h0, K, delta, sigma, pqv=pqv):.4g} > eps "
            f"= {eps}"
        )
    grid = np.exp(
        -np.logspace(3, -10, 400) / K
    )  # ascending in alpha, K log(alpha) from -1e3 to -1e-10
    grid = np.append(grid[grid < 1.0], 1.0)
    values = np.array([excess(a) for a in grid])
    first = int(np.argmax(values <= 0))
    if first == 0:
        return float(grid[0])  # the bound is already below eps at alpha^K = e^-1000
    return float(optimize.brentq(excess, grid[first - 1], grid[first], xtol=1e-15, rtol=1e-14))


def largest_horizon(h0, delta, sigma, eps, alpha=None, c=None, pqv="linear", k_max=10**6):
    """Largest K <= k_max whose Thm. 3 bound is <= eps (scalar arguments), by integer bisection.

    The bound is nondecreasing in K for every supported case: lam(K) = (alpha^K h0 - c sum_{j<K}
    alpha^j) / delta is nonincreasing when h0 >= 0 (when h0 < 0, lam < 0 and the bound is 1 for
    every K), xi^2(K) is nondecreasing for both PQV forms, and H decreases in lam and increases in
    xi.

    Args:
      h0, delta, sigma, alpha, c, pqv: as in ``freedman_bound``.
      eps: admissible failure probability in [0, 1].
      k_max: largest horizon searched (steps).

    Returns:
      The largest such K (an int), 0 when even K = 1 fails, k_max when k_max still satisfies it.
    """
    if not 0 <= eps <= 1:
        raise ValueError(f"eps must be in [0, 1]; got {eps!r}")
    k_max = int(_check_steps("k_max", k_max, 1))

    def ok(k):
        return freedman_bound(h0, k, delta, sigma, alpha=alpha, c=c, pqv=pqv) <= eps

    if not ok(1):
        return 0
    if ok(k_max):
        return k_max
    lo, hi = 1, k_max  # ok(lo), not ok(hi)
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo
