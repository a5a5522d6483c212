"""The timing-aware arm's assumption audit at its commits (testbed.study.commit_audit).

Ground truth: a saved state restored is the walk at the start of the commit's tick (its time, its
commits), and re-simulated under the trial's own pushes it gives the trial's own next sample; a push
pending at the commit is replaced by a fresh one that the plant applies only after the commit; the
record's entries are the arm's samples. One short walk of the light model at dmax 0.2 (seed 4,
checked once): its audited states are 4 (this step's push over at the commit) and 5 (pending).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from testbed.sim.pushes import Push, push_force, sample_push
from testbed.sim.walk import Walker, WalkSpec
from testbed.stats.audit import summarize
from testbed.study import scenario, trial
from testbed.study.certificate_inputs import audit_data
from testbed.study.commit_audit import resimulate_commit, snapshot_commits

CONFIG = trial.TrialConfig(
    dmax=0.2, steps=6, model="light", audit_states=2, audit_pushes=5, timing_aware=True,
    timing_predicted=True, timing_cap=0.23, timing_swing="rescue", timing_redecide="moving",
    timing_weight=1e6,
)  # fmt: skip
SEED = 4
STATES = {4, 5}  # what draw_states gives this seed
# m: restoring is exact to ~1e-8 m, not bitwise (tests/test_audit.py); measured here 1e-13 m. A
# sample a tick off would be millimetres off (the COM moves ~3 mm per tick).
TOL = 1e-8
OBSTACLE = scenario.obstacle_for(CONFIG.model)


@pytest.fixture(scope="module")
def walk():
    """The trial's walk with its audited states saved; after it the walker is free to branch."""
    seed = np.random.SeedSequence(SEED)
    walker = trial.make_walker(CONFIG, seed)
    snapshots = snapshot_commits(walker, STATES)
    walker.run_until()
    return seed, walker, snapshots, list(walker.controller.commits), list(walker.pushes)


def _stream_after(seed, walker, k: int) -> np.random.Generator:
    """The trial's push stream after its first ``k`` draws (the next one is step ``k``'s push)."""
    rng = np.random.default_rng(trial.child_seed(seed, 0))
    for _ in range(k):
        sample_push(rng, walker.push_config)
    return rng


def test_the_saved_states_are_the_commits(walk):
    _, walker, snapshots, commits, pushes = walk
    assert sorted(snapshots) == sorted(STATES)
    assert [c.step for c in commits] == list(range(len(commits)))  # one commit per step
    pending = {k: snapshots[k][1].sample.push_pending for k in STATES}
    assert pending == {4: False, 5: True}  # the two cases this seed was chosen for
    assert pushes[4].start > commits[4].sample.elapsed  # pending: it had not started
    for k, (snap, event) in snapshots.items():
        assert event is commits[k - 1]
        walker.restore(snap)
        # The start of the commit's tick: its time, k - 1 commits made, this step's push drawn.
        assert walker.plant.data.time == event.time
        assert len(walker.controller.commits) == k - 1 and len(walker.pushes) == k
        walker.run_until_commits(k)  # the tick makes the commit again
        again = walker.controller.commits[k - 1]
        assert again.time == event.time and again.sample.push_pending == event.sample.push_pending
        np.testing.assert_allclose(again.point, event.point, rtol=0, atol=TOL)


def test_resimulated_with_the_trials_pushes_is_the_trials_next_sample(walk):
    seed, walker, snapshots, commits, pushes = walk
    for k, (snap, event) in snapshots.items():
        # This step's pending push replaced by itself, the next one from the trial's own stream.
        def same(rng, config, earliest):
            assert earliest == event.sample.elapsed
            return pushes[k - 1]

        rng = _stream_after(seed, walker, k)
        samples, outcomes = resimulate_commit(walker, snap, event, k, 1, rng, OBSTACLE, same)
        h_next = float(OBSTACLE.signed_distance(commits[k].point))
        assert outcomes == ["ok"] and abs(samples[0] - h_next) < TOL
        assert walker.controller.commits[k].time == commits[k].time
        assert all(
            a.start == pytest.approx(b.start, abs=1e-12) for a, b in zip(walker.pushes, pushes)
        )
        # Fresh pushes: a spread of samples, from the same state.
        fresh, _ = resimulate_commit(walker, snap, event, k, 5, np.random.default_rng(k), OBSTACLE)
        assert np.all(np.isfinite(fresh)) and np.std(fresh) > 1e-3


def test_a_pending_push_is_redrawn_to_start_after_the_commit(walk):
    _, walker, snapshots, _, pushes = walk
    snap, event = snapshots[5]
    mass, dt, substep = (
        walker.controller.robot.mass,
        walker.plant.dt,
        walker.plant.model.opt.timestep,
    )
    rng = np.random.default_rng(0)
    for _ in range(5):
        drawn, forces = [], []
        walker.on_tick = lambda d, c: forces.append(
            (d.time, d.xfrc_applied[walker.plant.torso, :3].copy())
        )

        def draw(rng, config, earliest):
            drawn.append(sample_push(rng, config, earliest))
            return drawn[-1]

        resimulate_commit(walker, snap, event, 5, 1, rng, OBSTACLE, draw)
        walker.on_tick = None
        (push,) = drawn
        assert push.start >= event.sample.elapsed and push.start != pushes[4].start
        recorded = walker.pushes[4]  # the step's push in the walk's record
        assert recorded.start == pytest.approx(push.start, abs=1e-12)
        assert np.array_equal(recorded.dv, push.dv)
        # The plant applies it after the commit: the first pushed tick is the one of its start.
        t_step = event.time - event.sample.elapsed
        pushed = [(t, f) for t, f in forces if np.any(f)]
        t_first, force = pushed[0]
        start = t_step + push.start
        assert event.time <= start < t_first <= start + dt + substep + 1e-9
        np.testing.assert_array_equal(force, push_force(push, mass))


def test_the_records_audit_is_at_the_commits():
    """run_trial's entries: the drawn states, at the arm's samples (``h``, ``h_hat`` of its record,
    not the pre-impact ones), five fresh pushes each, deterministic, and read by the statistics."""
    record = trial.run_trial(CONFIG, 0, np.random.SeedSequence(SEED))
    audit = record["audit"]
    assert record["audit_draws"] == sorted(STATES) and [a["k"] for a in audit] == sorted(STATES)
    for a in audit:
        k = a["k"]
        assert a["h_k"] == record["h"][k] and a["h_hat"] == record["h_hat"][k]
        assert a["h_k"] != record["h_pre_impact"][k]  # what the fixed-timing audit would take
        assert len(a["samples"]) == 5 and a["outcomes"] == ["ok"] * 5
        assert np.all(np.isfinite(a["samples"])) and np.std(a["samples"]) > 1e-3
    again = trial.run_trial(CONFIG, 0, np.random.SeedSequence(SEED))["audit"]
    assert [a["samples"] for a in again] == [a["samples"] for a in audit]
    summary = summarize([record], CONFIG.alpha, {"s": 0.05})
    assert summary.states == 2 and summary.ks == sorted(STATES)
    data = audit_data([record], CONFIG.audit_states)
    assert len(data.h_now) == 2 and not np.any(data.missing)


def test_the_audited_state_is_the_one_the_decision_saw():
    """Each entry's ``state``: qpos and qvel put into a fresh MjData give the COM the decision
    measured (exactly: the same tick's state), and the sample's time into single support."""
    record = trial.run_trial(CONFIG, 0, np.random.SeedSequence(SEED))
    walker = trial.make_walker(CONFIG, np.random.SeedSequence(SEED))
    model = walker.plant.model
    data = mujoco.MjData(model)
    for a in record["audit"]:
        state = a["state"]
        assert len(state["qpos"]) == model.nq and len(state["qvel"]) == model.nv
        data.qpos[:], data.qvel[:] = state["qpos"], state["qvel"]
        mujoco.mj_forward(model, data)
        com = data.subtree_com[walker.controller.robot.root_body][:2]
        assert np.abs(com - state["sample"]["com"]).max() < 1e-12
        assert 0.0 <= state["sample"]["elapsed"] <= CONFIG.timing_cap + 1e-9


def test_the_plant_replaces_only_a_pending_push():
    """A scheduled push replaced before it starts acts in its place, whole; a started one cannot
    be replaced, nor can a replacement overlap the push before it (the walk's own pushes off)."""
    walker = Walker(scenario.physics_model("nominal"), WalkSpec(dmax=0.0), np.random.default_rng(0))
    plant, controller = walker.plant, walker.controller
    first, second = np.array([30.0, 0.0, 0.0]), np.array([0.0, -20.0, 0.0])
    now = plant.data.time
    plant.schedule_push(now + 0.02, 0.05, first)
    plant.schedule_push(now + 0.15, 0.05, second)
    with pytest.raises(ValueError, match="overlaps"):
        plant.replace_pending_push(now + 0.06, 0.05, second)  # the first ends at now + 0.07
    plant.replace_pending_push(now + 0.1, 0.05, 2.0 * second)
    assert plant.push_end == pytest.approx(now + 0.15)
    applied = []
    while plant.data.time < now + 0.12:
        assert plant.step(controller)
        applied.append(plant.data.xfrc_applied[plant.torso, :3].copy())
    with pytest.raises(ValueError, match="pending"):  # the replacement has started
        plant.replace_pending_push(now + 0.2, 0.05, second)
    while plant.data.time < now + 0.2:
        assert plant.step(controller)
        applied.append(plant.data.xfrc_applied[plant.torso, :3].copy())
    forces = {tuple(f) for f in applied}
    assert forces == {(0.0, 0.0, 0.0), tuple(first), tuple(2.0 * second)}
    np.testing.assert_allclose(
        plant.audit.push_impulse, 0.05 * (first + 2.0 * second), rtol=0, atol=1e-9
    )
    assert plant.audit.push_force_time == pytest.approx(0.1, abs=1e-9)


def test_a_replacement_waits_for_an_earlier_push_still_acting():
    """As the walk's own schedule does (`Walker._schedule_push`), a replacement drawn to start
    before the end of the push scheduled before it starts at that end instead of overlapping it
    (a step cut short by timing adaptation leaves its push acting into the next step)."""
    walker = Walker(scenario.physics_model("nominal"), WalkSpec(dmax=0.0), np.random.default_rng(0))
    plant = walker.plant
    now = plant.data.time
    plant.schedule_push(now + 0.02, 0.05, np.array([30.0, 0.0, 0.0]))  # ends at now + 0.07
    plant.schedule_push(now + 0.15, 0.05, np.array([0.0, -20.0, 0.0]))  # the pending one
    walker.pushes.append(None)  # its slot (the walk's own pushes are off)
    t_step = walker.controller.t_step
    walker.replace_pending_push(Push(now + 0.03 - t_step, 0.05, np.array([0.1, 0.0])))
    assert plant.push_end == pytest.approx(now + 0.12)
    assert walker.pushes[-1].start == pytest.approx(now + 0.07 - t_step)
    walker.replace_pending_push(Push(now + 0.2 - t_step, 0.05, np.array([0.1, 0.0])))
    assert plant.push_end == pytest.approx(now + 0.25)  # a later start is kept
