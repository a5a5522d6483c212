"""The joint footstep and step-time filter (controllers.timing.filter.choose_step) against a
brute-force grid over (footstep, duration)."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.dtcbf import CircleObstacle
from controllers.footstep_qp import FootstepLimits
from controllers.hlip import HlipConfig
from controllers.timing.expectation import (
    NextSample,
    PlacementError,
    PushWindow,
    SampleState,
    TimedStepModel,
    expected_next_state,
    h_hat,
)
from controllers.timing.filter import candidate_times, choose_step

STATE = SampleState(np.array([0.0, 0.0]), np.array([0.4, 0.05]), np.array([-0.03, 0.08]), 0.1, True)
LIMITS = FootstepLimits(-0.35, 0.35, 0.1, 0.5)
U_NOM, R_NOM, R_MIN, R_MAX, W_T = np.array([0.25, -0.2]), 0.23, 0.1, 0.4, 0.01
MODELS = {
    "fixed": TimedStepModel(HlipConfig(), PushWindow(0.2), NextSample(0.15)),
    "after_push": TimedStepModel(
        HlipConfig(t_dsp=0.04),
        PushWindow(0.2),
        NextSample(0.0, after_push=True),
        PlacementError.gaussian([0.01, 0.005], np.diag([1e-4, 2e-4]), n=2),
    ),
}


def rotation(heading):
    c, s = np.cos(heading), np.sin(heading)
    return np.array([[c, -s], [s, c]])


def row_values(state, u, r, obstacle, alpha, model):
    """``e^T (E[p_next] - rho) - r_obs - alpha h(p_now)`` for footsteps u (..., 2) at each r (R,):
    shape (R, ...). Non-negative where the DTCBF row holds."""
    ex = expected_next_state(state, r, model)
    p = ex.const[:, None, 0:2] + np.einsum("rij,nj->rni", ex.gain[:, 0:2], u.reshape(-1, 2))
    e = obstacle.normal(state.com)
    hbar = (p - obstacle.rho) @ e - obstacle.radius
    return (hbar - alpha * obstacle.signed_distance(state.com)).reshape((len(r),) + u.shape[:-1])


def box_grid(heading, stance, n):
    """Footsteps on an n x n grid over the limits (global axes) and the grid spacing, m."""
    lat = LIMITS.lateral_range(stance)
    w0 = np.linspace(LIMITS.step_min, LIMITS.step_max, n)
    w1 = np.linspace(lat[0], lat[1], n)
    w = np.stack(np.meshgrid(w0, w1, indexing="ij"), axis=-1)
    return w @ rotation(heading).T, max(w0[1] - w0[0], w1[1] - w1[0])


def in_limits(u, heading, stance, tol=1e-12):
    w = rotation(heading).T @ u
    lat = LIMITS.lateral_range(stance)
    return (
        LIMITS.step_min - tol <= w[0] <= LIMITS.step_max + tol
        and lat[0] - tol <= w[1] <= lat[1] + tol
    )


def choose(obstacle, alpha, model, heading=0.0, stance="left", u_nom=U_NOM, state=STATE):
    return choose_step(
        state, rotation(heading) @ u_nom, R_NOM, obstacle, alpha, model, R_MIN, R_MAX, LIMITS,
        heading, stance, w_t=W_T,
    )  # fmt: skip


FEASIBLE = [  # (obstacle centre x, alpha, heading, stance, model): the row binds, the nominal fails
    (1.6, 0.9, 0.0, "left", "fixed"),
    (1.3, 0.9, 0.0, "left", "fixed"),  # no footstep satisfies the row at r_nom: timing must help
    (1.6, 0.9, 0.4, "right", "fixed"),
    (2.2, 0.95, -0.3, "left", "after_push"),
    (1.4, 0.9, -0.3, "left", "after_push"),  # at r_min
]


@pytest.mark.parametrize("cx, alpha, heading, stance, name", FEASIBLE)
def test_filter_is_the_optimum_of_a_brute_force_grid(cx, alpha, heading, stance, name):
    model, obstacle = MODELS[name], CircleObstacle((cx, 0.2), 0.3)
    u_nom = rotation(heading) @ U_NOM
    choice = choose(obstacle, alpha, model, heading, stance)
    assert choice.slack == 0.0 and choice.active
    # The answer satisfies the row (evaluated from E[p_next] directly), the limits and the range.
    assert row_values(STATE, choice.u, [choice.r], obstacle, alpha, model)[0] >= -1e-12
    assert in_limits(choice.u, heading, stance) and R_MIN <= choice.r <= R_MAX
    lam = model.hlip.lam
    d = choice.u - u_nom
    assert choice.cost == pytest.approx(d @ d + W_T * (lam * (choice.r - R_NOM)) ** 2, abs=1e-15)
    a, b = choice.row
    assert a @ choice.u >= b - 1e-12
    # The halfspace lower-bounds h, so the true distance meets the DTCBF condition in expectation.
    h_now = float(obstacle.signed_distance(STATE.com))
    assert h_hat(STATE, choice.u, choice.r, obstacle, model) >= alpha * h_now - 1e-12
    # Brute force over the footstep grid and the candidate durations.
    r = candidate_times(R_NOM, R_MIN, R_MAX, 33)
    u, step = box_grid(heading, stance, 161)
    ok = row_values(STATE, u, r, obstacle, alpha, model) >= 0.0
    cost = ((u - u_nom) ** 2).sum(-1)[None] + W_T * (lam * (r - R_NOM))[:, None, None] ** 2
    assert ok.any()
    brute = cost[ok].min()
    assert brute >= choice.cost - 1e-12  # nothing feasible on the grid is cheaper
    # ... and the grid's best comes within what its spacing allows of the exact answer.
    reach = 2.0 * np.sqrt(2.0) * step
    assert brute <= choice.cost + 2.0 * reach * np.sqrt(choice.cost) + reach**2
    if cx == 1.3:  # at the nominal time no footstep within the limits satisfies the row
        assert not ok[-1].any() and choice.r < R_NOM


def test_a_feasible_nominal_comes_back_unchanged():
    obstacle = CircleObstacle((-1.5, 0.2), 0.3)  # behind the robot
    for name, model in MODELS.items():
        choice = choose(obstacle, 0.99, model)
        assert row_values(STATE, U_NOM, [R_NOM], obstacle, 0.99, model)[0] > 0
        assert np.array_equal(choice.u, U_NOM) and choice.r == R_NOM, name
        assert not choice.active and choice.cost == 0.0 and choice.slack == 0.0


@pytest.mark.parametrize("name", list(MODELS))
def test_infeasible_returns_the_least_slack(name):
    model, obstacle, alpha = MODELS[name], CircleObstacle((0.8, 0.2), 0.3), 0.99
    choice = choose(obstacle, alpha, model)
    r = candidate_times(R_NOM, R_MIN, R_MAX, 33)
    lat = LIMITS.lateral_range("left")
    corners = np.array([[x, y] for x in (LIMITS.step_min, LIMITS.step_max) for y in lat])
    best = row_values(STATE, corners, r, obstacle, alpha, model).max(axis=1)  # linear: a vertex
    assert best.max() < 0  # no candidate satisfies the row within the limits
    assert choice.slack == pytest.approx(-best.max(), abs=1e-12)
    assert choice.r == r[np.argmax(best)]
    value = row_values(STATE, choice.u, [choice.r], obstacle, alpha, model)[0]
    assert value == pytest.approx(-choice.slack, abs=1e-12)  # the least slack is attained
    assert in_limits(choice.u, 0.0, "left")


def test_more_candidates_never_cost_more():
    model, obstacle = MODELS["fixed"], CircleObstacle((1.6, 0.2), 0.3)
    costs = [
        choose_step(
            STATE, U_NOM, R_NOM, obstacle, 0.9, model, R_MIN, R_MAX, LIMITS, 0.0, "left", n, W_T
        ).cost
        for n in (3, 5, 9, 17, 33, 65)  # nested grids
    ]
    assert all(b <= a + 1e-12 for a, b in zip(costs[:-1], costs[1:]))


def test_bad_input_raises_naming_the_argument():
    model, obstacle = MODELS["fixed"], CircleObstacle((1.6, 0.2), 0.3)

    def call(state=STATE, u_nom=U_NOM, r_min=R_MIN, r_max=R_MAX, alpha=0.9, **kw):
        return choose_step(state, u_nom, R_NOM, obstacle, alpha, model, r_min, r_max, **kw)

    with pytest.raises(ValueError, match="r_min"):
        call(r_min=0.3, r_max=0.2)
    with pytest.raises(ValueError, match="r_min"):
        call(r_min=-0.1)
    with pytest.raises(ValueError, match="r_max"):
        call(r_max=np.inf)
    with pytest.raises(ValueError, match="dmax"):
        TimedStepModel(HlipConfig(), PushWindow(-0.2))
    with pytest.raises(ValueError, match="state.com"):
        call(state=STATE._replace(com=np.array([np.nan, 0.0])))
    with pytest.raises(ValueError, match="state.stance"):
        call(state=STATE._replace(stance=np.array([0.0, np.inf])))
    with pytest.raises(ValueError, match="u_nom"):
        call(u_nom=np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="alpha"):
        call(alpha=1.5)
    with pytest.raises(ValueError, match="n_candidates"):
        call(n_candidates=0)
    with pytest.raises(ValueError, match="w_t"):
        call(w_t=-1.0)
    with pytest.raises(ValueError, match="heading"):
        call(heading=np.nan)
    with pytest.raises(ValueError, match="stance"):
        call(stance="both")


def test_random_states_against_brute_force():
    """Random states, obstacles, rates, headings and stances: the answer is never beaten by a
    feasible grid point, and when nothing is feasible its slack is the vertices' least."""
    rng = np.random.default_rng(7)
    r = candidate_times(R_NOM, R_MIN, R_MAX, 33)
    kinds = {"nominal": 0, "binding": 0, "infeasible": 0}
    for trial in range(30):
        model = MODELS["fixed" if trial % 2 else "after_push"]
        heading, stance = rng.uniform(-np.pi, np.pi), ("left", "right")[trial % 3 == 0]
        state = SampleState(
            rng.normal(0.0, 0.2, 2), rng.normal(0.0, 0.4, 2), rng.normal(0.0, 0.1, 2), 0.1, False
        )
        angle = rng.uniform(-np.pi, np.pi)
        centre = state.com + rng.uniform(0.6, 1.5) * np.array([np.cos(angle), np.sin(angle)])
        obstacle, alpha = CircleObstacle(tuple(centre), 0.3), rng.uniform(0.8, 0.999)
        u_nom = rng.normal(0.0, 0.25, 2)
        choice = choose(obstacle, alpha, model, heading, stance, rotation(-heading) @ u_nom, state)
        u, _ = box_grid(heading, stance, 61)
        values = row_values(state, u, r, obstacle, alpha, model)
        time_cost = W_T * (model.hlip.lam * (r - R_NOM)) ** 2
        cost = ((u - u_nom) ** 2).sum(-1)[None] + time_cost[:, None, None]
        assert in_limits(choice.u, heading, stance) and R_MIN <= choice.r <= R_MAX
        kinds["infeasible" if choice.slack else "binding" if choice.active else "nominal"] += 1
        if choice.slack == 0.0:
            assert row_values(state, choice.u, [choice.r], obstacle, alpha, model)[0] >= -1e-12
            if (values >= 0).any():
                assert cost[values >= 0].min() >= choice.cost - 1e-12, trial
        else:
            lat = LIMITS.lateral_range(stance)
            corners = np.array([[x, y] for x in (LIMITS.step_min, LIMITS.step_max) for y in lat])
            best = row_values(state, corners @ rotation(heading).T, r, obstacle, alpha, model)
            assert choice.slack == pytest.approx(-best.max(axis=1).max(), abs=1e-12), trial
    assert min(kinds.values()) >= 3, kinds  # every kind of answer is exercised
