"""One replication of the coverage study (experiments.coverage): trials and audit of a known-truth
process, and its certified, plug-in and analytic bounds with the certificate's parts."""

from __future__ import annotations

import math

import numpy as np

from testbed.reduced.processes import HlipProcess
from testbed.stats import LEVEL
from testbed.stats.binomial import clopper_pearson
from testbed.stats.bounds import freedman_curve
from testbed.stats.certify import (
    STATE_LEVEL,
    certify,
    state_pass,  # the certificate's own per-state test
)
from testbed.stats.deficits import credit_terms, deficit_sums
from testbed.stats.estimation import estimate_residual_stats


def certify_run(proc: HlipProcess, traj, audit, pred: np.ndarray, level: float = LEVEL):
    """`testbed.stats.certify.certify` on one run's stopped paths, model margins ``gap_k`` and
    audit."""
    return certify(
        traj.stopped_paths(),
        proc.gaps(traj, pred),
        float(pred[0, 0]),
        audit,
        alpha=proc.spec.alpha,
        K=proc.K,
        delta_ref=proc.delta_ref,
        sigma_ref=proc.sigma_ref,
        level=level,
    )


def plugin_bound(proc: HlipProcess, traj, pred: np.ndarray, level: float = LEVEL, seed: int = 0):
    """testbed.study.compare.aggregate's estimated bound: residual estimates (trials as units) in
    Thm. 3."""
    res, groups = proc.residuals(traj, pred)
    est = estimate_residual_stats(res, level=level, groups=groups, seed=seed)
    bound = freedman_curve(
        proc.h0, proc.K, est.delta_upper, est.sigma_upper, proc.spec.alpha, est.c_upper
    )
    return float(bound[proc.K]), est


def analytic_bound(proc: HlipProcess) -> float:
    return float(
        freedman_curve(proc.h0, proc.K, proc.delta_ref, proc.sigma_ref, proc.spec.alpha)[proc.K]
    )


def _parts(cert) -> dict:
    return {
        "certified": cert.bound,
        "freedman": cert.freedman,
        "trial_mass": cert.trial_mass,
        "state_mass": cert.state_mass,
        "cert_delta": cert.delta,
        "cert_bias": cert.bias,
        "cert_sigma": cert.sigma,
        "cert_deficit": cert.deficit,
        "cert_credit": float(cert.rule == "credit"),  # 1 where the credit rule was chosen
        "flagged_trials": cert.flagged_trials,
        "reason": cert.reason,
    }


def deficit_diagnostics(proc: HlipProcess, traj, pred: np.ndarray, b: float, delta: float) -> dict:
    """How the certificate's deficit budget is spent at its chosen b* and delta: the median over
    trials of the discounted deficit sum under each rule (testbed.stats.deficits: the floor rule's
    ``max(0, b* - gap_k)``, and the credit rule's, where steps with margin to spare pay for later
    deficits), against ``alpha^K h_0``, and the share of steps whose model margin ``gap_k`` is
    below b* (NaN where the certificate has no b*)."""
    if not np.isfinite(b):
        return {
            "deficit_median": math.nan,
            "credit_deficit_median": math.nan,
            "floor": math.nan,
            "share_gap_below_b": math.nan,
        }
    alpha, K = proc.spec.alpha, proc.K
    gaps = proc.gaps(traj, pred)
    floor_sums = deficit_sums(gaps, alpha, K, np.array([b]))[0]
    credit_sums = credit_terms(traj.stopped_paths(), gaps, alpha, K, [delta], [b])[0][0, 0]
    allg = np.concatenate(gaps) if gaps else np.zeros(0)
    return {
        "deficit_median": float(np.median(floor_sums)),
        "credit_deficit_median": float(np.median(credit_sums)),
        "floor": float(alpha**K * proc.h0),
        "share_gap_below_b": float(np.mean(allg < b)) if allg.size else math.nan,
    }


def replicate(
    proc: HlipProcess,
    seed_seq: np.random.SeedSequence,
    trials: int,
    draws: int,
    pushes: int,
    level: float = LEVEL,
) -> dict:
    """One replication: trials, audit, the three bounds (and the certificate's parts)."""
    s_trials, s_states, s_pushes, s_boot = seed_seq.spawn(4)
    traj = proc.run(trials, np.random.default_rng(s_trials))
    pred = proc.predictions(traj)
    audit = proc.audit(
        traj, draws, pushes, np.random.default_rng(s_states), np.random.default_rng(s_pushes), pred
    )
    cert = certify_run(proc, traj, audit, pred, level)
    plug, est = plugin_bound(proc, traj, pred, level, seed=int(s_boot.generate_state(1)[0]))
    parts = _parts(cert)
    return {
        "unsafe": int(traj.unsafe.sum()),
        "trials": trials,
        "audited_states": int(audit.trial.size),
        **parts,
        **deficit_diagnostics(
            proc,
            traj,
            pred,
            parts["cert_bias"] if "deficit" in cert.to_dict() else math.nan,
            cert.delta,
        ),
        "plugin": plug,
        "plugin_c": est.c_upper,
        "plugin_delta": est.delta_upper,
        "plugin_sigma": est.sigma_upper,
        "analytic": analytic_bound(proc),
    }


def premise_check(
    proc: HlipProcess,
    seed_seq: np.random.SeedSequence,
    sigma: float,
    b: float,
    states: int = 8,
    pushes: int = 50_000,
    audits: int = 4000,
    *,
    audit_pushes: int,
    state_level: float = STATE_LEVEL,
) -> dict:
    """The certificate's state premises at a few visited states, measured with many fresh pushes.

    ``states`` states ``x_k`` (trial i, k = 8 (i + 1)) are re-simulated under ``pushes`` pushes
    each: the largest conditional standard deviation of ``h_{k+1}`` and the most negative model
    error ``E[h_{k+1}|x_k] - h_hat`` among them, against the certificate's (median) chosen ``sigma``
    and ``b*``. At the state with the largest sd, ``audits`` independent audits of ``audit_pushes``
    pushes give the rate at which the certificate's per-state test flags it at (b*, sigma): >=
    ``state_level`` is what the certificate assumes of a state whose premise fails.
    """
    s_run, s_push, s_audit = seed_seq.spawn(3)
    traj = proc.run(states, np.random.default_rng(s_run))
    ks = np.minimum(8 * (np.arange(states) + 1), proc.K - 1)
    x = traj.states[ks, :, np.arange(states)].T  # (6, states)
    rng = np.random.default_rng(s_push)
    y = proc.h(
        proc.step(np.repeat(x, pushes, axis=1), proc.sample(rng, (states * pushes,)))
    ).reshape(states, pushes)
    sd = y.std(axis=1, ddof=1)
    err = y.mean(axis=1) - proc.h_hat(x)
    worst = int(np.argmax(sd))
    flag = math.nan
    if np.isfinite(sigma) and np.isfinite(b):
        xa = np.repeat(x[:, [worst]], audits * audit_pushes, axis=1)
        ya = proc.h(
            proc.step(xa, proc.sample(np.random.default_rng(s_audit), (audits * audit_pushes,)))
        )
        ya = ya.reshape(audits, audit_pushes)
        ok = state_pass(
            ya,
            np.full(audits, proc.h_hat(x[:, [worst]])[0]),
            np.array([b]),
            np.array([sigma**2]),
            state_level,
        )[0, 0]
        flag = float(1.0 - ok.mean())
    return {
        "true_sd_max": float(sd.max()),
        "model_error_min": float(err.min()),
        "sigma_chosen": float(sigma),
        "b_chosen": float(b),
        "variance_premise_fails": bool(sd.max() > sigma),
        "flag_rate_worst_state": flag,
    }


def true_probability(
    proc: HlipProcess, n: int, seed_seq: np.random.SeedSequence, level: float = LEVEL
):
    """(failures, n, low, high): P(unsafe by K) from ``n`` fresh trials, Clopper-Pearson
    ``level``."""
    f = proc.failure_count(n, np.random.default_rng(seed_seq))
    lo, hi = clopper_pearson(f, n, level)
    return f, n, float(lo), float(hi)
