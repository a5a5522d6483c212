"""HLIP stepping planner: the stepping law, its limits, and step-timing adaptation (against the
exact LIP)."""

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from controllers import hlip
from controllers.stepping import GaitConfig, StepPlanner

CFG = GaitConfig()
LAM = CFG.hlip.lam
T = CFG.hlip.t_ssp


def _orbit_state(planner, swing):
    """A mid-step COM state (relative to the stance foot) that lands exactly on the orbit."""
    x_des, _ = planner.desired(np.zeros(2), swing)
    back = hlip.lip_flow(LAM, -0.5 * T)
    return back @ x_des[0], back @ x_des[1]  # ([c, v] sagittal, [c, v] lateral) at t = T/2


def _lookahead_cost(planner, c0, v0, remaining, swing):
    """Pre-impact error two steps ahead, integrated with solve_ivp (independent of the planner's
    maps)."""
    other = "r" if swing == "l" else "l"

    def flow(c, v, t):
        sol = solve_ivp(
            lambda _, x: [x[1], LAM**2 * x[0]], (0.0, t), [c, v], rtol=1e-11, atol=1e-12
        )
        return sol.y[0, -1], sol.y[1, -1]

    state = [flow(c0[i], v0[i], remaining) for i in range(2)]
    for side in (swing, other):
        x_des, u_des = planner.desired(np.zeros(2), side)
        c = np.array([s[0] for s in state])
        v = np.array([s[1] for s in state])
        u = (
            u_des
            + (c - x_des[:, 0]) * planner.gains[:, 0]
            + (v - x_des[:, 1]) * planner.gains[:, 1]
        )
        u = planner.clip(u, side)
        state = [flow(c[i] - u[i], v[i], T) for i in range(2)]
    x_des, _ = planner.desired(np.zeros(2), swing)
    c = np.array([s[0] for s in state])
    v = np.array([s[1] for s in state])
    return float(((c - x_des[:, 0]) ** 2 + ((v - x_des[:, 1]) / LAM) ** 2).sum())


def test_on_orbit_plan_is_the_orbit_step_and_keeps_the_nominal_time():
    planner = StepPlanner(CFG)
    for swing in "lr":
        sag, lat = _orbit_state(planner, swing)
        c0, v0 = np.array([sag[0], lat[0]]), np.array([sag[1], lat[1]])
        plan = planner.plan(c0, v0, np.zeros(2), 0.5 * T, swing, np.zeros(2))
        np.testing.assert_allclose(
            plan.u_heading, planner.desired(np.zeros(2), swing)[1], atol=1e-9
        )
        assert planner.adapt_duration(c0, v0, np.zeros(2), 0.5 * T, T, swing, np.zeros(2)) == T


def test_clipped_step_is_retimed_within_bounds_and_lowers_the_exact_lookahead_cost():
    planner = StepPlanner(CFG)
    # Left foot in stance (the right foot swings), COM right above it moving left: the right foot
    # would have to cross over, the width limit clips it.
    c0, v0, t_in = np.array([0.0, 0.0]), np.array([0.0, 0.45]), 0.1
    plan = planner.plan(c0, v0, np.zeros(2), T - t_in, "r", np.zeros(2))
    assert plan.u_heading[1] == pytest.approx(-CFG.width_min)  # saturated
    new = planner.adapt_duration(c0, v0, np.zeros(2), t_in, T, "r", np.zeros(2))
    assert CFG.t_min - 1e-12 <= new < T
    assert new - t_in >= CFG.min_remaining - 1e-12
    before = _lookahead_cost(planner, c0, v0, T - t_in, "r")
    after = _lookahead_cost(planner, c0, v0, new - t_in, "r")
    assert after < 0.5 * before


def test_adaptation_off_is_the_fixed_timing_planner():
    planner = StepPlanner(dataclasses.replace(CFG, adapt_timing=False))
    assert planner.config.adapt_timing is False  # the controller then never calls adapt_duration


def _simulate_lip(planner, pushes, steps, adapt, dt=1.0 / 167.0, freeze=0.85):
    """Exact point-foot LIP walking in place under ``planner``; ``pushes[k] = (t0, dv (2,))`` is a
    velocity jump during step k. Returns the pre-impact lateral |c| per step."""
    swing = "r"
    x_des, _ = planner.desired(np.zeros(2), swing)
    back = hlip.lip_flow(LAM, -T)
    c = np.array([(back @ x_des[i])[0] for i in range(2)])
    v = np.array([(back @ x_des[i])[1] for i in range(2)])
    out = []
    for k in range(steps):
        duration, t, u, pushed = T, 0.0, None, False
        t0, dv = pushes.get(k, (np.inf, np.zeros(2)))
        while True:
            if not pushed and t >= t0:
                v, pushed = v + dv, True
            if u is None or t < freeze * duration:
                if adapt:
                    duration = planner.adapt_duration(
                        c, v, np.zeros(2), t, duration, swing, np.zeros(2)
                    )
                u = planner.plan(c, v, np.zeros(2), duration - t, swing, np.zeros(2)).u_heading
            h = min(dt, duration - t)
            e = hlip.lip_flow(LAM, h)
            c, v = e[0, 0] * c + e[0, 1] * v, e[1, 0] * c + e[1, 1] * v
            t += h
            if t >= duration - 1e-12:
                break
        out.append(abs(c[1]))
        c = c - u
        swing = "l" if swing == "r" else "r"
    return np.array(out)


def test_timing_adaptation_rescues_the_lip_from_pushes_toward_the_stance_foot():
    """Two lateral pushes toward the stance side (the full-body failure mode): with the fixed step
    time the clipped steps let the LIP run away; with timing adaptation it returns to its orbit."""
    planner = StepPlanner(CFG)
    # Lateral parts of a push sequence that made the fixed-timing LIP fall in a random 30 s walk at
    # dmax 0.2.
    seq = [(0.28, -0.13), (0.09, -0.17), (0.23, 0.13), (0.24, 0.02), (0.03, -0.08)]
    pushes = {2 + i: (t0, np.array([0.0, dv])) for i, (t0, dv) in enumerate(seq)}
    fixed = _simulate_lip(planner, pushes, 12, adapt=False)
    adapted = _simulate_lip(planner, pushes, 12, adapt=True)
    assert fixed.max() > 0.4  # diverged: the COM is far outside any reachable footstep
    orbit = abs(planner.desired(np.zeros(2), "r")[0][1, 0])
    np.testing.assert_allclose(adapted[-3:], orbit, atol=0.01)
    assert adapted.max() < 0.3


@settings(max_examples=200, deadline=None)
@given(
    cy=st.floats(-0.3, 0.3),
    cx=st.floats(-0.2, 0.2),
    vx=st.floats(-1.0, 1.0),
    vy=st.floats(-1.5, 1.5),
    t_in=st.floats(0.0, 0.3),
    duration=st.floats(0.2, 0.33),
    swing=st.sampled_from("lr"),
    yaw=st.floats(-np.pi, np.pi),
)
def test_adapted_duration_only_shortens_respects_its_bounds_and_the_heading(
    cy, cx, vx, vy, t_in, duration, swing, yaw
):
    planner = StepPlanner(CFG)
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    new = planner.adapt_duration(
        rot @ [cx, cy], rot @ [vx, vy], np.zeros(2), t_in, duration, swing, np.zeros(2), yaw
    )
    assert new <= duration + 1e-12
    # The heading frame: the same state rotated with the heading gives the same step time.
    assert new == pytest.approx(
        planner.adapt_duration(
            np.array([cx, cy]),
            np.array([vx, vy]),
            np.zeros(2),
            t_in,
            duration,
            swing,
            np.zeros(2),
            0.0,
        ),
        abs=1e-9,
    )
    if new < duration:
        assert new >= CFG.t_min - 1e-9 and new - t_in >= CFG.min_remaining - 1e-9


@settings(max_examples=40, deadline=None)
@given(
    c=st.tuples(*[st.floats(-0.3, 0.3)] * 2),
    v=st.tuples(*[st.floats(-1.0, 1.0)] * 2),
    stance=st.tuples(*[st.floats(-5.0, 5.0)] * 2),
    t=st.floats(0.0, 0.4),
    yaw=st.floats(-np.pi, np.pi),
    v_des=st.tuples(*[st.floats(-0.3, 0.3)] * 2),
    swing=st.sampled_from("lr"),
)
def test_plan_matches_the_lip_ode_and_the_stepping_law_in_the_heading_frame(
    c, v, stance, t, yaw, v_des, swing
):
    """predict = the LIP ODE integrated by solve_ivp; plan = u_des + K (x - x_des) per heading axis,
    clipped, rotated back (written out here with numpy matrices, independently of the planner's
    scalar code)."""
    planner = StepPlanner(CFG)
    stance = np.array(stance)
    com = stance + np.array(c)
    plan = planner.plan(com, np.array(v), stance, t, swing, np.array(v_des), yaw)
    for axis in range(2):
        sol = solve_ivp(
            lambda _, x: [x[1], LAM**2 * x[0]], (0.0, t), [c[axis], v[axis]], rtol=1e-11, atol=1e-12
        )
        np.testing.assert_allclose(
            plan.x_pre[[2 + axis, 4 + axis]], sol.y[:, -1], rtol=1e-8, atol=1e-9
        )
    np.testing.assert_allclose(plan.x_pre[:2], stance + plan.x_pre[2:4], atol=1e-12)
    rot = np.array([[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]])
    x_des, u_des = planner.desired(rot.T @ np.array(v_des), swing)
    c_h, v_h = rot.T @ plan.x_pre[2:4], rot.T @ plan.x_pre[4:6]
    u = (
        u_des
        + (c_h - x_des[:, 0]) * planner.gains[:, 0]
        + (v_h - x_des[:, 1]) * planner.gains[:, 1]
    )
    lo, hi = (CFG.width_min, CFG.width_max) if swing == "l" else (-CFG.width_max, -CFG.width_min)
    u = np.array([np.clip(u[0], -CFG.step_max, CFG.step_max), np.clip(u[1], lo, hi)])
    np.testing.assert_allclose(plan.u_heading, u, atol=1e-12)
    np.testing.assert_allclose(plan.u_nom, rot @ u, atol=1e-12)


def test_safety_aware_adaptation_chooses_among_the_allowed_durations_only():
    """``allowed`` masks candidates by their predicted pre-impact COM; all or none allowed:
    unchanged."""
    planner = StepPlanner(CFG)
    c0, v0, t_in = np.array([0.0, 0.0]), np.array([0.0, 0.45]), 0.1  # the saturated case above
    free = planner.adapt_duration(c0, v0, np.zeros(2), t_in, T, "r", np.zeros(2))
    seen = []

    def record(p):
        seen.append(p.copy())
        return np.ones(len(p), dtype=bool)

    assert (
        planner.adapt_duration(c0, v0, np.zeros(2), t_in, T, "r", np.zeros(2), allowed=record)
        == free
    )
    none = planner.adapt_duration(
        c0,
        v0,
        np.zeros(2),
        t_in,
        T,
        "r",
        np.zeros(2),
        allowed=lambda p: np.zeros(len(p), dtype=bool),
    )
    assert none == free
    (p,) = (
        # candidate 0 is the current plan; the positions are the exact LIP flow to each duration
        seen
    )
    remaining = np.append(
        T - t_in,
        np.linspace(
            max(CFG.t_min - t_in, CFG.min_remaining),
            T - t_in,
            CFG.timing_candidates,
            endpoint=False,
        ),
    )
    lam = CFG.hlip.lam
    want_y = np.sinh(lam * remaining) / lam * v0[1]  # c0 = 0: the lateral position of the flow
    assert np.allclose(p[:, 1], want_y, atol=1e-12) and np.allclose(p[:, 0], 0.0, atol=1e-12)
    # Forbid the free choice (and every duration at least as short): the answer moves to a longer
    # one.
    chosen = planner.adapt_duration(
        c0,
        v0,
        np.zeros(2),
        t_in,
        T,
        "r",
        np.zeros(2),
        allowed=lambda p: p[:, 1] > np.sinh(lam * (free - t_in)) / lam * v0[1] + 1e-9,
    )
    assert free < chosen <= T
