"""The timing-aware arm's filtration at the step's last decision (``timing_filtration="final"``):
the saved states, the audit from them and the record's ``h_hat``.

Ground truth: a state saved at the last decision, restored, makes that decision again in its first
tick and no other decision of the step follows, whatever pushes come (the claim the filtration rests
on); re-simulated under the trial's own pushes it gives the trial's own next sample; the record's
``h_hat`` is the last decision's model expectation, and the audit compares with it. One short walk
of the light model at dmax 0.2 (seed 3, checked once): at state 1's last decision this step's push
is acting, at state 3's it is still pending.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from experiments.timing_filtration import as_final
from testbed.sim.pushes import sample_push
from testbed.study import scenario, trial
from testbed.study.commit_audit import resimulate_commit, snapshot_commits

CONFIG = trial.TrialConfig(
    dmax=0.2, steps=6, model="light", audit_states=2, audit_pushes=5, timing_aware=True,
    timing_predicted=True, timing_cap=0.12, timing_swing="rescue", timing_redecide="through",
    timing_weight=1e6, timing_filtration="final",
)  # fmt: skip
SEED = 3
STATES = {1, 3}  # what draw_states gives this seed
TOL = 1e-8  # m: restoring is exact to ~1e-8 m (tests/test_commit_audit.py)
OBSTACLE = scenario.obstacle_for(CONFIG.model)


@pytest.fixture(scope="module")
def walk():
    seed = np.random.SeedSequence(SEED)
    walker = trial.make_walker(CONFIG, seed)
    snapshots = snapshot_commits(walker, STATES, "final")
    walker.run_until()
    c = walker.controller
    return seed, walker, snapshots, list(c.commits), list(c.finals), list(walker.pushes)


def _stream_after(seed, walker, k: int) -> np.random.Generator:
    rng = np.random.default_rng(trial.child_seed(seed, 0))
    for _ in range(k):
        sample_push(rng, walker.push_config)
    return rng


def test_the_saved_states_are_the_last_decisions(walk):
    _, walker, snapshots, commits, finals, _ = walk
    assert sorted(snapshots) == sorted(STATES)
    push = {k: (e.sample.push_pending, e.sample.push_accel is not None) for k, (_, e) in
            snapshots.items()}  # fmt: skip
    assert push == {1: (False, True), 3: (True, False)}  # the two cases this seed was chosen for
    for k, (snap, event) in snapshots.items():
        assert event.choice is finals[k - 1] and event.step == commits[k - 1].step
        assert event.sample.elapsed > commits[k - 1].sample.elapsed  # re-decided after the commit
        walker.restore(snap)
        count = walker.controller.decisions
        t_step = walker.controller.t_step
        assert walker.plant.data.time - t_step == pytest.approx(event.sample.elapsed, abs=1e-9)
        walker._tick()  # the tick makes the same decision again
        assert walker.controller.decisions == count + 1
        again = walker.controller.finals[k - 1]
        np.testing.assert_allclose(again.u, event.choice.u, rtol=0, atol=TOL)
        assert again.r == pytest.approx(event.choice.r, abs=1e-9)


@pytest.mark.parametrize("stream", ["trial", "fresh"])
def test_no_decision_follows_whatever_the_pushes(walk, stream):
    """Re-simulated to the next commit, the step's last decision stays the saved one: one decision
    (the re-made one) before the next commit's."""
    seed, walker, snapshots, commits, _, pushes = walk
    for k, (snap, event) in snapshots.items():
        count = []
        walker.on_tick = lambda d, c: count.append(c.decisions)
        rng = _stream_after(seed, walker, k) if stream == "trial" else np.random.default_rng(k)
        same = (lambda r, cfg, earliest: pushes[k - 1]) if stream == "trial" else sample_push
        resimulate_commit(walker, snap, event, k, 1, rng, OBSTACLE, same)
        walker.on_tick = None
        c = walker.controller
        assert len(c.commits) == k + 1
        # decisions: +1 at the saved tick, then constant until the next commit's tick
        assert count[0] == count[-2] and count[-1] == count[0] + 1
        np.testing.assert_allclose(c.finals[k - 1].u, event.choice.u, rtol=0, atol=TOL)


def test_resimulated_with_the_trials_pushes_is_the_trials_next_sample(walk):
    seed, walker, snapshots, commits, _, pushes = walk
    for k, (snap, event) in snapshots.items():

        def same(rng, config, earliest):
            assert earliest == event.sample.elapsed  # pending at the last decision, not the commit
            return pushes[k - 1]

        rng = _stream_after(seed, walker, k)
        samples, outcomes = resimulate_commit(walker, snap, event, k, 1, rng, OBSTACLE, same)
        h_next = float(OBSTACLE.signed_distance(commits[k].point))
        assert outcomes == ["ok"] and abs(samples[0] - h_next) < TOL
        fresh, _ = resimulate_commit(walker, snap, event, k, 5, np.random.default_rng(k), OBSTACLE)
        assert np.all(np.isfinite(fresh)) and np.std(fresh) > 1e-3


def test_the_record_conditions_on_the_last_decision():
    record = trial.run_trial(CONFIG, 0, np.random.SeedSequence(SEED))
    h, h_hat = np.asarray(record["h"]), np.asarray(record["h_hat"])
    final = np.asarray(record["timed_h_hat_final"])
    commit = np.asarray(record["timed_h_hat_commit"])
    assert h_hat[0] == commit[0] and np.array_equal(h_hat[1:], final)
    np.testing.assert_allclose(record["residual"], h[1:] - h_hat, rtol=0, atol=1e-15)
    np.testing.assert_allclose(record["filter_gap"], h_hat - CONFIG.alpha * h[:-1], atol=1e-15)
    assert np.max(np.abs(final - commit[1:])) > 1e-3  # the re-decisions changed the expectation
    for a in record["audit"]:
        assert a["h_k"] == h[a["k"]] and a["h_hat"] == h_hat[a["k"]]
    # The commit's filtration: the same walk, h_hat the commit's, the same final expectations.
    base = trial.run_trial(
        dataclasses.replace(CONFIG, timing_filtration="commit"), 0, np.random.SeedSequence(SEED)
    )
    assert np.array_equal(base["h"], h) and np.array_equal(base["h_hat"], commit)
    assert np.array_equal(base["timed_h_hat_final"], final)
    assert np.array_equal(base["timed_h_hat_commit"], commit)
    # experiments.timing_filtration re-expresses the commit's record: exactly the final one.
    again = as_final(base, CONFIG.alpha)
    for key in ("h_hat", "residual", "filter_gap"):
        assert np.array_equal(again[key], record[key]), key
    assert again["audit"] == [] and again["audit_draws"] == []


TOUCHDOWN = dataclasses.replace(CONFIG, timing_filtration="touchdown")


@pytest.fixture(scope="module")
def touchdown_walk():
    seed = np.random.SeedSequence(SEED)
    walker = trial.make_walker(TOUCHDOWN, seed)
    snapshots = snapshot_commits(walker, STATES, "touchdown")
    walker.run_until()
    c = walker.controller
    return seed, walker, snapshots, list(c.commits), list(c.events), list(walker.pushes)


def test_the_touchdown_states_are_the_impacts(touchdown_walk):
    """Restored, the saved tick records the same impact again; the event holds the measured state
    there and the placed footstep, no time left."""
    _, walker, snapshots, commits, events, _ = touchdown_walk
    assert sorted(snapshots) == sorted(STATES)
    for k, (snap, event) in snapshots.items():
        impact = events[commits[k - 1].step]
        np.testing.assert_array_equal(event.choice.u, impact.landed_xy - impact.stance_xy)
        assert event.choice.r == 0.0 and event.sample.elapsed == impact.step_duration
        np.testing.assert_array_equal(event.sample.com, impact.x_pre[0:2])
        walker.restore(snap)
        n = len(walker.controller.events)
        walker._tick()
        assert len(walker.controller.events) == n + 1 == commits[k - 1].step + 1
        again = walker.controller.events[-1]
        np.testing.assert_allclose(again.x_pre, impact.x_pre, rtol=0, atol=TOL)
        np.testing.assert_allclose(again.landed_xy, impact.landed_xy, rtol=0, atol=TOL)


def test_from_the_touchdown_the_trials_pushes_give_its_next_sample(touchdown_walk):
    seed, walker, snapshots, commits, _, pushes = touchdown_walk
    for k, (snap, event) in snapshots.items():
        rng = _stream_after(seed, walker, k)
        samples, outcomes = resimulate_commit(
            walker, snap, event, k, 1, rng, OBSTACLE, lambda r, cfg, e: pushes[k - 1]
        )
        h_next = float(OBSTACLE.signed_distance(commits[k].point))
        assert outcomes == ["ok"] and abs(samples[0] - h_next) < TOL


def test_the_record_conditions_on_the_touchdown():
    record = trial.run_trial(TOUCHDOWN, 0, np.random.SeedSequence(SEED))
    base = trial.run_trial(CONFIG, 0, np.random.SeedSequence(SEED))  # F_k at the last decision
    h, h_hat = np.asarray(record["h"]), np.asarray(record["h_hat"])
    td = np.asarray(record["timed_h_hat_touchdown"])
    assert np.array_equal(h, base["h"])  # the same walk
    assert h_hat[0] == base["h_hat"][0] and np.array_equal(h_hat[1:], td)
    assert np.array_equal(td, base["timed_h_hat_touchdown"])
    np.testing.assert_allclose(record["filter_gap"], h_hat - CONFIG.alpha * h[:-1], atol=1e-15)
    # The placed footstep differs from the last decision's: the expectations differ.
    assert np.max(np.abs(td - np.asarray(base["timed_h_hat_final"]))) > 1e-3
    for a in record["audit"]:
        assert a["h_hat"] == h_hat[a["k"]]
