"""What a certificate (testbed.stats.certify) can give at best: from the design alone
(`certified_floor`: trials, audited states per trial, K) and from the trials alone, whatever the
audit (`any_audit_floor`). docs/certified-bound.md, section 5."""

from __future__ import annotations

import numpy as np

from testbed.stats import LEVEL
from testbed.stats.certify import (
    BIAS_FACTORS,
    DEFICIT_FRACTIONS,
    DELTA_FACTORS,
    SHARES,
    SIGMA_FACTORS,
    STATE_LEVEL,
    _freedman_grid,
    _grid,
    check_inputs,
)
from testbed.stats.deficits import RULES, trial_statements, upper
from testbed.stats.estimation import check_level


def certified_floor(
    trials: int, audit_states: int, K: int, level: float = LEVEL, state_level: float = STATE_LEVEL
) -> float:
    """The smallest bound `certify` can return for a design, whatever the data: with no trial
    exceeding and no trial flagged, the trial and state masses are still the Clopper-Pearson upper
    limits of 0 of ``trials`` at their Bonferroni shares, the state mass times
    ``(K - 1) / (S state_level)`` (the Freedman term, >= 0, is left out). At 1 the design cannot
    certify anything (docs/certified-bound.md, section 5).

    Args:
      trials: n, >= 2.
      audit_states: S, states audited per trial (0: none, the floor is 1).
      K: horizon, steps (>= 1).
      level, state_level: as in `certify`.
    """
    level, state_level = check_level(level), check_level(state_level)
    if trials < 2 or K < 1 or audit_states < 0:
        raise ValueError(f"need trials >= 2, K >= 1, audit_states >= 0; got {trials}, {K}, "
                         f"{audit_states}")  # fmt: skip
    beta = 1.0 - level
    n_trial = len(RULES) * DELTA_FACTORS.size * BIAS_FACTORS.size * DEFICIT_FRACTIONS.size
    n_bs = BIAS_FACTORS.size * SIGMA_FACTORS.size
    trial = float(upper(0, trials, SHARES["trial"] * beta / n_trial))
    if K <= 1:
        return min(1.0, trial)
    if audit_states < 1:
        return 1.0
    factor = (K - 1) / (min(audit_states, K - 1) * state_level)
    return min(1.0, trial + factor * float(upper(0, trials, SHARES["states"] * beta / n_bs)))


def any_audit_floors(
    paths: list[np.ndarray],
    gaps: list[np.ndarray],
    *,
    alpha: float,
    K: int,
    delta_ref: float,
    sigma_ref: float,
    level: float = LEVEL,
    state_level: float = STATE_LEVEL,
) -> tuple[np.ndarray, np.ndarray]:
    """`any_audit_floor` at each ``b*`` of the certificate's grid: ``(biases, floors)``, each
    (B,), the floor with ``b*`` held (the best rule, delta and budget for it)."""
    level, state_level = check_level(level), check_level(state_level)
    n = check_inputs(paths, gaps, delta_ref, sigma_ref)
    h0 = float(np.asarray(paths[0], dtype=float)[0])
    beta = 1.0 - level
    deltas, biases, budgets, sigmas, floor0 = _grid(alpha, K, h0, delta_ref, sigma_ref)
    share = SHARES["trial"] * beta
    trial_mass = trial_statements(paths, gaps, alpha, K, deltas, biases, budgets, share)[2]
    freedman = _freedman_grid(h0, floor0, K, deltas, budgets, sigmas[:1])[:, :, 0]  # (D, Q)
    best = np.min(freedman[None, :, None, :] + trial_mass, axis=(0, 1, 3))  # (B,)
    if K > 1:
        n_bs = BIAS_FACTORS.size * SIGMA_FACTORS.size
        best = best + float(upper(0, n, SHARES["states"] * beta / n_bs)) / state_level
    return biases, np.minimum(1.0, best)


def any_audit_floor(
    paths: list[np.ndarray],
    gaps: list[np.ndarray],
    *,
    alpha: float,
    K: int,
    delta_ref: float,
    sigma_ref: float,
    level: float = LEVEL,
    state_level: float = STATE_LEVEL,
) -> float:
    """A lower bound on what `certify` can give on these trials with *any* audit: every state
    confirmed at every b* of the grid and at its smallest sigma (the Freedman term grows with
    sigma), the state mass at its floor with every state audited (S = K - 1), and the best rule,
    delta, b* and budget for the trials' own statements. It needs only the trials' h paths and
    model margins. At >= 0.5 the trials' own drops and deficits make
    the certificate vacuous whatever audit is run; below it, a large enough audit might not.

    Args: as `certify` (``paths``, ``gaps``, ``alpha``, ``K``, ``delta_ref``, ``sigma_ref``,
      ``level``, ``state_level``).
    """
    refs = dict(alpha=alpha, K=K, delta_ref=delta_ref, sigma_ref=sigma_ref, level=level)
    return float(np.min(any_audit_floors(paths, gaps, **refs, state_level=state_level)[1]))
