"""What the certificate (testbed.stats.certify) reads from trial records: the stopped paths of h,
the model's margin at each of their steps, and the audited states, with the conventions of the
stopped process (docs/certified-bound.md, sections 0 and 3)."""

from __future__ import annotations

import numpy as np

from testbed.stats.certify import AuditData


def stopped_paths(records: list[dict]) -> list[np.ndarray]:
    """Per trial, ``h_0 .. h_T`` of the stopped process: up to the first unsafe state, else every
    state reached (a fall ends the path at the last pre-impact state before it)."""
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
    """The audited states of the stopped process (testbed.stats.certify.AuditData), or None without
    an audit.

    A re-simulated push that ended in a fall stops the process: its ``h(x_{k+1})`` is ``h(x_k)``.
    States at or after a trial's first unsafe step, or beyond its last state, are stopped too and
    count as good. A drawn state the trial visited but the audit did not re-simulate flags its trial
    (``missing``). ``draws``: states drawn per trial (the config's ``audit_states``). Records
    without ``audit_draws`` (written before the certificate existed) give None: which states were
    drawn is not known.
    """
    if draws < 1 or not all("audit_draws" in r for r in records):
        return None
    trial, step, walked, h_now, h_hat, samples = [], [], [], [], [], []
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
            step.append(k)
            walked.append(bool(np.all(np.isfinite(y))))
            h_now.append(float(a["h_k"]))
            h_hat.append(float(a["h_hat"]))
            samples.append(np.where(np.isfinite(y), y, float(a["h_k"])))
    if not samples:
        return AuditData(
            np.zeros(0, int),
            np.zeros(0),
            np.zeros(0),
            np.zeros((0, 5)),
            draws,
            missing,
            np.zeros(0, int),
            np.zeros(0, bool),
        )
    return AuditData(
        np.array(trial),
        np.array(h_now),
        np.array(h_hat),
        np.array(samples),
        int(draws),
        missing,
        np.array(step),
        np.array(walked),
    )
