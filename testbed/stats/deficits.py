"""The certificate's per-trial statements (testbed.stats.certify): under each deficit rule,
whether a trial's increments stay within delta and its discounted deficit sum within a budget.

Thm. 3's candidate supermartingale
``W_k = -a^(K-k) h_k / d + a^K h_0 / d - sum_{i<=k} a^(K-i) c_i / d`` needs a deficit ``c_{k+1}``,
known at step k, with ``E[h_{k+1} | F_k] >= a h_k - c_{k+1}``. With the model's margin
``gap_k = h_hat_{k+1} - a h_k`` and its mean error ``>= -b*``, any ``c_{k+1} >= b* - gap_k`` will
do. Two rules, both fixed before the data (docs/certified-bound.md, section 1):

* ``"floor"``: ``c_{k+1} = max(0, b* - gap_k)``. A deficit is never negative, so W's increments
  are at most the observable drop below the DTCBF floor, ``g_{k+1} = a h_k - h_{k+1}``: the jump
  statement is ``g <= delta``.
* ``"credit"``: ``c_{k+1} = max(b* - gap_k, -(delta + (1 - a) h_k))``. A step with margin to spare
  earns a credit (a negative deficit) of up to ``delta + (1 - a) h_k``, which later deficits spend.
  W's increment is then ``a^(K-k-1) e_{k+1} / d``, with ``e_{k+1} = min(h_hat_{k+1} - b* - h_{k+1},
  delta + h_k - h_{k+1})``: the model's residual drop beyond b*. The cap keeps the step that ends
  in a fall (``h_{k+1} = h_k``, whose margin is not recorded) within delta whatever its margin.

A trial *exceeds* at ``(delta, b*, C)`` under a rule if some increment is above delta or its deficit
sum, discounted as in W, is above the budget C. The construction is valid under either rule, so the
certificate takes the minimum over both with each statement at its Bonferroni share.
"""

from __future__ import annotations

import numpy as np

from testbed.stats.binomial import clopper_pearson

RULES = ("floor", "credit")


def max_drops(paths: list[np.ndarray], alpha: float) -> np.ndarray:
    """Per trial, ``max_k (alpha h_{k-1} - h_k)`` over the stopped path (-inf for a path of one
    state).

    Each path is ``h_0 .. h_T`` of the stopped process: it ends at the first unsafe state, at the
    last state before a fall, or at K.
    """
    out = np.full(len(paths), -np.inf)
    for i, h in enumerate(paths):
        h = np.asarray(h, dtype=float)
        if h.size >= 2:
            out[i] = float(np.max(alpha * h[:-1] - h[1:]))
    return out


def _weights(alpha: float, K: int, steps: int) -> np.ndarray:
    """W's discount ``alpha^(K-1-k)`` of step k's deficit ``c_{k+1}``, ``k = 0 .. steps - 1``."""
    return alpha ** (K - 1 - np.arange(steps, dtype=float))


def deficit_sums(gaps: list[np.ndarray], alpha: float, K: int, biases: np.ndarray) -> np.ndarray:
    """(B, n): the floor rule's ``sum_k alpha^(K-1-k) max(0, b - gap_k)`` per trial over its steps
    ``k = 0..T-1``.

    ``gap_k = h_hat_{k+1} - alpha h_k`` is the model's margin over the DTCBF floor at step k (known
    at time k); with the model's mean error >= -b, the true deficit of step k is at most
    ``max(0, b - gap_k)``.
    """
    out = np.zeros((len(biases), len(gaps)))
    for i, g in enumerate(gaps):
        g = np.asarray(g, dtype=float)
        out[:, i] = np.maximum(0.0, biases[:, None] - g[None, :]) @ _weights(alpha, K, g.size)
    return out


def credit_terms(
    paths: list[np.ndarray], gaps: list[np.ndarray], alpha: float, K: int, deltas, biases
) -> tuple[np.ndarray, np.ndarray]:
    """The credit rule's per-trial statements: ``(sums, increments)``, each (D, B, n).

    ``sums[d, b, i]``: trial i's ``sum_k alpha^(K-1-k) c_{k+1}`` with
    ``c_{k+1} = max(b - gap_k, -(delta_d + (1 - alpha) h_k))`` over its steps;
    ``increments[d, b, i]``: its largest ``e_{k+1} = alpha h_k - c_{k+1} - h_{k+1}`` (-inf for a
    path of one state). A step without a margin (``gap = -inf``) makes the sum infinite.
    """
    deltas = np.asarray(deltas, dtype=float)[:, None, None]  # (D, 1, 1)
    biases = np.asarray(biases, dtype=float)[None, :, None]  # (1, B, 1)
    shape = (deltas.shape[0], biases.shape[1], len(paths))
    sums, increments = np.zeros(shape), np.full(shape, -np.inf)
    for i, (h, g) in enumerate(zip(paths, gaps)):
        h, g = np.asarray(h, dtype=float), np.asarray(g, dtype=float)
        t = g.size
        if t == 0:
            continue
        c = np.maximum(biases - g, -(deltas + (1.0 - alpha) * h[:t]))  # (D, B, t)
        sums[:, :, i] = c @ _weights(alpha, K, t)
        with np.errstate(invalid="ignore"):  # an infinite deficit: the sum exceeds anyway
            e = alpha * h[:t] - c - h[1 : t + 1]
        increments[:, :, i] = np.max(np.where(np.isnan(e), -np.inf, e), axis=2)
    return sums, increments


def upper(count, n, share_level):
    """One-sided Clopper-Pearson upper limit at confidence ``1 - share_level``."""
    return clopper_pearson(count, n, 1.0 - 2.0 * share_level)[1]


def trial_statements(paths, gaps, alpha, K, deltas, biases, budgets, share, rules=RULES):
    """Per-trial statements ``(rule, delta, b*, C_q)``: a trial exceeds if an increment is above
    delta or its deficit sum above the budget.

    Args:
      paths, gaps: the stopped paths and their margins (testbed.stats.certify.certify).
      alpha, K: DTCBF rate and horizon.
      deltas, biases, budgets: the grid's (D,), (B,), (Q,) values.
      share: the part of ``1 - level`` spent on all of these statements together.
      rules: the deficit rules (a non-empty subset of `RULES`).

    Returns:
      ``(sums, exceed_count, trial_mass)``: the deficit sums per rule (R, D, B, n), the exceeding
      counts (R, D, B, Q) and their Clopper-Pearson upper limits at each statement's share.
    """
    if not rules or any(r not in RULES for r in rules):
        raise ValueError(f"rules must be a non-empty subset of {RULES}, got {rules}")
    n = len(paths)
    shape = (len(deltas), len(biases), n)
    per_rule = {}
    if "floor" in rules:
        floor_sums = np.broadcast_to(deficit_sums(gaps, alpha, K, biases), shape)
        per_rule["floor"] = floor_sums, np.broadcast_to(max_drops(paths, alpha), shape)
    if "credit" in rules:
        per_rule["credit"] = credit_terms(paths, gaps, alpha, K, deltas, biases)
    sums = np.stack([per_rule[r][0] for r in rules])  # (R, D, B, n)
    jumps = np.stack([per_rule[r][1] for r in rules])
    over = np.asarray(deltas, dtype=float)[None, :, None, None]
    exceed = (jumps[:, :, :, None, :] > over[..., None]) | (
        sums[:, :, :, None, :] > np.asarray(budgets)[None, None, None, :, None] * (1 + 1e-12)
    )
    exceed_count = exceed.sum(axis=4)  # (R, D, B, Q)
    return sums, exceed_count, upper(exceed_count, n, share / exceed_count.size)
