"""The swing's reach (controllers.timing.reach): the box's half-width against the re-planned swing
path's acceleration, the filter with the reach against a brute-force grid, and a walk whose
decisions stay within it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from controllers.dtcbf import CircleObstacle
from controllers.swing import SwingClock, quintic_segment, segment_rows
from controllers.timing.filter import candidate_times, choose_step
from controllers.timing.reach import PEAK, SwingReach
from tests.test_timing_filter import (
    LIMITS,
    MODELS,
    R_MAX,
    R_MIN,
    R_NOM,
    STATE,
    U_NOM,
    W_T,
    box_grid,
    rotation,
    row_values,
)


def test_peak_is_the_rest_to_rest_quintics_largest_acceleration():
    s = np.linspace(0.0, 1.0, 200_001)
    assert np.abs(60.0 * s * (1.0 - 3.0 * s + 2.0 * s * s)).max() == pytest.approx(PEAK, rel=1e-9)


@pytest.mark.parametrize("seed", range(5))
def test_a_moved_target_adds_at_most_its_share_of_acceleration(seed):
    """Ground truth: the re-planned segment sampled densely. Moving the target by ``d`` adds
    exactly ``PEAK |d| / L^2`` at the worst instant, whatever the swing's state."""
    rng = np.random.default_rng(seed)
    p0, v0, a0, g = rng.normal(size=(4, 2)) * [[0.1], [0.5], [5.0], [0.2]]
    d, length = rng.normal(size=2) * 0.03, rng.uniform(0.05, 0.3)
    tau = np.linspace(0.0, length, 20_001)
    acc = [
        np.array([segment_rows(quintic_segment(p0, v0, a0, goal, length), t)[2] for t in tau])
        for goal in (g, g + d)
    ]
    added = np.abs(acc[1] - acc[0]).max(axis=0)
    np.testing.assert_allclose(added, PEAK * np.abs(d) / length**2, rtol=1e-7)


@pytest.mark.parametrize("t_change", [0.1, 0.2, 0.25])  # r >= min_segment (0.08 s) left
def test_swing_clock_within_reach_adds_at_most_accel(t_change):
    """The walk's swing reference (`SwingClock`, re-planned): a target moved by the reach's
    half-width at ``t_change`` adds at most ``accel`` to the reference's acceleration per axis
    over the rest of the step, and reaches it (the box is not conservative). With less than
    ``min_segment`` left the comparison is with the path re-planned to the old target over
    ``min_segment`` (the test above), not with the path in force."""
    reach, duration = SwingReach(12.0, min_segment=0.08), 0.33
    start, goal = np.array([0.0, -0.2, 0.0]), np.array([0.3, -0.15, 0.0])
    w = reach.half_width(duration - t_change)
    moved = goal + np.array([w, -w, 0.0])
    kept, changed = (SwingClock(duration, replan=True, min_segment=0.08) for _ in range(2))
    diffs = []
    for t in np.arange(0.0, duration + 0.1, 1e-4):
        a = kept.reference(start, goal, t, 0.05, 0.0, 0.2)
        b = changed.reference(start, moved if t >= t_change else goal, t, 0.05, 0.0, 0.2)
        diffs.append(np.abs(b[2, :2] - a[2, :2]))
    added = np.max(diffs, axis=0)
    assert np.all(added <= reach.accel * (1 + 1e-9))
    np.testing.assert_allclose(added, reach.accel, rtol=1e-3)


def test_limits_box_left_and_right_and_a_reference_outside():
    reach = SwingReach(10.0, min_segment=0.08)
    half = reach.half_width(0.1)
    assert half == pytest.approx(10.0 * 0.01 / PEAK)
    assert reach.half_width(0.02) == reach.half_width(0.08)  # the shortest segment
    right = reach.limits(LIMITS, [0.2, 0.3], 0.0, "right", 0.1)
    assert (right.step_min, right.step_max) == pytest.approx((0.2 - half, 0.2 + half))
    assert right.lateral_range("right") == pytest.approx((0.3 - half, 0.3 + half))
    left = reach.limits(LIMITS, [0.2, -0.3], 0.0, "left", 0.1)
    assert left.lateral_range("left") == pytest.approx((-0.3 - half, -0.3 + half))
    # in the heading frame: rotated reference, same box
    turned = reach.limits(LIMITS, rotation(0.5) @ [0.2, 0.3], 0.5, "right", 0.1)
    assert dataclasses.astuple(turned) == pytest.approx(dataclasses.astuple(right))
    # a reference outside the limits: moved inside first, never an empty box
    out = reach.limits(LIMITS, [0.6, 0.01], 0.0, "right", 0.1)
    assert out.step_max == LIMITS.step_max and out.step_min == pytest.approx(0.35 - half)
    assert out.lateral_range("right")[0] == LIMITS.width_min
    for bad in (0.0, -1.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="accel"):
            SwingReach(bad)


def choose(obstacle, alpha, model, heading, stance, reach=None, u_ref=None):
    return choose_step(
        STATE, rotation(heading) @ U_NOM, R_NOM, obstacle, alpha, model, R_MIN, R_MAX, LIMITS,
        heading, stance, w_t=W_T, reach=reach, u_ref=u_ref,
    )  # fmt: skip


# obstacle centre x, alpha, heading, stance, model, reach accel, reference (heading frame)
CASES = [
    (1.6, 0.9, 0.0, "left", "fixed", 20.0, [0.25, -0.2]),
    (1.6, 0.9, 0.4, "right", "fixed", 8.0, [0.2, 0.25]),
    (2.2, 0.95, -0.3, "left", "after_push", 15.0, [0.3, -0.15]),
    (1.4, 0.9, -0.3, "left", "after_push", 4.0, [0.25, -0.2]),  # reach forces a slack
]


@pytest.mark.parametrize("cx, alpha, heading, stance, name, accel, ref", CASES)
def test_filter_with_reach_is_the_optimum_of_a_brute_force_grid(
    cx, alpha, heading, stance, name, accel, ref
):
    model, obstacle = MODELS[name], CircleObstacle((cx, 0.2), 0.3)
    reach, u_ref = SwingReach(accel), rotation(heading) @ np.asarray(ref, dtype=float)
    choice = choose(obstacle, alpha, model, heading, stance, reach, u_ref)
    r = candidate_times(R_NOM, R_MIN, R_MAX, 33)
    u, step = box_grid(heading, stance, 321)
    w = u @ rotation(heading)  # heading frame
    half = np.array([reach.half_width(rj) for rj in r])
    inside = np.all(
        np.abs(w - rotation(heading).T @ u_ref)[None] <= half[:, None, None, None] + 1e-12, axis=-1
    )
    j = int(np.flatnonzero(np.isclose(r, choice.r))[0])
    assert np.all(np.abs(rotation(heading).T @ (choice.u - u_ref)) <= half[j] + 1e-12)
    values = row_values(STATE, u, r, obstacle, alpha, model)
    lam, u_nom = model.hlip.lam, rotation(heading) @ U_NOM
    cost = ((u - u_nom) ** 2).sum(-1)[None] + W_T * (lam * (r - R_NOM))[:, None, None] ** 2
    spacing = 2.0 * np.sqrt(2.0) * step
    if choice.slack == 0.0:
        ok = inside & (values >= 0.0)
        brute = cost[ok].min()
        assert brute >= choice.cost - 1e-12  # nothing feasible within reach is cheaper
        assert brute <= choice.cost + 2.0 * spacing * np.sqrt(choice.cost) + spacing**2
    else:  # the least slack over the candidates' boxes, as on the grid
        best = np.where(inside, values, -np.inf).max(axis=(1, 2))
        assert np.all(best < 0)  # no grid point meets the row within reach
        gain = np.linalg.norm(row_values(STATE, u[:2, :1], r, obstacle, alpha, model))  # scale
        assert choice.slack == pytest.approx(-best.max(), abs=spacing * max(gain, 1.0))
        assert choice.slack <= -best.max() + 1e-12
    # without the reach the filter is free to go farther; with a reach that never binds, equal
    free = choose(obstacle, alpha, model, heading, stance)
    wide = choose(obstacle, alpha, model, heading, stance, SwingReach(1e6), u_ref)
    np.testing.assert_array_equal(wide.u, free.u)
    assert wide.r == free.r and wide.slack == free.slack
    if choice.slack == 0.0:  # a smaller box costs at least as much
        assert choice.cost >= free.cost - 1e-12
    else:  # where the free filter meets the row
        assert free.slack == 0.0


def test_reach_and_reference_go_together():
    obstacle = CircleObstacle((1.6, 0.2), 0.3)
    with pytest.raises(ValueError, match="reach and u_ref"):
        choose(obstacle, 0.9, MODELS["fixed"], 0.0, "left", SwingReach(10.0))
    with pytest.raises(ValueError, match="reach and u_ref"):
        choose(obstacle, 0.9, MODELS["fixed"], 0.0, "left", None, U_NOM)


def _decision_moves(reach_accel: float) -> np.ndarray:
    """Each decision's footstep move (the largest heading-frame component, m) from the footstep in
    force, and its remaining time (s), in a short pushed walk of the replan arm: the reference is
    the HLIP law's footstep at a commit, the decision in force at a re-decision."""
    from testbed.study.trial import TrialConfig, make_walker  # noqa: PLC0415 (imports mujoco)

    cfg = TrialConfig(
        dmax=0.2, alpha=0.99, steps=10, audit_states=0, timing_aware=True, timing_predicted=True,
        timing_cap=0.12, timing_swing="rescue", timing_redecide="compensate",
        timing_weight=1e6, swing_replan=True, swing_reach=reach_accel,
    )  # fmt: skip
    moves, last = [], {"decisions": 0, "commits": 0, "u": None}

    def tick(data, ctl):
        if ctl.decisions != last["decisions"] and ctl.u_cmd is not None:  # None: a new step began
            ref = ctl.u_nom if len(ctl.commits) != last["commits"] else last["u"]
            c, s = np.cos(ctl.yaw), np.sin(ctl.yaw)
            d = np.array([[c, s], [-s, c]]) @ (ctl.u_cmd - ref)
            moves.append((np.abs(d).max(), ctl.finals[-1].r))
        last.update(decisions=ctl.decisions, commits=len(ctl.commits))
        u = getattr(ctl, "u_cmd", None)  # none before the first step
        last["u"] = None if u is None else u.copy()

    walker = make_walker(cfg, np.random.SeedSequence(3, spawn_key=(0,)), on_tick=tick)
    walker.run_until(10)
    return np.array(moves)


@pytest.mark.slow
def test_walk_decisions_stay_within_reach():
    reach = SwingReach(6.0)
    moves = _decision_moves(reach.accel)
    half = np.array([reach.half_width(r) for r in moves[:, 1]])
    assert len(moves) > 20
    assert np.all(moves[:, 0] <= half + 1e-9)
    assert np.any(moves[:, 0] >= 0.99 * half)  # the reach binds in this walk
    free = _decision_moves(0.0)  # the same pushes without it: some decision moves farther
    assert np.any(free[:, 0] > np.array([reach.half_width(r) for r in free[:, 1]]) + 1e-3)
