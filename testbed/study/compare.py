"""Aggregate full-body trials: failure rates, delta/sigma/bias estimates, Freedman bounds,
reduced-order rates.

Input: the trial records of testbed.study.trial (as stored in ``trials.jsonl``). Output: one
JSON-able dict (what ``results.json`` holds); curves over ``k = 0..K`` are kept under ``curves`` for
the plots.

* Failure (first passage, as in the paper): trial i has failed by step k if ``h(x_k') < 0`` for some
  ``k' <= k``. Falls and divergences are their own outcomes: a trial that fell (before any unsafe
  step) is not counted as unsafe; ``failure_rate_falls_as_failures`` counts them as failures too.
* Estimates (testbed.stats.estimation.estimate_residual_stats over all recorded steps, trials as the
  independent units): bias, ``c = c_upper``, ``delta_upper`` (order statistics), ``sigma_upper``
  (BCa bootstrap), each a one-sided bound at ``level``.
* ``bound_certified``: testbed.stats.certify, a bound that holds with confidence ``level`` (every
  assumption checked or paid for; docs/certified-bound.md). ``bound_plugin`` (a heuristic): Thm. 3
  with the estimated upper bounds and the general condition ``E[h_{k+1}|F_k] >= alpha h_k - c`` with
  ``c = c_upper`` (the bias's upper bound). ``bound_analytic``: Thm. 3 with the push distribution's
  analytic delta and sigma (appendix triangle construction on the exact HLIP image of the push) and
  c = 0, i.e. what the bound says if the HLIP model were exact. ``verdicts``: each bound against the
  unsafe count (testbed.stats.verdict.judge).
* Reduced order: testbed.reduced.model.simulate (the exact HLIP with the closed-form DTCBF
  projection) under the very same pushes (their HLIP images, all K per trial, also those after a
  fall) and, for a tighter curve, under ``reduced_trials`` fresh draws of the same push
  distribution.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from testbed.reduced.model import simulate
from testbed.sim.pushes import analytic_delta_sigma, sample_push_images
from testbed.stats import LEVEL, bounds
from testbed.stats.audit import summarize
from testbed.stats.binomial import clopper_pearson
from testbed.stats.certify import certify
from testbed.stats.competing import cumulative_incidence
from testbed.stats.deficits import RULES
from testbed.stats.estimation import estimate_residual_stats
from testbed.stats.floors import any_audit_floor, certified_floor
from testbed.stats.verdict import BOUND_KINDS, judge_kinds
from testbed.study.certificate_inputs import audit_data, stopped_gaps, stopped_paths
from testbed.study.retiming import residual_by_timing, retimed_fraction
from testbed.study.scenario import SCENARIO

SCHEMA_VERSION = (
    2  # of results.json (2: verdicts and the certified bound; prose notes moved to docs/)
)
REDUCED_TRIALS = 5000  # fresh-push reduced-order trials


def verdicts(res: dict, records: list[dict], level: float) -> dict:
    """The verdict of each bound kind against the unsafe count (falls competing), the headline one
    (the certified bound), and the certified bound against unsafe-or-fell
    (testbed.stats.verdict.judge)."""
    secs = [r.get("trial_seconds", r["wall_seconds"]) for r in records]
    per_trial = float(np.mean(secs)) if secs else None
    worst = res["unsafe"] + res["falls"] + res["diverged"]
    judged = judge_kinds(
        {kind: res[f"bound_{kind}"] for kind in BOUND_KINDS},
        res["unsafe"],
        worst,
        res["trials"],
        level,
        per_trial,
    )
    out = {kind: v[0].to_dict() if v else None for kind, v in judged.items()}
    head, falls = out["certified"], judged["certified"]
    return {
        "verdict": head["verdict"] if head else "not computed",
        "verdicts": out,
        "verdict_falls_as_failures": falls[1].verdict if falls else "not computed",
        "trials_to_test": head["trials_to_test"] if head else None,
        "seconds_per_trial": per_trial,
        "confidence": {
            "certified_bound": level,
            "verdict_test": level,
            "derivation": "docs/certified-bound.md",
        },
    }


def reduced_scenario(steps: int):
    """The study's scenario (testbed.study.scenario.SCENARIO) with a horizon of ``steps`` steps."""
    # int(duration / T) = steps
    return dataclasses.replace(SCENARIO, duration=(steps + 0.5) * SCENARIO.hlip.t_ssp)


def aggregate(
    records: list[dict],
    config,
    seed: int,
    level: float = LEVEL,
    reduced_trials: int = REDUCED_TRIALS,
) -> dict:
    """Everything ``results.json`` holds (see the module doc).

    Args:
      records: trial records ``{"trial": i, ...}`` (errors are counted apart).
      config: the run's `testbed.study.trial.TrialConfig`.
      seed: the run's seed (also seeds the fresh-push reduced-order Monte-Carlo).
      level: confidence level.
      reduced_trials: fresh-push reduced-order trials (0: skip).
    """
    K, alpha, dmax = config.steps, config.alpha, config.dmax
    ok = [r for r in records if "error" not in r]
    errors = [r for r in records if "error" in r]
    n = len(ok)
    if n == 0:
        raise ValueError(
            f"no finished trials ({len(errors)} errors: {errors[0]['error'] if errors else ''})"
        )
    scen = reduced_scenario(K)
    lam, t_ssp = scen.hlip.lam, scen.hlip.t_ssp
    outcomes = [r["outcome"] for r in ok]
    count = {o: outcomes.count(o) for o in ("safe", "unsafe", "fall", "diverged", "short")}
    first = np.array([r["first_unsafe"] if r["first_unsafe"] is not None else K + 1 for r in ok])
    failures_k = np.array([(first <= k).sum() for k in range(K + 1)])
    ended = np.array(
        [r["steps_completed"] + 1 if r["outcome"] in ("fall", "diverged") else K + 1 for r in ok]
    )
    falls_k = np.array(
        [((ended <= k) & (first > k)).sum() for k in range(K + 1)]
    )  # fell, not unsafe
    lo, hi = clopper_pearson(failures_k, n, level)
    worst = count["unsafe"] + count["fall"] + count["diverged"]
    worst_lo, worst_hi = clopper_pearson(worst, n, level)
    h0 = float(np.mean([r["h0"] for r in ok]))

    # Residuals of every recorded step, trials as units.
    res = [np.asarray(r["residual"], dtype=float) for r in ok]
    groups = np.concatenate([np.full(len(x), i) for i, x in enumerate(res)])
    resid = np.concatenate(res) if res else np.zeros(0)
    finite = np.isfinite(resid)
    resid, groups = resid[finite], groups[finite]
    est = None
    if resid.size >= 2 and np.unique(groups).size >= 2:
        est = estimate_residual_stats(resid, level=level, groups=groups, seed=seed)
    analytic = analytic_delta_sigma(dmax, lam, t_ssp)

    gaps = np.concatenate([np.asarray(r["filter_gap"], dtype=float) for r in ok])
    gaps = gaps[np.isfinite(gaps)]
    out = {
        "schema_version": SCHEMA_VERSION,
        "dmax": dmax,
        "alpha": alpha,
        "K": K,
        "trials": n,
        "seed": seed,
        "model": config.model,
        "hold_cop": config.hold_cop,  # False: the ankle strategy (centre of pressure released)
        "swing_replan": config.swing_replan,
        "swing_reach": config.swing_reach,  # m/s^2 (0: no reach limit)
        "errors": len(errors),
        "safe": count["safe"],
        "unsafe": count["unsafe"],
        "falls": count["fall"],
        "diverged": count["diverged"],
        "short": count["short"],
        "falls_total": sum(1 for r in ok if r["walk_outcome"] == "fall"),
        "failure_rate": float(failures_k[K] / n),
        "failure_ci": [float(lo[K]), float(hi[K])],
        "failure_rate_falls_as_failures": worst / n,
        "failure_ci_falls_as_failures": [float(worst_lo), float(worst_hi)],
        "level": level,
        "h0": h0,
        "steps_recorded": int(resid.size),
    }
    if est is not None:
        c = est.c_upper
        out.update(
            {
                "bias_hat": est.bias_hat,
                "bias_lower": est.bias_lower,
                "c": c,
                "delta_hat": est.delta_hat,
                "delta_upper": est.delta_upper,
                "delta_mass": est.delta_mass,
                "delta_scope": est.delta_scope,
                "sigma_hat": est.sigma_hat,
                "sigma_upper": est.sigma_upper,
                "sigma_upper_chi2": est.sigma_upper_chi2,
            }
        )
        b_est = bounds.freedman_curve(h0, K, est.delta_upper, est.sigma_upper, alpha, c)
        b_point = bounds.freedman_curve(
            h0, K, est.delta_hat, est.sigma_hat, alpha, max(0.0, -est.bias_hat)
        )
        # Conservative variant: also the worst filter gap (measured state vs the filter's planned
        # one).
        c_gap = c + max(0.0, -float(gaps.min())) if gaps.size else c
        b_gap = bounds.freedman_curve(h0, K, est.delta_upper, est.sigma_upper, alpha, c_gap)
    else:
        out.update(
            {"bias_hat": math.nan, "delta_hat": math.nan, "sigma_hat": math.nan, "c": math.nan}
        )
        b_est = b_point = b_gap = np.ones(K + 1)
        b_est[0] = b_point[0] = b_gap[0] = 0.0
        c_gap = math.nan
    b_an = (
        bounds.freedman_curve(h0, K, analytic.delta, analytic.sigma, alpha)
        if dmax > 0
        else np.zeros(K + 1)
    )
    cert = None
    if dmax > 0 and n >= 2:
        paths, margins = stopped_paths(ok), stopped_gaps(ok)
        refs = dict(
            alpha=alpha, K=K, delta_ref=analytic.delta, sigma_ref=analytic.sigma, level=level
        )
        states = min(config.audit_states, K - 1)
        inputs = (paths, margins, float(ok[0]["h_hat"][0]), audit_data(ok, states))
        cert = certify(*inputs, **refs)
        floors = {
            "floor": certified_floor(n, states, K, level),
            "any_audit": any_audit_floor(paths, margins, **refs),
            "rules": "+".join(RULES),  # the deficit rules `cert` took the best of
            # the floor rule alone, as every certificate made before session 20 was
            "floor_rule_bound": certify(*inputs, **refs, rules=("floor",)).bound,
        }
    out.update(
        {
            "bound_certified": cert.bound if cert is not None else math.nan,
            "bound_plugin": float(b_est[K]),
            "bound_plugin_point": float(b_point[K]),
            "bound_analytic": float(b_an[K]),
            "certificate": {**cert.to_dict(), **floors} if cert is not None else None,
            "delta_analytic": analytic.delta,
            "sigma_analytic": analytic.sigma,
            "analytic": analytic.to_dict(),
            "filter_gap": {
                "mean": float(gaps.mean()) if gaps.size else math.nan,
                "min": float(gaps.min()) if gaps.size else math.nan,
                "frac_negative": float(np.mean(gaps < 0)) if gaps.size else math.nan,
                "c_with_gap": c_gap,
                "bound_with_gap": float(b_gap[K]),
            },
            "filter_active_fraction": float(
                np.mean(np.concatenate([r["filter_active"][1:] for r in ok]))
            )
            if any(len(r["filter_active"]) > 1 for r in ok)
            else 0.0,
            "filter_slack_max": float(
                max((max(r["filter_slack"], default=0.0) for r in ok), default=0.0)
            ),
            "retimed_fraction": retimed_fraction(ok),
            "residual_by_timing": residual_by_timing(ok, dmax, scen.hlip).to_dict(),
        }
    )
    out.update(verdicts(out, ok, level))
    cif = cumulative_incidence(ok, K, level)
    out["competing"] = {**cif.summary(), "verdict_rate": "unsafe_cif"}

    # Reduced order under the very same pushes, and under fresh ones.
    same = np.array([np.asarray(r["push_image"], dtype=float).reshape(-1, 4)[:K] for r in ok])
    if same.shape[1:] != (K, 4):
        same = np.zeros((n, K, 4))
    red = simulate(scen, alpha, dmax, n, disturbances=same, n_paths=n)
    out["reduced_failure_rate"] = float(red.failure_rate()[K])
    out["reduced_unsafe"] = int(red.failures[K])
    curves = {
        "k": np.arange(K + 1),
        "full_failure": failures_k / n,
        "full_low": lo,
        "full_high": hi,
        "falls": falls_k / n,
        "reduced_same": red.failure_rate(),
        "unsafe_cif": cif.unsafe,
        "fall_cif": cif.fall,
        "bound_plugin": b_est,
        "bound_plugin_point": b_point,
        "bound_analytic": b_an,
        "reduced_h": red.h,
        "reduced_paths": red.paths,
    }
    if reduced_trials > 0:
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**31,)))
        fresh = sample_push_images(rng, dmax, (reduced_trials, K), lam, t_ssp)
        big = simulate(scen, alpha, dmax, reduced_trials, disturbances=fresh, n_paths=0)
        flo, fhi = big.ci(level)
        out["reduced_fresh_trials"] = reduced_trials
        out["reduced_fresh_failure_rate"] = float(big.failure_rate()[K])
        out["reduced_fresh_ci"] = [float(flo[K]), float(fhi[K])]
        out["reduced_fresh_min_h"] = float(big.h_min.min())
        curves["reduced_fresh"] = big.failure_rate()
    out["reduced_min_h"] = float(red.h_min.min())
    hmins = [float(np.min(r["h"])) for r in ok]
    out["full_min_h"] = float(min(hmins))
    out["full_final_h_mean"] = (
        float(np.mean([r["h"][-1] for r in ok if r["outcome"] == "safe"]))
        if count["safe"]
        else math.nan
    )

    sigmas = {"analytic": analytic.sigma}
    if est is not None:
        sigmas["estimated"] = est.sigma_upper
    out["audit"] = summarize(
        ok, alpha, sigmas, c=out.get("c", 0.0) if est is not None else 0.0, level=level
    ).to_dict()
    out["wall_seconds_trials"] = float(sum(r["wall_seconds"] for r in ok))
    out["sim_seconds_trials"] = float(sum(r["sim_seconds"] for r in ok))
    return {"results": out, "curves": curves}
