"""Aggregate full-body trials: failure rates, delta/sigma/bias estimates, Freedman bounds, reduced-order rates.

Input: the trial records of testbed.study.trial (as stored in ``trials.jsonl``). Output: one JSON-able dict (what
``results.json`` holds); curves over ``k = 0..K`` are kept under ``curves`` for the plots.

* Failure (first passage, as in the paper): trial i has failed by step k if ``h(x_k') < 0`` for some
  ``k' <= k``. Falls and divergences are their own outcomes: a trial that fell (before any unsafe step)
  is not counted as unsafe; ``failure_rate_falls_as_failures`` counts them as failures too.
* Estimates (testbed.stats.estimation.estimate_residual_stats over all recorded steps, trials as the
  independent units): bias, ``c = c_upper``, ``delta_upper`` (order statistics), ``sigma_upper`` (BCa
  bootstrap), each a one-sided bound at ``level``.
* ``bound_certified``: testbed.stats.certify, a bound that holds with confidence ``level`` (every assumption
  checked or paid for; docs/certified-bound.md). ``bound_plugin`` (a heuristic): Thm. 3 with the
  estimated upper bounds and the general condition ``E[h_{k+1}|F_k] >= alpha h_k - c`` with
  ``c = c_upper`` (the bias's upper bound).
  ``bound_analytic``: Thm. 3 with the push distribution's analytic delta and sigma (appendix triangle
  construction on the exact HLIP image of the push) and c = 0, i.e. what the bound says if the HLIP model
  were exact. ``verdicts``: each bound against the unsafe count (testbed.stats.verdict.judge).
* Reduced order: testbed.reduced.model.simulate (the exact HLIP with the closed-form DTCBF projection) under the
  very same pushes (their HLIP images, all K per trial, also those after a fall) and, for a tighter curve,
  under ``reduced_trials`` fresh draws of the same push distribution.
"""

from __future__ import annotations

import math

import numpy as np

from testbed.sim.pushes import PUSH_DURATION
from testbed.stats import LEVEL, bounds
from testbed.stats.binomial import clopper_pearson
from testbed.stats.certify import AuditData, certify
from testbed.stats.estimation import estimate_residual_stats

SCHEMA_VERSION = (
    2  # of results.json (2: verdicts and the certified bound; prose notes moved to docs/)
)
REDUCED_TRIALS = 5000  # fresh-push reduced-order trials
BOUND_KINDS = ("certified", "plugin", "analytic")  # the verdict's headline is the first


def stopped_paths(records: list[dict]) -> list[np.ndarray]:
    """Per trial, ``h_0 .. h_T`` of the stopped process: up to the first unsafe state, else every state
    reached (a fall ends the path at the last pre-impact state before it)."""
    out = []
    for r in records:
        h = np.asarray(r["h"], dtype=float)
        out.append(h[: r["first_unsafe"] + 1] if r["first_unsafe"] is not None else h)
    return out


def stopped_gaps(records: list[dict]) -> list[np.ndarray]:
    """Per trial, the model's margin ``gap_k = h_hat_{k+1} - alpha h_k`` of the steps of its stopped
    path (``filter_gap``; a step without one counts as no margin at all)."""
    out = []
    for r, path in zip(records, stopped_paths(records)):
        g = np.asarray(r["filter_gap"], dtype=float)[: len(path) - 1]
        out.append(np.where(np.isfinite(g), g, -np.inf))
    return out


def audit_data(records: list[dict], draws: int) -> AuditData | None:
    """The audited states of the stopped process (testbed.stats.certify.AuditData), or None without an audit.

    A re-simulated push that ended in a fall stops the process: its ``h(x_{k+1})`` is ``h(x_k)``. States
    at or after a trial's first unsafe step, or beyond its last state, are stopped too and count as good.
    A drawn state the trial visited but the audit did not re-simulate flags its trial (``missing``).
    ``draws``: states drawn per trial (the config's ``audit_states``). Records without ``audit_draws``
    (written before the certificate existed) give None: which states were drawn is not known.
    """
    if draws < 1 or not all("audit_draws" in r for r in records):
        return None
    trial, h_now, h_hat, samples = [], [], [], []
    missing = np.zeros(len(records), dtype=bool)
    for i, (r, path) in enumerate(zip(records, stopped_paths(records))):
        audited = {a["k"]: a for a in r.get("audit", [])}
        for k in r["audit_draws"]:
            if k >= len(path) - (
                r["first_unsafe"] is not None
            ):  # stopped before k, or unsafe at/before k
                continue
            a = audited.get(k)
            if a is None:
                missing[i] = True
                continue
            y = np.asarray(a["samples"], dtype=float)
            trial.append(i)
            h_now.append(float(a["h_k"]))
            h_hat.append(float(a["h_hat"]))
            samples.append(np.where(np.isfinite(y), y, float(a["h_k"])))
    if not samples:
        return AuditData(
            np.zeros(0, int), np.zeros(0), np.zeros(0), np.zeros((0, 5)), draws, missing
        )
    return AuditData(
        np.array(trial), np.array(h_now), np.array(h_hat), np.array(samples), int(draws), missing
    )


def _retimed_fraction(records: list[dict]) -> float:
    """Share of the full body's steps that timing adaptation shortened (nan if no record has steps)."""
    flags = [np.asarray(r["retimed"], dtype=bool) for r in records if "retimed" in r]
    flags = [f for f in flags if f.size]
    return float(np.mean(np.concatenate(flags))) if flags else math.nan


def residual_measured_duration(record: dict, dmax: float, config) -> np.ndarray:
    """``h_k+1 - h_hat_k+1`` with each step's HLIP map over its measured duration instead of ``T_SSP``.

    The recorded ``residual`` takes every step at the nominal ``config.t_ssp``; here step ``k`` (from
    ``x_k``, footstep ``u_k``) uses ``step_duration[k]``, the same push model (the position image over
    ``T_SSP``) and the same ``h_hat`` otherwise. Entry 0 (the start-up, not an HLIP step) and steps without
    a footstep are nan, and so is every entry of a record without the states, footsteps, durations and
    obstacle this needs. ``config``: the gait's `controllers.hlip.HlipConfig`.
    """
    from controllers import hlip
    from controllers.dtcbf import CircleObstacle
    from testbed.study.trial import SCENARIO, expected_h

    out = np.full(len(record["residual"]), np.nan)
    if not all(key in record for key in ("x", "u", "step_duration", "obstacle", "h")):
        return out
    x, u = np.asarray(record["x"], dtype=float), np.asarray(record["u"], dtype=float)
    dur = np.asarray(record["step_duration"], dtype=float)
    n = min(len(u), len(dur), len(x) - 1)
    if n < 2:
        return out
    x, u, dur = x[1:n], u[1:n], dur[1:n]
    e = hlip.lip_flow(config.lam, dur)  # (n - 1, 2, 2)
    p, c, v = x[:, hlip.P], x[:, hlip.C], x[:, hlip.V]
    c_next = (
        e[:, 0, 0, None] * (c + config.t_dsp * v - u) + e[:, 0, 1, None] * v
    )  # exact HLIP, per axis
    p_next = p - c + u + c_next
    obstacle = CircleObstacle(tuple(record["obstacle"]), SCENARIO.obstacle_radius)
    h_next = np.asarray(record["h"], dtype=float)[2 : n + 1]
    out[1:n] = h_next - expected_h(p_next, obstacle, dmax, config.lam, config.t_ssp)
    return out


def residual_by_timing(records: list[dict], dmax: float | None = None, config=None) -> dict:
    """Residual ``h - h_hat`` statistics on the steps timing adaptation shortened and on the others.

    ``residual[j]`` and ``retimed[j]`` describe the same step (from ``x_j`` to ``x_j+1``, ended by impact
    ``j``); steps without a finite residual are left out. Returns, for ``"retimed"`` and ``"fixed"``:
    ``n``, ``mean`` and ``sd`` (nan where there are fewer than 2 steps), and the ``"share"`` of re-timed
    steps. With ``dmax`` and ``config`` (the gait's HlipConfig), also ``"retimed_measured"`` and
    ``"fixed_measured"``: the same with the HLIP map over each step's measured duration
    (`residual_measured_duration`), over the steps that have both residuals.
    """
    measured = dmax is not None and config is not None
    res, flag, res_t = [], [], []
    for r in records:
        x, f = np.asarray(r["residual"], dtype=float), np.asarray(r.get("retimed", []), dtype=bool)
        m = min(x.size, f.size)
        res.append(x[:m])
        flag.append(f[:m])
        res_t.append(
            residual_measured_duration(r, dmax, config)[:m] if measured else np.full(m, np.nan)
        )
    res = np.concatenate(res) if res else np.zeros(0)
    flag = np.concatenate(flag) if flag else np.zeros(0, dtype=bool)
    res_t = np.concatenate(res_t) if res_t else np.zeros(0)
    keep = np.isfinite(res)
    res, flag, res_t = res[keep], flag[keep], res_t[keep]
    both = np.isfinite(res_t)

    def stats(x):
        return {
            "n": int(x.size),
            "mean": float(x.mean()) if x.size >= 2 else math.nan,
            "sd": float(x.std(ddof=1)) if x.size >= 2 else math.nan,
        }

    out = {"share": float(flag.mean()) if flag.size else math.nan}
    for name, sel in (("retimed", flag), ("fixed", ~flag)):
        out[name] = stats(res[sel])
        if measured:
            out[f"{name}_measured"] = stats(res_t[sel & both])
    return out


def push_gain_moments(lam: float, t_ssp: float, duration: float = PUSH_DURATION, n: int = 64):
    """``E[g]``, ``E[g^2]`` and ``max g`` of the position gain ``g(t0) = |d_p| / |dv|`` of a push.

    ``t0`` is uniform on ``[0, T - duration]``; Gauss-Legendre quadrature with ``n`` nodes (g is smooth).
    """
    from testbed.sim.pushes import PushConfig, position_gain_range

    x, w = np.polynomial.legendre.leggauss(n)
    t0 = 0.5 * (x + 1.0) * (t_ssp - duration)
    t1 = t0 + duration
    g = (np.cosh(lam * (t_ssp - t0)) - np.cosh(lam * (t_ssp - t1))) / (lam**2 * duration)
    _, g_max = position_gain_range(lam, PushConfig(1.0, duration, t_ssp))
    return float(w @ g / 2.0), float(w @ g**2 / 2.0), float(g_max)


def analytic_delta_sigma(
    dmax: float, lam: float, t_ssp: float, duration: float = PUSH_DURATION
) -> dict:
    """Appendix (triangle inequality) delta and sigma for the push's position image ``d_p = g(t0) dv``.

    ``dv`` uniform in the disk of radius dmax: ``E||dv|| = 2/3 dmax``, ``E||dv||^2 = dmax^2 / 2``; with
    ``t0`` independent, ``E||d_p|| = E[g] 2/3 dmax``, ``max||d_p|| = max g dmax``,
    ``E||d_p||^2 = E[g^2] dmax^2 / 2``, and ``bounds.triangle_delta_sigma`` gives (delta, sigma).
    """
    eg, eg2, gmax = push_gain_moments(lam, t_ssp, duration)
    mean_norm, max_norm, mean_sq = eg * 2.0 / 3.0 * dmax, gmax * dmax, eg2 * dmax**2 / 2.0
    delta, sigma = bounds.triangle_delta_sigma(mean_norm, max_norm, mean_sq)
    return {
        "delta": float(delta),
        "sigma": float(sigma),
        "mean_norm": mean_norm,
        "max_norm": max_norm,
        "mean_sq_norm": mean_sq,
        "gain_mean": eg,
        "gain_sq_mean": eg2,
        "gain_max": gmax,
    }


def sample_push_images(
    rng: np.random.Generator,
    dmax: float,
    shape: tuple,
    lam: float,
    t_ssp: float,
    duration: float = PUSH_DURATION,
) -> np.ndarray:
    """Vectorized draws of the push's HLIP image ``[d_p, d_v]`` (shape + (4,)), as testbed.sim.pushes."""
    radius = dmax * np.sqrt(rng.uniform(size=shape))
    angle = rng.uniform(0.0, 2.0 * np.pi, size=shape)
    t0 = rng.uniform(0.0, t_ssp - duration, size=shape)
    t1 = t0 + duration
    gp = (np.cosh(lam * (t_ssp - t0)) - np.cosh(lam * (t_ssp - t1))) / (lam**2 * duration)
    gv = (np.sinh(lam * (t_ssp - t0)) - np.sinh(lam * (t_ssp - t1))) / (lam * duration)
    dv = radius[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    return np.concatenate([gp[..., None] * dv, gv[..., None] * dv], axis=-1)


def verdicts(res: dict, records: list[dict], level: float) -> dict:
    """The verdict of each bound kind against the unsafe count (falls competing), the headline one
    (the certified bound), and the certified bound against unsafe-or-fell (testbed.stats.verdict.judge)."""
    from testbed.stats.verdict import judge

    secs = [r.get("trial_seconds", r["wall_seconds"]) for r in records]
    per_trial = float(np.mean(secs)) if secs else None
    out = {}
    for kind in BOUND_KINDS:
        b = res[f"bound_{kind}"]
        out[kind] = (
            judge(b, res["unsafe"], res["trials"], level, per_trial).to_dict()
            if np.isfinite(b)
            else None
        )
    worst = res["unsafe"] + res["falls"] + res["diverged"]
    b = res["bound_certified"]
    falls = judge(b, worst, res["trials"], level, per_trial).to_dict() if np.isfinite(b) else None
    head = out["certified"]
    return {
        "verdict": head["verdict"] if head else "not computed",
        "verdicts": out,
        "verdict_falls_as_failures": falls["verdict"] if falls else "not computed",
        "trials_to_test": head["trials_to_test"] if head else None,
        "seconds_per_trial": per_trial,
        "confidence": {
            "certified_bound": level,
            "verdict_test": level,
            "derivation": "docs/certified-bound.md",
        },
    }


def bound_curve(
    h0: float, K: int, delta: float, sigma: float, alpha: float, c: float = 0.0
) -> np.ndarray:
    """Thm. 3 bound at ``k = 0..K`` (1 where delta is infinite or undefined)."""
    out = np.zeros(K + 1)
    if not (np.isfinite(delta) and np.isfinite(sigma)) or h0 <= 0:
        out[1:] = 1.0
        return out
    if delta > 0 and K > 0:
        out[1:] = bounds.freedman_bound(h0, np.arange(1, K + 1), delta, sigma, alpha=alpha, c=c)
    return out


def reduced_scenario(steps: int):
    from testbed.reduced.model import ReducedScenario

    base = ReducedScenario()
    return ReducedScenario(duration=(steps + 0.5) * base.t_ssp)  # int(duration / T) = steps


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
    from testbed.reduced.model import simulate
    from testbed.stats.audit import summarize
    from testbed.stats.competing import cumulative_incidence

    K, alpha, dmax = config.steps, config.alpha, config.dmax
    ok = [r for r in records if "error" not in r]
    errors = [r for r in records if "error" in r]
    n = len(ok)
    if n == 0:
        raise ValueError(
            f"no finished trials ({len(errors)} errors: {errors[0]['error'] if errors else ''})"
        )
    scen = reduced_scenario(K)
    lam, t_ssp = scen.hlip.lam, scen.t_ssp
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
        b_est = bound_curve(h0, K, est.delta_upper, est.sigma_upper, alpha, c)
        b_point = bound_curve(h0, K, est.delta_hat, est.sigma_hat, alpha, max(0.0, -est.bias_hat))
        # Conservative variant: also the worst filter gap (measured state vs the filter's planned one).
        c_gap = c + max(0.0, -float(gaps.min())) if gaps.size else c
        b_gap = bound_curve(h0, K, est.delta_upper, est.sigma_upper, alpha, c_gap)
    else:
        out.update(
            {"bias_hat": math.nan, "delta_hat": math.nan, "sigma_hat": math.nan, "c": math.nan}
        )
        b_est = b_point = b_gap = np.ones(K + 1)
        b_est[0] = b_point[0] = b_gap[0] = 0.0
        c_gap = math.nan
    b_an = (
        bound_curve(h0, K, analytic["delta"], analytic["sigma"], alpha)
        if dmax > 0
        else np.zeros(K + 1)
    )
    cert = None
    if dmax > 0 and n >= 2:
        cert = certify(
            stopped_paths(ok),
            stopped_gaps(ok),
            float(ok[0]["h_hat"][0]),
            audit_data(ok, min(config.audit_states, K - 1)),
            alpha=alpha,
            K=K,
            delta_ref=analytic["delta"],
            sigma_ref=analytic["sigma"],
            level=level,
        )
    out.update(
        {
            "bound_certified": cert.bound if cert is not None else math.nan,
            "bound_plugin": float(b_est[K]),
            "bound_plugin_point": float(b_point[K]),
            "bound_analytic": float(b_an[K]),
            "certificate": cert.to_dict() if cert is not None else None,
            "delta_analytic": analytic["delta"],
            "sigma_analytic": analytic["sigma"],
            "analytic": analytic,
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
            "retimed_fraction": _retimed_fraction(ok),
            "residual_by_timing": residual_by_timing(ok, dmax, scen.hlip),
        }
    )
    out.update(verdicts(out, ok, level))
    cif = cumulative_incidence(ok, K, level)
    out["competing"] = {
        "unsafe_cif": float(cif.unsafe[K]),
        "unsafe_cif_ci": [float(cif.unsafe_low[K]), float(cif.unsafe_high[K])],
        "fall_cif": float(cif.fall[K]),
        "falls_as_failures": float(cif.falls_as_failures[K]),
        "censored_early": cif.n_censored_early,
        "verdict_rate": "unsafe_cif",
    }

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

    sigmas = {"analytic": analytic["sigma"]}
    if est is not None:
        sigmas["estimated"] = est.sigma_upper
    out["audit"] = summarize(
        ok, alpha, sigmas, c=out.get("c", 0.0) if est is not None else 0.0, level=level
    )
    out["wall_seconds_trials"] = float(sum(r["wall_seconds"] for r in ok))
    out["sim_seconds_trials"] = float(sum(r["sim_seconds"] for r in ok))
    return {"results": out, "curves": curves}
