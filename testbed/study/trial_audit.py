"""The assumption audit of one study trial: which states ``x_k`` are re-simulated, their snapshots
during the walk, and step k re-simulated from each under fresh pushes (testbed.stats.audit). The
timing-aware arm snapshots and re-simulates its commits instead (testbed.study.commit_audit)."""

from __future__ import annotations

import numpy as np

from testbed.stats.audit import resimulate_step

AUDIT_STATES = 5  # states per trial re-simulated under fresh pushes (the CLI's default too)
AUDIT_PUSHES = 16  # fresh pushes per audited state (the CLI's default too)


def draw_states(rng: np.random.Generator, n_states: int, steps: int) -> set[int]:
    """The audited steps: ``min(n_states, steps - 1)`` distinct k in 1..steps-1 (none when
    ``n_states`` is 0 or ``steps < 2``; ``rng`` is then not used)."""
    if n_states <= 0 or steps < 2:
        return set()
    n = min(n_states, steps - 1)
    return set(int(k) for k in rng.choice(np.arange(1, steps), size=n, replace=False))


def snapshot_states(walker, ks) -> dict:
    """Walk on to each ``k`` of ``ks`` in turn and snapshot ``x_k`` right after impact k - 1 (its
    push not yet drawn): the audit branches from there. A state the walk did not reach (a fall) has
    no snapshot."""
    snapshots = {}
    for k in sorted(ks):
        walker.run_until(k)
        if len(walker.controller.events) == k and walker.plant.outcome is None:
            snapshots[k] = walker.snapshot()
    return snapshots


def audit_snapshots(walker, snapshots: dict, pushes: int, rng, h, h_hat, obstacle) -> list[dict]:
    """Re-simulate step k from each saved ``x_k`` under ``pushes`` fresh pushes (the record's
    ``audit`` list: k, ``h(x_k)``, the model's ``h_hat_{k+1}``, the samples and their outcomes)."""
    out = []
    for k, snap in sorted(snapshots.items()):
        if k >= len(h_hat):  # not reached (cannot happen: snapshots are of reached states)
            continue
        samples, outcomes = resimulate_step(walker, snap, k, pushes, rng, obstacle)
        out.append(
            {
                "k": k,
                "h_k": float(h[k]),
                "h_hat": float(h_hat[k]),
                "samples": samples,
                "outcomes": outcomes,
            }
        )
    return out
