"""The timing-aware arm in the walking loop (controllers.timing.walking and
testbed.study.timed_record): one commit per step at the documented sampling instant, with what the
push observer saw, and a trial record whose h, h_hat, residual and filter gap are the commits'."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.timing.commit import TimingCommit
from testbed.study.scenario import obstacle_for
from testbed.study.trial import TrialConfig, make_walker, run_trial

STEPS = 6
TICK = 0.01  # s, the control period


def walk(phase: float, dmax: float = 0.2):
    config = TrialConfig(
        dmax=dmax, alpha=0.999, steps=STEPS, model="light", audit_states=0, timing_aware=True,
        timing_phase=phase,
    )  # fmt: skip
    walker = make_walker(config, np.random.SeedSequence([7, 1]))
    walker.run_until()
    return walker


@pytest.fixture(scope="module")
def push_ended():
    return walk(0.0)


@pytest.fixture(scope="module")
def fixed_phase():
    return walk(0.2)


def test_push_ended_commits_follow_each_push_end(push_ended):
    c, pushes = push_ended.controller, push_ended.pushes
    assert [ev.step for ev in c.commits] == list(range(len(c.commits)))
    assert len(c.commits) >= len(c.events) >= 3
    for ev in c.commits:
        push = pushes[ev.step]
        end = push.start + push.duration  # s after the step's start
        assert end - 1e-9 <= ev.sample.elapsed <= end + TICK + 0.002 + 1e-9  # first tick after
        assert not ev.sample.push_pending and ev.sample.push_accel is None


def test_fixed_phase_commits_see_the_push_as_pending_acting_or_over(fixed_phase):
    c, pushes = fixed_phase.controller, fixed_phase.pushes
    mass = c.robot.mass
    kinds = set()
    for ev in c.commits:
        s, push = ev.sample, pushes[ev.step]
        assert 0.2 - 1e-9 <= s.elapsed < 0.2 + TICK
        if s.push_pending:
            kinds.add("pending")
            assert push.start > s.elapsed - TICK
        elif s.push_accel is not None:
            kinds.add("acting")
            np.testing.assert_allclose(s.push_accel * mass, mass * push.dv / push.duration)
            assert abs(push.start + push.duration - s.elapsed - s.push_remaining) < 1e-9
        else:
            assert push.start + push.duration <= s.elapsed + 1e-9
    assert kinds  # the seed gives at least one pending or acting push


def test_the_swing_lands_where_and_about_when_the_commit_said():
    walker = walk(0.2, dmax=0.05)  # light pushes: no fall in these steps
    assert walker.plant.outcome is None
    c = walker.controller
    for ev, step in zip(c.commits, c.events):
        placed = step.landed_xy - step.stance_xy
        assert np.linalg.norm(placed - ev.choice.u) < 0.08  # m: the placement error, measured
        planned = ev.sample.elapsed + ev.choice.r
        assert step.planned_duration == pytest.approx(planned)
        assert abs(step.step_duration - planned) < 0.06  # s: touchdown by contact


def test_the_record_uses_the_commits():
    config = TrialConfig(
        dmax=0.2, alpha=0.999, steps=STEPS, model="light", audit_states=0, timing_aware=True,
        timing_phase=0.2,
    )  # fmt: skip
    seed = np.random.SeedSequence([7, 1])
    rec = run_trial(config, 0, seed)
    walker = make_walker(config, seed)
    walker.run_until()
    commits = walker.controller.commits[:STEPS]
    obstacle = obstacle_for("light")
    m = len(commits)
    h = np.asarray(rec["h"])
    assert h.shape == (m + 1,) and rec["h_hat"].shape == (m,)
    np.testing.assert_array_equal(h[1:], obstacle.signed_distance([c.sample.com for c in commits]))
    assert h[0] == rec["h_pre_impact"][0]
    commit = TimingCommit(obstacle, 0.999, walker.spec.walk.gait, 0.2, phase=0.2)
    np.testing.assert_allclose(rec["h_hat"][1:], [commit.h_hat(c) for c in commits[:-1]])
    np.testing.assert_array_equal(rec["residual"], h[1:] - rec["h_hat"])
    np.testing.assert_array_equal(rec["filter_gap"], rec["h_hat"] - 0.999 * h[:m])
    np.testing.assert_array_equal(rec["timed_r"], [c.choice.r for c in commits])
    err = rec["timed_u_placed"] - rec["timed_u_cmd"]
    np.testing.assert_array_equal(rec["timed_placement_error"], err)
    assert (rec["first_unsafe"] is None) == bool(np.all(h >= 0))


def test_an_arm_config_serialises_its_fields_only_when_set():
    assert "timing_aware" not in TrialConfig().to_dict()
    assert "timing_phase" not in TrialConfig(timing_aware=True).to_dict()
    d = TrialConfig(timing_aware=True, timing_phase=0.2).to_dict()
    assert d["timing_aware"] is True and d["timing_phase"] == 0.2


THROUGH = dict(
    timing_predicted=True,
    timing_cap=0.12,
    timing_swing="rescue",
    timing_redecide="through",
    timing_weight=1e6,
)  # experiments.timing_arms' aware_through


@pytest.mark.parametrize(
    "options, tol",
    [
        (dict(timing_phase=0.0), 1e-3),
        (dict(timing_phase=0.2), 1e-3),
        (dict(timing_predicted=True), 1e-12),
        (THROUGH, 1e-12),
    ],
    ids=["ended", "0.2", "predicted", "through"],
)
@pytest.mark.parametrize("model", ["light", "nominal"])
def test_without_pushes_the_first_prediction_is_the_walk_itself(options, tol, model):
    """dmax 0: the trial is the undisturbed walk that models step 0, so h_hat[0] is h at the first
    commit: up to the path's sampling (the COM recorded after each tick), and exactly with
    predicted-end samples (the first commit's p_hat) under every timing option (the swing clock
    and the cap change that walk: the start-up walk without them misses by 3 mm, nominal legs)."""
    config = TrialConfig(
        dmax=0.0, alpha=0.999, steps=3, model=model, audit_states=0, timing_aware=True, **options
    )  # fmt: skip
    rec = run_trial(config, 0, np.random.SeedSequence(2))
    assert rec["outcome"] == "safe" and abs(rec["residual"][0]) < tol
