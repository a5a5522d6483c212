"""Assumption audit: branching a saved state reproduces the trial; the summary flags constructed
violations.

The estimator's coverage on synthetic residuals (known delta and sigma) is tested in
tests/test_estimation.py; here only what the testbed adds.
"""

import copy

import numpy as np
import pytest

from testbed.stats import audit
from testbed.study import scenario, trial


def _records(means, stds, h_k, n=40, seed=0):
    rng = np.random.default_rng(seed)
    rows = [
        {
            "k": i + 1,
            "h_k": h,
            "h_hat": m,
            "samples": (m + s * rng.standard_normal(n)).tolist(),
            "outcomes": ["ok"] * n,
        }
        for i, (m, s, h) in enumerate(zip(means, stds, h_k))
    ]
    return [
        {"trial": 0, "audit": rows[:3]},
        {"trial": 1, "audit": rows[3:]},
        {"trial": 2, "error": "x"},
    ]


def test_summary_flags_the_constructed_violations():
    # 6 states with h_k = 1, alpha = 0.9: two have E[h'] = 0.5 (violated), the rest 1.0; two have
    # std 0.3.
    means = [0.5, 0.5, 1.0, 1.0, 1.0, 1.0]
    stds = [0.01, 0.01, 0.01, 0.3, 0.3, 0.01]
    out = audit.summarize(
        _records(means, stds, [1.0] * 6), 0.9, {"tight": 0.05, "loose": 1.0}, c=0.0
    )
    assert out.states == 6 and out.pushes_per_state == 40 and out.resimulated_falls == 0
    assert out.frac_mean_violated == pytest.approx(2 / 6)
    assert out.sigma_checks["tight"].frac_var_exceeded == pytest.approx(2 / 6)
    assert out.sigma_checks["loose"].frac_var_exceeded_point == 0.0
    assert out.note is None and out.to_dict()["sigma_checks"]["loose"]["sigma"] == 1.0
    # A drift c = 0.45 excuses the violations (0.5 >= 0.9 - 0.45).
    out_c = audit.summarize(_records(means, stds, [1.0] * 6), 0.9, {"tight": 0.05}, c=0.45)
    assert out_c.frac_mean_violated_with_c_point == 0.0


def test_summary_counts_falls_and_handles_no_states():
    recs = _records([1.0, 1.0, 1.0, 1.0], [0.1] * 4, [1.0] * 4)
    recs[0]["audit"][0]["samples"][3] = float("nan")
    out = audit.summarize(recs, 0.9, {"s": 0.2})
    assert out.resimulated_falls == 1 and out.states == 3 and out.states_with_falls == 1
    empty = audit.summarize([{"trial": 0, "audit": []}], 0.9, {"s": 0.2})
    assert empty.states == 0 and empty.ks is None
    # Only what was computed is stored, in the order results.json has always had.
    assert list(empty.to_dict()) == [
        "states",
        "pushes_per_state",
        "resimulated_falls",
        "level",
        "note",
    ]


@pytest.mark.slow
def test_branch_from_a_snapshot_reproduces_the_trial():
    """Restoring x_k and replaying the same push stream gives the trial's own h(x_{k+1}) exactly."""
    cfg = trial.TrialConfig(dmax=0.1, steps=3, audit_states=0)
    walker = trial.make_walker(cfg, np.random.SeedSequence(11))
    obstacle = scenario.obstacle_for(cfg.model)
    walker.run_until(2)
    assert len(walker.controller.events) == 2
    snap, rng_state = walker.snapshot(), copy.deepcopy(walker.rng.bit_generator.state)
    walker.run_until(3)
    h_next = float(obstacle.signed_distance(walker.controller.events[2].x_pre[:2]))
    rng = np.random.default_rng()
    rng.bit_generator.state = rng_state
    samples, outcomes = audit.resimulate_step(walker, snap, 2, 1, rng, obstacle)
    # Restoring is exact to ~1e-8 m (not bitwise: see the report), far below the push effects (~1e-2
    # m).
    assert outcomes == ["ok"] and abs(samples[0] - h_next) < 1e-6
    # Fresh pushes give a spread of h(x_{k+1}).
    samples, _ = audit.resimulate_step(walker, snap, 2, 5, np.random.default_rng(5), obstacle)
    assert np.all(np.isfinite(samples)) and np.std(samples) > 0
