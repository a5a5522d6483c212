"""Re-deciding through the step (`TimingCommit(through=True)`): the innovation of a push that was
pending at the commit against integration of the hybrid LIP ODE, the re-decision's row, and the
options."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.timing.commit import TimingCommit
from controllers.timing.expectation import SampleState, expected_next_state, measured_sample
from testbed.run import main
from testbed.runner.cli import cli_main
from testbed.sim.pushes import PUSH_DURATION
from testbed.study.run_options import parse_args, resume_command
from testbed.study.trial import TrialConfig, make_walker
from tests.test_timing_capped import CAP, FOOT, GAIT, OBSTACLE, ode

COMMIT = TimingCommit(OBSTACLE, 0.999, GAIT, 0.2, predicted=True, cap=CAP, through=True)
PENDING = SampleState(np.array([0.23, -0.04]), np.array([0.55, 0.21]), FOOT, CAP, True)
ACCEL = np.array([2.6, -3.4])  # m/s^2 (dv 0.13, -0.17 m/s over the 50 ms push)


def h_bar(commit, state: SampleState, u, r: float, point) -> float:
    """``E[h_bar(p_next) | state]`` for ``(u, r)``, ``h_bar`` the row's halfspace at ``point``."""
    ex = expected_next_state(state, [r], commit.model)
    e = OBSTACLE.normal(np.asarray(point))
    return float(e @ (ex.const[0, 0:2] + ex.gain[0, 0:2] @ u - OBSTACLE.rho) - OBSTACLE.radius)


@pytest.mark.parametrize("r", [0.1, 0.16])
@pytest.mark.parametrize("delay", [0.0, 0.02, 0.045])  # push start after the commit, s
@pytest.mark.parametrize("later", [0.01, 0.03, 0.07])  # re-decision after the push start, s
def test_the_innovation_is_the_change_of_the_commits_expectation(r, delay, later):
    """Commit at the cap with this step's push pending; the push starts ``delay`` s later. At a
    tick ``later`` s after its start (push in progress or over, the state by the hybrid ODE), the
    expectation of the commit's ``h_bar`` for the commit's decision is the commit's plus
    `TimingCommit.innovation` (so ``m_t`` is a martingale difference: the pushes' ``dv`` have mean
    zero)."""
    u_nom = np.array([0.28, 0.22])
    ev = COMMIT.commit(
        2, 1.0, PENDING.com, PENDING.com_vel, FOOT, CAP, u_nom, r, 0.0, "l", "pending"
    )
    t0, t = delay, delay + later
    if t >= ev.choice.r:
        pytest.skip("the re-decision tick is after the commit's touchdown")
    p, v = ode(PENDING.com, PENDING.com_vel, [(t, FOOT)], [(ACCEL, (t0, t0 + PUSH_DURATION))])
    remaining = max(t0 + PUSH_DURATION - t, 0.0)
    push = (ACCEL, remaining) if remaining > 0 else None
    now = measured_sample(p, v, FOOT, CAP + t, push)
    before = h_bar(COMMIT, PENDING, ev.choice.u, ev.choice.r, ev.point)
    after = h_bar(COMMIT, now, ev.choice.u, ev.choice.r - t, ev.point)
    m = COMMIT.innovation(ev, 1.0 + t0, ACCEL)
    assert after == pytest.approx(before + m, abs=1e-9)
    assert abs(m) > 1e-3  # the push moves the sample: the check has something to see


@pytest.mark.parametrize("alpha", [0.5, 0.8, 0.9])  # binding (time, footstep), infeasible
def test_the_commits_decision_meets_the_shifted_row_in_the_model(alpha):
    """At a re-decision tick after the push, `redecide_through` for the commit's continued
    decision as the nominal returns it, with the commit's slack (the row plus the innovation)."""
    commit = TimingCommit(OBSTACLE, alpha, GAIT, 0.2, predicted=True, cap=CAP, through=True)
    u_nom, r_nom = np.array([0.3, 0.2]), 0.16  # towards the disk: the row binds
    ev = commit.commit(2, 1.0, PENDING.com, PENDING.com_vel, FOOT, CAP, u_nom, r_nom, 0.0, "l",
                       "pending")  # fmt: skip
    assert ev.choice.active and (ev.choice.slack > 0) == (alpha == 0.9)
    t0, t = 0.01, 0.09
    p, v = ode(PENDING.com, PENDING.com_vel, [(t, FOOT)], [(ACCEL, (t0, t0 + PUSH_DURATION))])
    m = commit.innovation(ev, 1.0 + t0, ACCEL)
    rest = ev.choice.r - t
    choice = commit.redecide_through(
        ev, p, v, FOOT, CAP + t, ev.choice.u, rest, 0.0, "l", None, m, current=rest
    )
    np.testing.assert_allclose(choice.u, ev.choice.u, atol=1e-9)
    assert choice.r == pytest.approx(rest, abs=1e-12)
    assert choice.slack == pytest.approx(ev.choice.slack, abs=1e-9)
    # The shift is the innovation, and it matters: without it the row is m lower or higher.
    unshifted = commit.redecide_through(
        ev, p, v, FOOT, CAP + t, ev.choice.u, rest, 0.0, "l", None, 0.0, current=rest
    ).row
    assert float(choice.row.b - unshifted.b) == pytest.approx(m, abs=1e-12) and abs(m) > 1e-3


def test_the_innovation_refuses_a_push_before_the_commit():
    ev = COMMIT.commit(2, 1.0, PENDING.com, PENDING.com_vel, FOOT, CAP, np.zeros(2), 0.1, 0.0, "l",
                       "pending")  # fmt: skip
    with pytest.raises(ValueError, match="before the commit"):
        COMMIT.innovation(ev, 0.9, ACCEL)


@pytest.mark.parametrize("name", ["through", "preview"])
def test_the_options_go_with_predicted_sampling(name):
    with pytest.raises(ValueError, match=f"{name} goes with predicted"):
        TimingCommit(OBSTACLE, 0.999, GAIT, 0.2, **{name: True})
    with pytest.raises(ValueError, match="needs through"):
        TimingCommit(OBSTACLE, 0.999, GAIT, 0.2, predicted=True).redecide_through(
            None, PENDING.com, PENDING.com_vel, FOOT, CAP, np.zeros(2), 0.1, 0.0, "l"
        )


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--timing-redecide", "through"], "--timing-redecide through goes with"),
        (
            ["--timing-aware", "--timing-predicted", "--timing-redecide", "x"],
            "commit, through, moving, innovation or compensate",
        ),
        (["--timing-preview"], "--timing-preview goes with --timing-predicted"),
        (["--timing-aware", "--timing-weight", "-1"], "timing-weight must be in"),
        (["--timing-weight", "1"], "--timing-weight goes with --timing-aware"),
    ],
)
def test_the_cli_checks_the_options(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        cli_main(main, argv + ["--no-video"])
    err = capsys.readouterr().err.strip()
    assert exc.value.code == 2 and len(err.splitlines()) == 1 and message in err


def test_the_resume_hint_keeps_the_options():
    config = TrialConfig(
        dmax=0.2, timing_aware=True, timing_predicted=True, timing_cap=CAP,
        timing_redecide="through", timing_preview=True, timing_weight=1e6,
    )  # fmt: skip
    hint = resume_command(config, 0, "runs/x", 10)
    args = parse_args(hint.split()[3:])
    assert (args.timing_redecide, args.timing_preview, args.timing_weight) == ("through", True, 1e6)
    assert "timing_weight" not in TrialConfig(dmax=0.2).to_dict()


MOVING = TimingCommit(
    OBSTACLE, 0.999, GAIT, 0.2, predicted=True, cap=CAP, through=True, moving=True
)


@pytest.mark.parametrize("delay", [0.0, 0.03])
def test_the_moving_reference_is_a_martingale_in_the_model(delay):
    """The predicted-end point from a tick after the pending push has ended (the state by the
    hybrid ODE) is the commit's plus a term linear in the push's ``dv``: pushes ``a`` and ``-a``
    average to the commit's point (the push's ``dv`` is symmetric), so ``E[p_hat_t | F_k] =
    p_hat_k`` and, ``h`` being convex, ``E[h(p_hat_t) | F_k] >= h(p_hat_k)`` (Jensen)."""
    t = delay + PUSH_DURATION + 0.01
    window = (delay, delay + PUSH_DURATION)
    points = []
    for sign in (1.0, -1.0):
        p, v = ode(PENDING.com, PENDING.com_vel, [(t, FOOT)], [(sign * ACCEL, window)])
        points.append(MOVING.point(measured_sample(p, v, FOOT, CAP + t)))
    p_hat_k = MOVING.point(PENDING)
    np.testing.assert_allclose(0.5 * (points[0] + points[1]), p_hat_k, atol=1e-9)
    assert np.linalg.norm(points[0] - p_hat_k) > 1e-3  # the push does move it
    hs = [float(OBSTACLE.signed_distance(q)) for q in points]
    assert 0.5 * (hs[0] + hs[1]) >= float(OBSTACLE.signed_distance(p_hat_k)) - 1e-12


def test_a_moving_re_decision_with_no_push_is_the_commits_decision():
    """No push after the commit: the point does not move, so the moving row is the commit's and the
    commit's continued decision comes back; a push acting or a shift is refused."""
    ev = MOVING.commit(2, 1.0, PENDING.com, PENDING.com_vel, FOOT, CAP, np.array([0.3, 0.2]), 0.16,
                       0.0, "l")  # fmt: skip
    t = 0.04
    p, v = ode(PENDING.com, PENDING.com_vel, [(t, FOOT)], [])
    rest = ev.choice.r - t
    choice = MOVING.redecide_through(ev, p, v, FOOT, CAP + t, ev.choice.u, rest, 0.0, "l",
                                     current=rest)  # fmt: skip
    np.testing.assert_allclose(choice.u, ev.choice.u, atol=1e-9)
    assert choice.r == pytest.approx(rest, abs=1e-12)
    np.testing.assert_allclose(choice.row.b, ev.choice.row.b, atol=1e-9)
    with pytest.raises(ValueError, match="no push acting"):
        MOVING.redecide_through(ev, p, v, FOOT, CAP + t, ev.choice.u, rest, 0.0, "l",
                                (ACCEL, 0.02))  # fmt: skip


@pytest.mark.parametrize("seed", [5, 6])
def test_the_commit_sees_its_own_steps_push(seed):
    """A shortened step's push may act, or start, in the next single support (the next push waits
    behind it): the observer must not take it for the step's own. In these walks (light, dmax 0.2,
    commits at 0.05 s) such a spill-over happens, and at every commit the push is pending exactly
    when the step's own push (`Walker.pushes`) starts after the commit."""
    config = TrialConfig(
        dmax=0.2, steps=12, model="light", audit_states=0, timing_aware=True,
        timing_predicted=True, timing_cap=0.05, timing_swing="rescue", timing_redecide="through",
        timing_weight=1e6,
    )  # fmt: skip
    walker = make_walker(config, np.random.SeedSequence(seed))
    walker.run_until()
    commits, events, pushes = walker.controller.commits, walker.controller.events, walker.pushes
    spills = 0
    for j, c in enumerate(commits[: len(pushes)]):
        start = c.time - c.sample.elapsed  # this single support's start
        if j >= 1:
            prev = events[j - 1].time - events[j - 1].step_duration + pushes[j - 1].start
            spills += prev + PUSH_DURATION > start
        assert c.sample.push_pending == (pushes[j].start > c.sample.elapsed + 1e-9), j
    assert spills >= 1  # the case this test is about occurs
    # The last decision of each step is kept with the state it was made from and its shift.
    c = walker.controller
    assert len(c.finals) == len(c.final_samples) == len(c.final_shifts) == len(commits)
    moved = [s.elapsed > k.sample.elapsed for s, k in zip(c.final_samples, commits)]
    assert all(moved)  # re-decided through the step: every last decision is after its commit
    shifted = [j for j, k in enumerate(commits) if k.sample.push_pending and c.final_shifts[j]]
    assert shifted and all(c.final_shifts[j] == 0.0 for j, k in enumerate(commits)
                           if not k.sample.push_pending)  # fmt: skip


def test_after_the_commit_the_shift_is_the_steps_own_push():
    """Commits at 0.05 s (light, dmax 0.2): at step 7 of this walk the previous step's push starts
    after the commit, before the step's own pending push. The innovation shift of the row must be
    the own push's (its start and its force over the mass, `TimingCommit.innovation`), not the
    earlier push's."""
    config = TrialConfig(
        dmax=0.2, steps=9, model="light", audit_states=0, timing_aware=True,
        timing_predicted=True, timing_cap=0.05, timing_swing="rescue", timing_redecide="through",
        timing_weight=1e6,
    )  # fmt: skip
    walker = make_walker(config, np.random.SeedSequence(1))
    walker.run_until()
    c, events, pushes, j = walker.controller, walker.controller.events, walker.pushes, 7
    ev = c.commits[j]
    start = ev.time - ev.sample.elapsed  # this single support's start
    prev = events[j - 1].time - events[j - 1].step_duration + pushes[j - 1].start
    assert ev.sample.push_pending and ev.time < prev < start + pushes[j].start  # the case
    own = c.timing_commit.innovation(ev, start + pushes[j].start, pushes[j].dv / pushes[j].duration)
    assert abs(own) > 1e-3
    assert c.final_shifts[j] == pytest.approx(own, abs=1e-9)


INNOVATION = TimingCommit(
    OBSTACLE, 0.999, GAIT, 0.2, predicted=True, cap=CAP, through=True, from_model=True
)


@pytest.mark.parametrize("acting", [0.0, 0.03])  # the commit's push: over, or acting 30 ms more
@pytest.mark.parametrize("delay, later", [(0.0, 0.01), (0.02, 0.03), (0.01, 0.09)])
def test_the_model_state_is_the_lip_under_the_pushes_seen(acting, delay, later):
    """`TimingCommit.model_state` (the ``innovation`` re-decisions' state): the commit's sample
    carried by the hybrid LIP ODE about its stance foot for ``delay + later`` s, under the push
    acting at the commit for its remaining time and a pending push seen ``delay`` s after the
    commit, to 1e-9."""
    accel0 = np.array([-1.2, 2.0])
    start = SampleState(
        PENDING.com, PENDING.com_vel, FOOT, CAP, acting == 0.0,
        accel0 if acting else None, acting,
    )  # fmt: skip
    push = (accel0, 0.03) if acting else "pending"
    ev = INNOVATION.commit(2, 1.0, start.com, start.com_vel, FOOT, CAP, np.array([0.3, 0.2]),
                           0.2, 0.0, "l", push)  # fmt: skip
    t = delay + later
    pushes = [(accel0, (0.0, acting))] if acting else []
    seen = None
    if not acting:
        pushes.append((ACCEL, (delay, delay + PUSH_DURATION)))
        seen = (1.0 + delay, ACCEL)
    p, v = ode(start.com, start.com_vel, [(t, FOOT)], pushes)
    q, w = INNOVATION.model_state(ev, 1.0 + t, seen)
    np.testing.assert_allclose(q, p, atol=1e-9)
    np.testing.assert_allclose(w, v, atol=1e-9)
    assert np.linalg.norm(p - start.com) > 1e-3  # it moved


def test_from_model_goes_with_through_only():
    with pytest.raises(ValueError, match="from_model goes with through"):
        TimingCommit(OBSTACLE, 0.999, GAIT, 0.2, predicted=True, from_model=True)
    with pytest.raises(ValueError, match="from_model goes with through"):
        TimingCommit(OBSTACLE, 0.999, GAIT, 0.2, predicted=True, through=True, moving=True,
                     from_model=True)  # fmt: skip


def _quiet_moves(redecide: str) -> np.ndarray:
    """light legs, dmax 0.2: how far each step's last footstep is from its commit's, at commits
    with no push pending or acting."""
    config = TrialConfig(
        dmax=0.2, steps=8, model="light", audit_states=0, timing_aware=True,
        timing_predicted=True, timing_cap=0.12, timing_swing="rescue",
        timing_redecide=redecide, timing_weight=1e6,
    )  # fmt: skip
    walker = make_walker(config, np.random.SeedSequence(3))
    walker.run_until()
    c = walker.controller
    assert c.timing_commit.from_model == (redecide == "innovation") and len(c.commits) >= 6
    return np.array([
        np.linalg.norm(np.asarray(c.finals[j].u) - k.choice.u)
        for j, k in enumerate(c.commits)
        if not k.sample.push_pending and k.sample.push_accel is None
    ])  # fmt: skip


def test_an_innovation_walk_re_decides_only_with_the_pushes():
    """At a commit with no push pending or acting the model state is the commit's own, so the
    decision stays (up to the planner's velocity integrator, which keeps running: < 1 mm), where
    the measured-state re-decisions (through) chase the full body's deviation from the LIP."""
    quiet = _quiet_moves("innovation")
    assert quiet.size >= 1 and quiet.max() < 1e-3
    assert _quiet_moves("through").max() > 5e-3


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_compensating_re_decision_meets_the_unshifted_row_at_its_own_tick(sign):
    """``compensate``: after the push (the state by the hybrid ODE) the re-decision meets the
    commit's row without the innovation, ``E[h_bar(p_next) | F_t] >= alpha y_k - slack``, whatever
    shift it is handed; where the push moved the sample towards the disk (``m < 0``) it moves the
    footstep, where it moved it away the commit's decision still meets the row and is kept."""
    kw = dict(predicted=True, cap=CAP, through=True)
    through = TimingCommit(OBSTACLE, 0.8, GAIT, 0.2, **kw)
    comp = TimingCommit(OBSTACLE, 0.8, GAIT, 0.2, compensate=True, **kw)
    u_nom, r_nom = np.array([0.3, 0.2]), 0.16
    ev = comp.commit(2, 1.0, PENDING.com, PENDING.com_vel, FOOT, CAP, u_nom, r_nom, 0.0, "l",
                     "pending")  # fmt: skip
    assert ev.choice.active and ev.choice.slack == 0  # binding at the commit
    t0, t, accel = 0.01, 0.09, sign * ACCEL
    p, v = ode(PENDING.com, PENDING.com_vel, [(t, FOOT)], [(accel, (t0, t0 + PUSH_DURATION))])
    m = comp.innovation(ev, 1.0 + t0, accel)
    rest = ev.choice.r - t
    args = (ev, p, v, FOOT, CAP + t, ev.choice.u, rest, 0.0, "l", None, m)
    choice = comp.redecide_through(*args, current=rest)
    floor = 0.8 * float(OBSTACLE.signed_distance(ev.point))
    now = measured_sample(p, v, FOOT, CAP + t)
    got = h_bar(comp, now, choice.u, choice.r, ev.point)
    assert got >= floor - choice.slack - 1e-9
    assert float(choice.row.b) == pytest.approx(
        float(through.redecide_through(*args[:-1], 0.0, current=rest).row.b), abs=1e-12
    )
    kept = np.allclose(choice.u, ev.choice.u, atol=1e-9)
    assert abs(m) > 1e-3 and kept == (m > 0)
    if m < 0:  # the footstep moved to meet the row exactly
        assert got == pytest.approx(floor - choice.slack, abs=1e-9)


def test_compensate_goes_with_through_only():
    with pytest.raises(ValueError, match="compensate goes with through"):
        TimingCommit(OBSTACLE, 0.9, GAIT, 0.2, predicted=True, cap=CAP, compensate=True)
    with pytest.raises(ValueError, match="compensate goes with through"):
        TimingCommit(
            OBSTACLE, 0.9, GAIT, 0.2, predicted=True, cap=CAP, through=True, from_model=True,
            compensate=True,
        )  # fmt: skip
