"""A certified Freedman bound from simulated data: every assumption of Thm. 3 checked or paid for.

Statement. With probability >= ``level`` over the simulated sample (the trials and the audit's fresh
pushes), ``P(the stopped process is unsafe by K) <= bound``, where the process stops at its first
fall (falls compete with unsafe: see testbed.stats.competing). The derivation, with the theorem used
at each step, is ``docs/certified-bound.md``; in short:

* The candidate supermartingale of Thm. 3's proof, with a per-step deficit ``c_i`` known at time
  ``i - 1``: ``W_k = -a^(K-k) h_k / d + a^K h_0 / d - sum_{i<=k} a^(K-i) c_i / d``, is a
  supermartingale if ``E[h_i | F_{i-1}] >= a h_{i-1} - c_i`` in every visited state, and Freedman's
  inequality (the paper's Thm. 2, stated for supermartingales with the conditional variance) applies
  to it directly, without Doob's decomposition.
* Write ``E[h_{k+1} | F_k] = h_hat_{k+1} + b(x_k)``: the model's mean plus its error. With the
  model's margin ``gap_k = h_hat_{k+1} - a h_k`` (recorded at every step) and ``b >= -b*`` in every
  state, any observable ``c_{k+1} >= b* - gap_k`` will do. Two rules (testbed.stats.deficits):
  ``max(0, b* - gap_k)``, whose increments are at most the observable drop ``g_k = a h_{k-1} - h_k``
  over d, and ``max(b* - gap_k, -(d + (1 - a) h_k))``, which credits the steps with margin to
  spare and whose increments are at most the model's residual drop beyond b* over d. Either way the
  per-trial discounted deficit sum and the largest increment are observable.
* Tail split: clip the increments at 1 (a 1-Lipschitz map: still a supermartingale, variance not
  larger). Where no increment exceeds ``delta`` and the deficit sum stays within a budget ``C``, the
  clipped process equals W and unsafe implies ``max W >= (a^K h_0 - C) / d``; so
  ``P(unsafe) <= H((a^K h_0 - C) / delta, sigma sqrt(K) / delta) + P(a trial exceeds) + P(bad)``,
  the middle term a Clopper-Pearson upper limit over trials.
* The state conditions (``b >= -b*``, variance <= ``sigma^2``) cannot be checked in every state. A
  trial is *bad* if it visits a state where either fails. The audit re-simulates ``S`` states per
  trial, drawn uniformly without replacement from ``1..K-1`` independently of the pushes, under
  ``N`` fresh pushes each; a state is *flagged* unless one-sided ``state_level`` tests confirm both.
  A bad state is flagged with probability >= ``state_level`` and drawn with probability >=
  ``S / (K - 1)``, so ``P(bad) <= P(flagged trial) (K - 1) / (S state_level)``, bounded by a
  Clopper-Pearson upper limit over trials. The initial state is common to all trials: it is tested
  on the ``h_1`` of every trial.
* ``(rule, delta, b*, C, sigma)`` is chosen from a grid fixed before the data (both rules,
  multiples of the push distribution's analytic delta and sigma, fractions of ``a^K h_0``); every
  statement on the grid is made at its Bonferroni share of ``1 - level``, so the minimum over the
  grid is valid.

What remains approximate: the per-state tests (one-sided t for the mean, Bonett's interval for the
variance) are asymptotic in the pushes per state, and so is the test of the initial state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from testbed.stats import LEVEL, bounds
from testbed.stats.audit import bonett_variance_interval
from testbed.stats.deficits import RULES, trial_statements, upper
from testbed.stats.estimation import check_level

DELTA_FACTORS = 2.0 ** (np.arange(-2, 9) / 2)  # delta grid / analytic delta: 0.5 .. 16
BIAS_FACTORS = np.concatenate(
    [[0.0], 2.0 ** (np.arange(-6, 5) / 2)]
)  # b* / analytic sigma: 0, 1/8 .. 4
DEFICIT_FRACTIONS = np.arange(20) / 20  # C_q / (alpha^K h_0): 0, 0.05 .. 0.95
SIGMA_FACTORS = 2.0 ** (np.arange(-2, 9) / 4)  # sigma grid / analytic sigma: 0.71 .. 4
SHARES = {"trial": 0.6, "states": 0.3, "initial": 0.1}  # split of 1 - level over the statements
STATE_LEVEL = 0.9  # one-sided level of each audited state's tests


@dataclass(frozen=True)
class AuditData:
    """Audited states of one run (testbed.stats.audit): fresh-push samples of ``h(x_{k+1})`` per
    state.

    ``samples`` uses the stopped process: a re-simulated push that ended in a fall leaves
    ``h(x_{k+1}) = h(x_k)``. States at or after a trial's first unsafe step are stopped too and must
    be left out by the caller (the certificate counts them as good).
    """

    trial: np.ndarray  # (M,) trial index of each audited state
    h_now: np.ndarray  # (M,) h(x_k)
    h_hat: np.ndarray  # (M,) the model's predicted mean of h(x_{k+1}) at that state
    samples: np.ndarray  # (M, N) h(x_{k+1}) under N fresh pushes
    draws: int  # S: states drawn per trial (uniformly, without replacement, from 1..K-1)
    missing: np.ndarray | None = (
        None  # (n,) bool: a trial with a drawn, visited, unaudited state (flagged)
    )
    k: np.ndarray | None = None  # (M,) index of each audited state in its trial, where known
    walked: np.ndarray | None = None  # (M,) bool: every re-simulation reached the next state


@dataclass(frozen=True)
class Certificate:
    """The certified bound and its parts (all probabilities; lengths in the units of h)."""

    bound: float  # certified P(unsafe by K), min over the grid, <= 1
    level: float  # joint confidence over the sample
    freedman: float  # H((alpha^K h_0 - deficit) / delta, sigma sqrt(K) / delta) at the chosen point
    trial_mass: float  # upper limit of P(some increment > delta, or the deficit sum > its budget)
    state_mass: float  # (K - 1) / (S state_level) x upper limit of P(a trial has a flagged state)
    rule: str  # the deficit rule chosen (testbed.stats.deficits: "floor" or "credit")
    delta: float  # chosen delta
    bias: float  # chosen b*: the model's mean error is >= -b* in every visited state
    deficit: float  # chosen budget C_q of the per-trial deficit sum
    sigma: float  # chosen sigma
    trials: int
    states: int  # audited states used
    flagged_trials: int  # trials with a flagged state at the chosen (b*, sigma)
    exceeding_trials: int  # trials with an increment above delta or a deficit sum above the budget
    initial_ok: bool  # the initial state passed its test at the chosen (b*, sigma)
    reason: str  # why the bound is 1, or "" when it is not
    deficit_median: float  # median per-trial deficit sum at the chosen rule, delta and b*
    gap_deficit_median: float  # the same at b* = 0: what the realized model margins alone cost
    threshold: float  # alpha^K h_0, what the deficit budget is taken from
    # per b* of the grid: (b*, flagged trials at the best sigma, median deficit sum)
    profile: tuple = ()

    def to_dict(self) -> dict:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["profile"] = [
            dict(zip(("bias", "flagged_trials", "deficit_median"), p)) for p in self.profile
        ]
        return out


def check_inputs(paths, gaps, delta_ref: float, sigma_ref: float) -> int:
    """The number of trials, after checking what `certify` and its floors need: at least 2
    trials, one gap array each, and finite positive grid scales."""
    n = len(paths)
    if n < 2 or len(gaps) != n:
        raise ValueError(
            f"need at least 2 trials and one gap array per trial, got {n}, {len(gaps)}"
        )
    if not (delta_ref > 0 and sigma_ref > 0 and np.isfinite(delta_ref) and np.isfinite(sigma_ref)):
        raise ValueError(
            f"delta_ref and sigma_ref must be finite and > 0, got {delta_ref}, {sigma_ref}"
        )
    return n


def _grid(alpha, K, h0, delta_ref, sigma_ref):
    """The grid of the module doc: deltas, biases b*, budgets C_q, sigmas, and alpha^K h_0."""
    floor0 = alpha**K * max(h0, 0.0)
    return (
        delta_ref * DELTA_FACTORS,
        sigma_ref * BIAS_FACTORS,
        floor0 * DEFICIT_FRACTIONS,
        sigma_ref * SIGMA_FACTORS,
        floor0,
    )


def _freedman_grid(h0, floor0, K, deltas, budgets, sigmas):
    """Freedman term over the grid (D, Q, S): lam = (alpha^K h_0 - C_q) / delta; lam <= 0 gives
    1."""
    d3, q3, s3 = np.meshgrid(deltas, budgets, sigmas, indexing="ij")
    if h0 <= 0:
        return np.ones(d3.shape)
    return np.asarray(bounds.freedman((floor0 - q3) / d3, s3 * np.sqrt(K) / d3))


def state_pass(samples, h_hat, biases, sigma2, level) -> np.ndarray:
    """The certificate's per-state test: one-sided ``level`` tests confirm mean >= h_hat - b* and
    variance <= sigma^2 at each state.

    Args:
      samples: (M, N) samples of h_{k+1} per state, m (N >= 5).
      h_hat: (M,) model prediction of each state, m.
      biases: candidate model-error bounds b* (B,), m.
      sigma2: candidate variance bounds sigma^2 (S,), m^2.
      level: one-sided confidence level of each test.

    Returns:
      (B, S, M) bool: True where both tests pass.
    """
    y = np.asarray(samples, dtype=float)
    n = y.shape[1]
    mean, sd = y.mean(axis=1), y.std(axis=1, ddof=1)
    mean_low = mean - stats.t.ppf(level, n - 1) * sd / np.sqrt(n)
    var_high = bonett_variance_interval(y, 2.0 * level - 1.0)[1]  # two-sided 2l-1: one-sided l
    ok_mean = mean_low[None, :] >= np.asarray(h_hat)[None, :] - np.asarray(biases)[:, None]
    ok_var = var_high[None, :] <= np.asarray(sigma2)[:, None]
    return ok_mean[:, None, :] & ok_var[None, :, :]


def certify(
    paths: list[np.ndarray],
    gaps: list[np.ndarray],
    h1_hat: float,
    audit: AuditData | None,
    *,
    alpha: float,
    K: int,
    delta_ref: float,
    sigma_ref: float,
    level: float = LEVEL,
    state_level: float = STATE_LEVEL,
    rules: tuple[str, ...] = RULES,
) -> Certificate:
    """The certified bound of the module doc from the stopped paths, their gaps and the audit.

    Args:
      paths: per trial, ``h_0 .. h_T`` of the stopped process (all start at the same ``h_0``).
      gaps: per trial, ``gap_k = h_hat_{k+1} - alpha h_k`` for its steps ``k = 0 .. T - 1``.
      h1_hat: the model's predicted mean of ``h_1`` at the common initial state.
      audit: the audited states (None or no draws: the state conditions cannot be certified).
      alpha: DTCBF rate in (0, 1].
      K: horizon, steps (>= 1).
      delta_ref, sigma_ref: the push distribution's analytic delta and sigma (> 0): the grid's
        scale, known before the data.
      level: joint confidence over the sample.
      state_level: one-sided level of each audited state's tests.
      rules: the deficit rules the grid holds (testbed.stats.deficits; default both). One rule
        alone is a certificate too, at its own Bonferroni shares.

    Returns:
      A `Certificate`.
    """
    level = check_level(level)
    state_level = check_level(state_level)
    n = check_inputs(paths, gaps, delta_ref, sigma_ref)
    h0 = float(np.asarray(paths[0], dtype=float)[0])
    beta = 1.0 - level
    deltas, biases, budgets, sigmas, floor0 = _grid(alpha, K, h0, delta_ref, sigma_ref)
    n_bs = biases.size * sigmas.size

    sums, exceed_count, trial_mass = trial_statements(
        paths, gaps, alpha, K, deltas, biases, budgets, SHARES["trial"] * beta, rules
    )  # (R, D, B, n), (R, D, B, Q), (R, D, B, Q)

    # Initial state: h_1 of every trial are i.i.d. draws from x_0 (a trial stopped at x_0 keeps
    # h_0).
    h1 = np.array([float(np.asarray(h, dtype=float)[1]) if len(h) > 1 else h0 for h in paths])
    if n >= 5:  # the variance interval needs 5 samples
        init_ok = state_pass(
            h1[None, :], [h1_hat], biases, sigmas**2, 1.0 - SHARES["initial"] * beta / n_bs
        )[:, :, 0]  # (B, S)
    else:
        init_ok = np.zeros((biases.size, sigmas.size), dtype=bool)

    # Audited states: per trial, any flagged state; bad trials paid with (K - 1) / (S state_level).
    reason = ""
    flagged = np.zeros((biases.size, sigmas.size), dtype=int)
    states = 0
    if K <= 1:
        state_mass = np.zeros((biases.size, sigmas.size))
    elif audit is None or audit.draws < 1:
        state_mass = np.ones((biases.size, sigmas.size))
        reason = "no audited states: the state conditions cannot be certified"
    else:
        trial = np.asarray(audit.trial, dtype=int)
        states = int(trial.size)
        if states and (trial.min() < 0 or trial.max() >= n):
            raise ValueError(
                f"audit.trial must index the {n} trials, got {trial.min()}..{trial.max()}"
            )
        if states:
            if audit.samples.shape[1] < 5:
                raise ValueError("the audit needs at least 5 pushes per state")
            ok = state_pass(audit.samples, audit.h_hat, biases, sigmas**2, state_level)
            bad_trial = np.zeros((biases.size, sigmas.size, n), dtype=bool)
            np.logical_or.at(bad_trial, (slice(None), slice(None), trial), ~ok)
        else:
            bad_trial = np.zeros((biases.size, sigmas.size, n), dtype=bool)
        if audit.missing is not None:
            bad_trial |= np.asarray(audit.missing, dtype=bool)[None, None, :]
        flagged = bad_trial.sum(axis=2)
        factor = (K - 1) / (min(audit.draws, K - 1) * state_level)
        state_mass = factor * upper(flagged, n, SHARES["states"] * beta / n_bs)

    freedman = _freedman_grid(h0, floor0, K, deltas, budgets, sigmas)  # (D, Q, S)
    # total[r, d, b, q, s]
    total = (
        freedman[None, :, None, :, :]
        + trial_mass[:, :, :, :, None]
        + state_mass[None, None, :, None, :]
    )
    total = np.where(init_ok[None, None, :, None, :], total, np.inf)
    r, i, j, q, k = np.unravel_index(int(np.argmin(total)), total.shape)
    best = float(min(1.0, total[r, i, j, q, k]))
    if not np.isfinite(total[r, i, j, q, k]):
        reason = reason or (
            "the initial state's test failed at every (b*, sigma) of the grid"
            if n >= 5
            else "fewer than 5 trials: the initial state cannot be tested"
        )
    elif best >= 1.0 and not reason:
        reason = "every point of the grid gives a bound >= 1"
    return Certificate(
        bound=best,
        level=level,
        freedman=float(freedman[i, q, k]),
        trial_mass=float(trial_mass[r, i, j, q]),
        state_mass=float(state_mass[j, k]),
        rule=rules[r],
        delta=float(deltas[i]),
        bias=float(biases[j]),
        deficit=float(budgets[q]),
        sigma=float(sigmas[k]),
        trials=n,
        states=states,
        flagged_trials=int(flagged[j, k]),
        exceeding_trials=int(exceed_count[r, i, j, q]),
        initial_ok=bool(init_ok[j, k]),
        reason=reason,
        deficit_median=float(np.median(sums[r, i, j])),
        gap_deficit_median=float(np.median(sums[r, i, 0])),
        threshold=float(floor0),
        profile=tuple(
            (float(b), int(flagged[m].min()), float(np.median(sums[r, i, m])))
            for m, b in enumerate(biases)
        ),
    )
