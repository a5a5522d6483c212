"""The trial record of the timing-aware arm (``TrialConfig(timing_aware=True)``,
docs/timing-aware.md): the DTCBF quantities at the sampling instants.

Indexing: ``h[0] = h(x_0)`` (the initial state, as in every arm) and ``h[k] = h(p)`` at the sampling
instant (the commit) of single-support step ``k - 1``, ``k = 1..m`` (with predicted-end sampling
``h(p_hat)``, `controllers.timing.commit.TimingCommit.point`) (``m`` commits within the
horizon K). ``h_hat[k]`` is the model's ``E[h[k+1] | F_k]``: for ``k >= 1``
`controllers.timing.commit.TimingCommit.h_hat` of commit ``k - 1``'s decision with the controller's
own model (with ``timing_filtration`` "final", ``F_k`` the information at the last decision of
commit ``k - 1``'s step: that decision's, ``timed_h_hat_final``; with "touchdown", at the impact
ending it: the expectation from the measured state there and the placed footstep,
``timed_h_hat_touchdown``); for ``k = 0`` (the start-up and
the first step's push, not a timed HLIP step) ``h`` along the undisturbed walk's COM path (the
trial's options, no push) at the first commit's time: the fixed phase (the step's start without
pushes), or for push-ended samples the time under each push start (Gauss-Legendre over the start
window); predicted-end samples take ``h`` at the undisturbed first commit's ``p_hat``. The push's
own effect on ``h`` there is left in the residual.
``residual = h[1:] - h_hat``, ``filter_gap = h_hat - alpha h[:m]``. The arm's outcome,
``first_unsafe`` and the run's statistics use these sample ``h``; the pre-impact ones are kept as
``h_pre_impact``, ``first_unsafe_pre_impact`` and ``outcome_pre_impact`` so that arms can be
compared on the same event.

Per commit ``j`` (step ``j``): ``timed_elapsed`` (s into single support), ``timed_r`` and
``timed_r_nom`` (s), ``timed_u_nom``, ``timed_u_cmd`` (the decision at the commit),
``timed_u_final`` (the step's last decision: the commit's, or its last re-decision with
predicted-end sampling), ``timed_u_placed`` (the foot that landed at impact ``j``, from the stance
foot; NaN if the walk ended first) and ``timed_placement_error = timed_u_placed - timed_u_final``
(m, global), ``timed_slack`` (m), ``timed_active``, ``timed_step_duration`` (s, NaN without the
impact); of the step's last decision (the commit's, or its last re-decision): ``timed_h_hat_final``
(``E[h[k+1] | F_t]`` at that tick for that decision, ``k = 1..m-1``), ``timed_residual_final``
(``h[k+1]`` minus it: the model's error after the last decision, what a re-decision cannot see),
``timed_shift_final`` (its row's innovation shift, m) and ``timed_slack_final`` (m); the commit's
``timed_h_hat_commit`` and ``timed_residual_commit`` (aligned with ``h_hat``, equal to it with the
commit's filtration). With the placement model (``timing_lag`` "predict" or "filter")
``timed_u_landing`` is where the last decision predicted the foot to land, and the ``h_hat`` of
every decision takes that landing.

The arm's assumption audit (testbed.study.commit_audit) re-simulates these samples: its entry of
state ``k`` has ``h_k = h[k]`` and ``h_hat = h_hat[k]``.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from controllers.timing.expectation import h_hat as h_hat_of
from testbed.study.commit_audit import touchdown_event
from testbed.study.trial_audit import AUDIT_PUSHES

START_NODES = 8  # Gauss-Legendre nodes over the first push's start


@functools.cache
def first_sample_path(walk):
    """The undisturbed timing-aware walk of ``walk`` (a `TrialConfig` with ``dmax`` 0 and two steps,
    every other option the trial's): (tick times (n,), COM xy (n, 2), step 0's start, the first
    commit's sample point (2,)), s/m."""
    # import cycle: testbed.study.trial imports this module
    from testbed.study.trial import make_walker  # noqa: PLC0415

    walker = make_walker(walk, np.random.SeedSequence(0))
    walker.run_until(2)
    ev = walker.controller.events
    if len(ev) < 2:
        raise RuntimeError("the undisturbed timing-aware walk did not reach its second impact")
    result = walker.result()
    start = ev[0].time - ev[0].step_duration
    return result.com_times, result.com_path[:, :2], start, walker.controller.commits[0].point


def first_h_hat(config, obstacle, commit) -> float:
    """``h_hat[0]``: ``h`` on the undisturbed path at the first commit for each push start."""
    walk = dataclasses.replace(config, dmax=0.0, steps=2, audit_states=0, audit_pushes=AUDIT_PUSHES)
    times, path, t0, point = first_sample_path(walk)
    if commit.predicted:  # y_1 = h(p_hat) of the first commit
        return float(obstacle.signed_distance(np.asarray(point)[None, :])[0])
    window = commit.model.push
    x, w = np.polynomial.legendre.leggauss(START_NODES)
    start = 0.5 * (x + 1.0) * window.last_start
    t = t0 + start + window.duration + commit.model.next_sample.offset
    if commit.phase > 0 or not commit.expects_push:  # a fixed time: the phase, or step 0's start
        t = np.full_like(t, t0 + commit.phase)
    p = np.column_stack([np.interp(t, times, path[:, 0]), np.interp(t, times, path[:, 1])])
    return float(obstacle.signed_distance(p) @ (w / 2.0))


def timed_fields(walker, config, obstacle, h_pre: np.ndarray, outcome_pre: str, ended: str) -> dict:
    """The arm's record fields (module doc); they replace ``h``, ``h_hat``, ``residual``,
    ``filter_gap``, ``outcome`` and ``first_unsafe`` of the pre-impact record.

    Args:
      walker: the finished walk.
      config: the trial's `TrialConfig`.
      obstacle: the (shifted) disk.
      h_pre: pre-impact ``h`` (n + 1,), m.
      outcome_pre: the outcome by the pre-impact ``h``.
      ended: the outcome when no ``h`` is negative ("fall", "diverged", "short" or "safe").
    """
    controller = walker.controller
    commit, ev = controller.timing_commit, controller.events
    commits = controller.commits[: config.steps]
    m = len(commits)
    h = np.empty(m + 1)
    h[0] = h_pre[0]
    if m:
        h[1:] = obstacle.signed_distance(np.array([c.point for c in commits]))
    h_hat_commit = np.array(
        ([first_h_hat(config, obstacle, commit)] if m else [])
        + [commit.h_hat(c) for c in commits[:-1]]
    )
    unsafe_at = np.flatnonzero(h < 0)
    first_unsafe = int(unsafe_at[0]) if unsafe_at.size else None
    pre_at = np.flatnonzero(h_pre < 0)
    placed = np.full((m, 2), np.nan)
    duration = np.full(m, np.nan)
    for j, c in enumerate(commits):
        if c.step < len(ev):
            placed[j] = ev[c.step].landed_xy - ev[c.step].stance_xy
            duration[j] = ev[c.step].step_duration
    finals = controller.finals[:m]
    h_hat_final = np.array(
        [
            h_hat_of(sample, f.landing, f.lands, obstacle, commit.model)
            for sample, f in zip(controller.final_samples[: m - 1], finals)
        ]
    )
    h_hat_touchdown = np.array(
        [commit.h_hat(touchdown_event(controller, j)) for j in range(len(h_hat_final))]
    )
    # F_k: the commit's information, the step's last decision's or its impact's
    h_hat = {
        "commit": h_hat_commit,
        "final": np.concatenate([h_hat_commit[:1], h_hat_final]),
        "touchdown": np.concatenate([h_hat_commit[:1], h_hat_touchdown]),
    }[config.timing_filtration]
    u_cmd = np.array([c.choice.u for c in commits]).reshape(-1, 2)
    u_final = np.array([f.u for f in controller.finals[:m]]).reshape(-1, 2)
    out = {
        "outcome": "unsafe" if first_unsafe is not None else ended,
        "first_unsafe": first_unsafe,
        "h": h,
        "h_hat": h_hat,
        "residual": h[1:] - h_hat,
        "filter_gap": h_hat - config.alpha * h[:m],
        "h_pre_impact": h_pre,
        "first_unsafe_pre_impact": int(pre_at[0]) if pre_at.size else None,
        "outcome_pre_impact": outcome_pre,
        "timed_elapsed": np.array([c.sample.elapsed for c in commits]),
        "timed_r": np.array([c.choice.r for c in commits]),
        "timed_r_nom": np.array([c.r_nom for c in commits]),
        "timed_u_nom": np.array([c.u_nom for c in commits]).reshape(-1, 2),
        "timed_u_cmd": u_cmd,
        "timed_u_placed": placed,
        "timed_u_final": u_final,
        "timed_placement_error": placed - u_final,
        "timed_slack": np.array([c.choice.slack for c in commits]),
        "timed_h_hat_commit": h_hat_commit,
        "timed_residual_commit": h[1:] - h_hat_commit,
        "timed_h_hat_final": h_hat_final,
        "timed_h_hat_touchdown": h_hat_touchdown,
        "timed_residual_final": h[2 : 2 + len(h_hat_final)] - h_hat_final,
        "timed_shift_final": np.array(controller.final_shifts[:m]),
        "timed_slack_final": np.array([f.slack for f in finals]),
        "timed_active": np.array([c.choice.active for c in commits], dtype=bool),
        "timed_step_duration": duration,
    }
    if commit.lag != "off":  # the last decision's predicted landing (controllers.timing.placement)
        out["timed_u_landing"] = np.array([f.landing for f in finals]).reshape(-1, 2)
    if commit.lag == "touchdown":  # the last decision's predicted time to the touchdown
        out["timed_contact"] = np.array([f.lands for f in finals])
    return out
