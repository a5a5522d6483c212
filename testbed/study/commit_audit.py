"""The assumption audit of the timing-aware arm (``TrialConfig(timing_aware=True)``,
docs/timing-aware.md): the arm's own samples, the states at the commits, re-simulated under fresh
pushes.

The arm's record samples ``h`` at the commits (testbed.study.timed_record): ``h[k]`` is ``h`` at
commit ``k - 1``'s point and ``h_hat[k]`` that decision's model expectation of ``h[k + 1]``. State
``k`` (``k >= 1``, drawn as in every arm by testbed.study.trial_audit.draw_states) is saved at
commit ``k - 1`` (`testbed.sim.walk.Walker.snapshot_at_commit`: from the start of the tick that
makes the commit, which the restored walk makes again) and re-simulated to the next commit, commit
``k``, under ``N`` fresh pushes; each gives ``y = h(commit k's point)`` (NaN, with the outcome
"fall", "diverged" or "short", where the walk ended first). The entries have the fixed-timing
audit's format (``k``, ``h_k = h[k]``, ``h_hat = h_hat[k]``, ``samples``, ``outcomes``), so
testbed.stats.audit and testbed.stats.certify read them unchanged.

Fresh pushes follow their law given ``F_k``: this step's push, if it was still pending at the commit
(`controllers.timing.expectation.SampleState.push_pending`), is replaced by a fresh draw given that
it had not started by the commit (`testbed.sim.pushes.sample_push` with ``earliest`` the commit's
time into single support); a push acting or over at the commit is in ``F_k`` and stays as it was.
The next step's push is drawn by the walker from the audit's stream, as in the fixed-timing audit.

The policy re-decides after the commit (``--timing-redecide through|moving``), and the re-simulation
runs the policy: the Monte-Carlo mean estimates the policy's true ``E[y | F_k]``, whereas ``h_hat``
is the expectation of the commit's decision in the controller's model, so the audit's bias (mean
minus ``h_hat``) holds what the re-decisions change as well as the model's error.

With ``final`` (``TrialConfig(timing_filtration="final")``, docs/timing-aware.md, "The filtration
at the last decision") ``F_k`` is the information at the step's last decision instead: state ``k``
is saved at the tick of the last decision of commit ``k - 1``'s step
(`testbed.sim.walk.Walker.snapshot_at_last_decision`) and re-simulated from there to commit ``k``;
a push still pending at that decision is replaced by a fresh draw given that it had not started by
then, and ``h_hat`` is that decision's model expectation (the record's ``h_hat`` with that
filtration). The audit's bias is then the model's error after the last decision alone. With
``touchdown`` ``F_k`` is the information at the impact that ends commit ``k - 1``'s step: state
``k`` is saved at the start of that tick (`Walker.snapshot_at_touchdown`) and ``h_hat`` is the
model's expectation from the measured state there with the placed footstep
(`touchdown_event`), so the placement error is in ``F_k`` and out of the audit's bias.
"""

from __future__ import annotations

import numpy as np

from testbed.sim.pushes import sample_push


def snapshot_commits(walker, ks, filtration: str = "commit") -> dict:
    """Walk on to each ``k`` of ``ks`` in turn and save state ``k`` at commit ``k - 1`` (``final``:
    at the last decision of that commit's step; ``touchdown``: at its impact): ``{k: (snapshot,
    event)}``, ``event`` the commit's `controllers.timing.commit.CommitEvent`, carrying the last
    decision's sample and choice (``final``) or the impact's measured state and the placed
    footstep with no time left (``touchdown``). A state the walk did not reach (it fell first, or
    in that tick) has no snapshot."""
    take = {
        "commit": walker.snapshot_at_commit,
        "final": walker.snapshot_at_last_decision,
        "touchdown": walker.snapshot_at_touchdown,
    }[filtration]
    out = {}
    for k in sorted(ks):
        snap = take(k)
        if snap is None:
            continue
        c = walker.controller
        event = c.commits[k - 1]
        if filtration == "final":
            event = event._replace(sample=c.final_samples[k - 1], choice=c.finals[k - 1])
        elif filtration == "touchdown":
            event = touchdown_event(c, k - 1)
        out[k] = (snap, event)
    return out


def touchdown_event(controller, j: int):
    """Commit ``j`` with the measured state at its step's impact and the placed footstep, no
    single-support time left (the step's last decision otherwise): the decision as the robot
    executed it."""
    event = controller.commits[j]
    impact, sample = controller.events[event.step], controller.touchdown_samples[event.step]
    placed = np.asarray(impact.landed_xy - impact.stance_xy, dtype=float)
    choice = controller.finals[j]._replace(u=placed, r=0.0, placed=None, contact=None)
    return event._replace(sample=sample, choice=choice)


def resimulate_commit(walker, snap, event, k: int, n_pushes: int, rng, obstacle, draw=sample_push):
    """``y = h(next commit's point)`` under ``n_pushes`` fresh pushes from the saved state ``snap``.

    Args:
      walker: the trial's `testbed.sim.walk.Walker` (its state is overwritten).
      snap: `Walker.snapshot_at_commit` of the commit ``event`` (or `snapshot_at_last_decision`).
      event: the trial's `controllers.timing.commit.CommitEvent` there (commit ``k - 1``; its
        ``sample`` the one the snapshot's decision was made from).
      k: index of the saved state (``k`` commits made after the snapshot's tick).
      n_pushes: fresh pushes (one re-simulation each).
      rng: generator of the fresh pushes (drawn in sequence, so the audit is deterministic).
      obstacle: the disk of h.
      draw: ``draw(rng, push_config, earliest) -> Push``, the fresh push of a step whose push was
        pending at the commit (``earliest``: the commit's time into single support, s).

    Returns:
      (samples, outcomes): ``y`` per re-simulation (NaN where the walk ended before the next
      commit), and its outcome ("ok", "fall", "diverged" or "short").
    """
    samples, outcomes = [], []
    for _ in range(n_pushes):
        walker.restore(snap)
        walker.rng = rng
        if event.sample.push_pending:
            walker.replace_pending_push(draw(rng, walker.push_config, event.sample.elapsed))
        walker.run_until_commits(k + 1)
        commits = walker.controller.commits
        if len(commits) > k:
            samples.append(float(obstacle.signed_distance(commits[k].point)))
            outcomes.append("ok")
        else:
            samples.append(float("nan"))
            outcomes.append(walker.plant.outcome or "short")
    return samples, outcomes


def audited_state(walker, snap, event) -> dict:
    """The whole state the audited decision saw: the robot's generalized coordinates ``qpos`` and
    velocities ``qvel`` at the start of the saved tick (MuJoCo's order, world frame), and the
    decision's sample (`controllers.timing.expectation.SampleState`: ``com``, ``com_vel``,
    ``stance``, ``elapsed``). What testbed.stats.state_error's features are made of."""
    walker.restore(snap)
    data, sample = walker.plant.data, event.sample
    return {
        "qpos": data.qpos.tolist(),
        "qvel": data.qvel.tolist(),
        "sample": {
            "com": np.asarray(sample.com, dtype=float).tolist(),
            "com_vel": np.asarray(sample.com_vel, dtype=float).tolist(),
            "stance": np.asarray(sample.stance, dtype=float).tolist(),
            "elapsed": float(sample.elapsed),
        },
    }


def audit_commits(walker, snapshots: dict, pushes: int, rng, h, h_hat, obstacle) -> list[dict]:
    """The record's ``audit`` list from `snapshot_commits`'s states: ``k``, ``h_k = h[k]``,
    ``h_hat = h_hat[k]`` (the record's, testbed.study.timed_record; for the last commit of a walk
    that ended before the next one, `TimingCommit.h_hat` of it), the samples and their outcomes,
    and the saved state (``state``, `audited_state`)."""
    commit, out = walker.controller.timing_commit, []
    for k, (snap, event) in sorted(snapshots.items()):
        predicted = h_hat[k] if k < len(h_hat) else commit.h_hat(event)
        state = audited_state(walker, snap, event)
        samples, outcomes = resimulate_commit(walker, snap, event, k, pushes, rng, obstacle)
        out.append(
            {
                "k": k,
                "h_k": float(h[k]),
                "h_hat": float(predicted),
                "samples": samples,
                "outcomes": outcomes,
                "state": state,
            }
        )
    return out
