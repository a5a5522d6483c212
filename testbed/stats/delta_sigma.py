"""Constructive (delta, sigma) of Thm. 3 from the disturbance (Cosner, Culbertson and Ames,
appendix).

Thm. 3 needs ``E[h_{k+1} | F_k] - h_{k+1} <= delta`` and ``Var(h_{k+1} | F_k) <= sigma^2``; these
give both from what is known about the disturbance: a Lipschitz constant of h, the norm moments of a
zero-mean position disturbance, or its distribution (disk- or box-uniform). testbed.stats.bounds
turns (delta, sigma) into failure probabilities and re-exports these functions.

All functions broadcast over numpy arrays and return floats for all-scalar input; delta and sigma
are in units of h.
"""

from __future__ import annotations

import numpy as np


def _out(x):
    """Returns a float for 0-d results, the array otherwise (as testbed.stats.bounds does)."""
    x = np.asarray(x, dtype=float)
    return float(x) if x.ndim == 0 else x


def lipschitz_delta_sigma(L, dmax):
    """Appendix proposition: (delta, sigma) = (2 L dmax, L dmax).

    Holds for x_{k+1} = F(x_k) + d_k with ||d_k|| <= dmax and h globally L-Lipschitz: the jump is at
    most L E||d|| + L ||d|| <= 2 L dmax, and h(x_{k+1}) lies in an interval of width 2 L dmax, so
    Popoviciu's inequality gives Var <= L^2 dmax^2.

    Args:
      L: Lipschitz constant of h (units of h per unit of x, >= 0).
      dmax: disturbance norm bound (units of x, >= 0).

    Returns:
      (delta, sigma) in units of h.
    """
    L, dmax = np.asarray(L, dtype=float), np.asarray(dmax, dtype=float)
    return _out(2.0 * L * dmax), _out(L * dmax)


def triangle_delta_sigma(mean_norm, max_norm, mean_sq_norm):
    """Appendix construction for h(x) = ||p - rho|| - r with a zero-mean position disturbance b.

    Triangle inequality: E[h] - h <= E||b|| + max||b||; Jensen: E||a + b|| >= ||a||, so
    Var(||a + b||) <= E||a + b||^2 - ||a||^2 = E||b||^2. Holds for any zero-mean distribution of b.

    Args:
      mean_norm: E||b|| (units of p).
      max_norm: essential sup of ||b|| (units of p).
      mean_sq_norm: E||b||^2 (units of p squared).

    Returns:
      (delta, sigma) = (mean_norm + max_norm, sqrt(mean_sq_norm)).
    """
    mean_norm, max_norm = np.asarray(mean_norm, dtype=float), np.asarray(max_norm, dtype=float)
    return _out(mean_norm + max_norm), _out(np.sqrt(np.asarray(mean_sq_norm, dtype=float)))


def ball_uniform_delta_sigma(dmax):
    """Paper appendix: b uniform on the 2-D disk of radius dmax gives (5/3 dmax, dmax / sqrt(2)).

    ``triangle_delta_sigma`` with E||b|| = 2/3 dmax, max||b|| = dmax, E||b||^2 = dmax^2 / 2; exact
    bounds for any position a (rigorous, no linearization). Note: the 2-D marginal of a 4-D
    ball-uniform disturbance is not disk-uniform; this assumes the position part itself is
    disk-uniform.

    Args:
      dmax: disk radius (units of position).

    Returns:
      (delta, sigma) in units of h.
    """
    return triangle_delta_sigma(
        2.0 / 3.0 * np.asarray(dmax, dtype=float),
        dmax,
        np.square(np.asarray(dmax, dtype=float)) / 2.0,
    )


def box_uniform_delta_sigma(dmax):
    """The paper code's values for b uniform on the box [-dmax, dmax]^2: (2 dmax, dmax / sqrt(3)).

    These are first-order (locally linear h) values, not the appendix's triangle-inequality ones
    (which give E||b|| + sqrt(2) dmax ~ 2.18 dmax and sigma^2 = 2/3 dmax^2). For h = ||a + b|| - r:
    the jump is <= sqrt(2) dmax + dmax^2 / (3 ||a||) (<= 2 dmax once ||a|| >= 0.57 dmax), and
    Var(h) = Var(e^T b) + O(dmax^4 / ||a||^2) = dmax^2 / 3 - c dmax^4 / ||a||^2 with c in
    [1/180, 4/45] (diagonal to axis-aligned e): it holds, with a relative margin of only
    ~(dmax / ||a||)^2 / 60
    along the diagonals. For the linear halfspace h_bar = e^T (a + b) - r both values hold exactly
    (sigma with equality). tests/test_delta_sigma.py checks them by quadrature and Monte-Carlo for
    ||a|| >= sqrt(2) - 0.5 and dmax <= 0.1.

    Args:
      dmax: half-width of the box (units of position).

    Returns:
      (delta, sigma) in units of h.
    """
    dmax = np.asarray(dmax, dtype=float)
    return _out(2.0 * dmax), _out(dmax / np.sqrt(3.0))
