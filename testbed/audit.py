"""Assumption audit: the true conditional mean and variance of h_{k+1} at saved states of the full body.

Thm. 3 needs, at every step, ``E[h_{k+1} | F_k] >= alpha h_k - c`` and ``Var(h_{k+1} | F_k) <= sigma^2``.
Pooled residuals only estimate averages over states (testbed.estimation); here a trial's full simulation
state ``x_k`` (``Walker.snapshot``: ``mj_getState`` of the physics plus the controller's memory) is saved
right after impact ``k - 1``, before the push of step ``k`` is drawn, and the step is re-simulated under
``N`` fresh pushes from the same distribution (``Walker.restore`` and a fresh push stream). The N values
of ``h(x_{k+1})`` estimate the conditional mean and variance at that very state; ``summarize`` checks
them state by state against the DTCBF condition and the sigma bounds (testbed.estimation.
audit_conditional: t intervals for the mean, Bonett intervals for the variance).

A re-simulated step that ends in a fall has no ``x_{k+1}``; it is recorded as NaN and counted apart.
"""

from __future__ import annotations

import numpy as np

from testbed.estimation import audit_conditional


def resimulate_step(walker, snap, k: int, n_pushes: int, rng: np.random.Generator, obstacle):
    """``h(x_{k+1})`` under ``n_pushes`` fresh pushes from the saved state ``snap`` of ``x_k``.

    Args:
      walker: the trial's `testbed.walk.Walker` (its state is overwritten).
      snap: ``walker.snapshot()`` taken right after impact ``k - 1`` (``len(events) == k``).
      k: step index of the saved state.
      n_pushes: fresh pushes (one re-simulation each).
      rng: generator of the fresh pushes (drawn in sequence, so the audit is deterministic).
      obstacle: the disk of h.

    Returns:
      (samples, outcomes): ``h(x_{k+1})`` per push (NaN where the robot fell), and the walk outcome per
      push ("ok", "fall", "diverged").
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


def summarize(records: list[dict], alpha: float, sigmas: dict[str, float], c: float = 0.0,
              level: float = 0.95) -> dict:
    """Audit summary over all audited states of all trials.

    Args:
      records: trial records (testbed.trial.run_trial) with their ``audit`` lists.
      alpha: DTCBF rate.
      sigmas: named sigma bounds to check, e.g. ``{"estimated": 0.02, "analytic": 0.015}``.
      c: the general condition's drift; the condition checked is also ``E[h_{k+1}|F_k] >= alpha h_k - c``.
      level: confidence level of the per-state intervals.

    Returns:
      JSON-able dict: number of states and of pushes, the re-simulated falls, and per check the fraction
      of states that violate it (point estimate, and "with confidence"), plus the largest bias and
      downward deviation seen.
    """
    rows = [a for r in records if "error" not in r for a in r.get("audit", [])]
    base = {"states": 0, "pushes_per_state": 0, "resimulated_falls": 0, "level": level}
    if not rows:
        return {**base, "note": "no audited states (dmax = 0, K < 2, or every audited trial ended early)"}
    samples = np.array([a["samples"] for a in rows], dtype=float)
    falls = int(np.sum(~np.isfinite(samples)))
    keep = np.all(np.isfinite(samples), axis=1)
    out = {**base, "states": int(keep.sum()), "states_with_falls": int((~keep).sum()),
           "pushes_per_state": int(samples.shape[1]), "resimulated_falls": falls}
    if keep.sum() == 0 or samples.shape[1] < 5:
        out["note"] = "too few complete audited states (need >= 5 pushes per state)"
        return out
    y = samples[keep]
    h_now = np.array([a["h_k"] for a in rows])[keep]
    pred = np.array([a["h_hat"] for a in rows])[keep]
    first = audit_conditional(y, h_now, alpha, pred, 1.0, level)  # mean checks (sigma unused)
    checks = {}
    for name, sigma in sigmas.items():
        if not (np.isfinite(sigma) and sigma > 0):
            continue
        res = audit_conditional(y, h_now, alpha, pred, sigma, level)
        checks[name] = {"sigma": float(sigma),
                        "frac_var_exceeded": res.frac_var_exceeded,
                        "frac_var_exceeded_point": res.frac_var_exceeded_point}
    mean = first.mean
    half = first.mean_high - first.mean
    out.update({
        "ks": [int(a["k"]) for a, ok in zip(rows, keep) if ok],
        "frac_mean_violated": first.frac_mean_violated,
        "frac_mean_violated_point": first.frac_mean_violated_point,
        "frac_mean_violated_with_c": float(np.mean(mean + half < alpha * h_now - c)),
        "frac_mean_violated_with_c_point": float(np.mean(mean < alpha * h_now - c)),
        "c": float(c),
        "bias_mean": float(np.mean(first.bias)),
        "bias_min": float(np.min(first.bias)),
        "bias_max": float(np.max(first.bias)),
        "std_mean": float(np.mean(np.sqrt(first.var))),
        "std_max": float(np.max(np.sqrt(first.var))),
        "max_down": first.max_down_overall,
        "sigma_checks": checks,
        "method": first.method,
    })
    return out
