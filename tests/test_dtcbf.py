"""DTCBF footstep filter: halfspace algebra, closed-form projection, and the QP with footstep
limits."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers import dtcbf, footstep_qp, hlip

A, B, _ = hlip.planar_matrices()
A_AXIS, B_AXIS = hlip.step_matrices(hlip.HlipConfig(0.62, 0.33))
OBS = dtcbf.CircleObstacle((1.5, 1.0), np.sqrt(2) - 0.5)
WIDE = footstep_qp.FootstepLimits(step_min=-50.0, step_max=50.0, width_min=0.0, width_max=50.0)


def _states(rng, n):
    return np.column_stack(
        [rng.uniform(-0.5, 2.5, (n, 2)), rng.normal(0, 0.03, (n, 2)), rng.normal(0.1, 0.1, (n, 2))]
    )


def _nominal(x):
    return hlip.velocity_tracking_step(x, np.array([0.1, 0.1]), A_AXIS, B_AXIS)


def _hbar_next_mean(x, u):
    """E[h_bar(x_{k+1}) | x_k] computed directly from the model, without the halfspace algebra."""
    p_next = (x @ A.T + u @ B.T)[..., hlip.P]
    e = OBS.normal(x[..., hlip.P])
    return np.einsum("...i,...i->...", e, p_next - OBS.rho) - OBS.radius


def test_signed_distance_and_obstacle_checks():
    np.testing.assert_allclose(OBS.signed_distance(np.zeros(2)), 0.88856, atol=1e-5)
    np.testing.assert_allclose(
        OBS.signed_distance(np.array([[1.5, 1.0], [1.5, 3.0]])), [-OBS.radius, 2 - OBS.radius]
    )
    np.testing.assert_allclose(
        OBS.normal(np.array([1.5, 1.0])), [1.0, 0.0]
    )  # defined at the centre
    with pytest.raises(ValueError, match="radius"):
        dtcbf.CircleObstacle((0.0, 0.0), -1.0)


def test_halfspace_is_the_expected_hbar_condition():
    """a^T u - b = E[h_bar(x_{k+1})] - alpha h(x_k) for arbitrary u: the affine form is exact."""
    rng = np.random.default_rng(0)
    x, u = _states(rng, 50), rng.normal(0, 0.3, (50, 2))
    a, b = dtcbf.dtcbf_halfspace(x, OBS, 0.9, A, B)
    lhs = np.einsum("ni,ni->n", a, u) - b
    rhs = _hbar_next_mean(x, u) - 0.9 * OBS.signed_distance(x[:, hlip.P])
    np.testing.assert_allclose(lhs, rhs, atol=1e-12)
    # h_bar(x_k) = h(x_k) since e is evaluated at p_k, and h_bar <= h (halfspace under the disk's
    # complement).
    p_next = (x @ A.T + u @ B.T)[:, hlip.P]
    hbar = np.einsum("ni,ni->n", OBS.normal(x[:, hlip.P]), p_next - OBS.rho) - OBS.radius
    assert np.all(hbar <= OBS.signed_distance(p_next) + 1e-12)


def test_projection_unchanged_when_safe_and_corrected_when_not():
    rng = np.random.default_rng(1)
    x = _states(rng, 2000)
    u_nom = _nominal(x)
    u, active = dtcbf.project_footstep(x, u_nom, OBS, 0.9, A, B)
    a, b = dtcbf.dtcbf_halfspace(x, OBS, 0.9, A, B)
    safe = np.einsum("ni,ni->n", a, u_nom) >= b
    assert safe.any() and (~safe).any()
    np.testing.assert_array_equal(active, ~safe)
    np.testing.assert_array_equal(u[safe], u_nom[safe])
    np.testing.assert_allclose(
        np.einsum("ni,ni->n", a, u)[~safe], b[~safe], atol=1e-12
    )  # on the boundary


@settings(max_examples=200, deadline=None)
@given(
    px=st.floats(-1.0, 4.0),
    py=st.floats(-1.0, 4.0),
    c=st.floats(-0.1, 0.1),
    v=st.floats(-0.5, 0.5),
    alpha=st.floats(0.01, 1.0),
    ux=st.floats(-1.0, 1.0),
    uy=st.floats(-1.0, 1.0),
    probe=st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)),
)
def test_projection_property(px, py, c, v, alpha, ux, uy, probe):
    """Filtered u satisfies the halfspace and is its Euclidean projection: (u_nom - u)^T (w - u) <=
    0."""
    x = np.array([px, py, c, -c, v, 0.5 * v])
    if np.hypot(px - 1.5, py - 1.0) < 1e-6:
        return
    u_nom = np.array([ux, uy])
    a, b = dtcbf.dtcbf_halfspace(x, OBS, alpha, A, B)
    u, active = dtcbf.project_footstep(x, u_nom, OBS, alpha, A, B)
    scale = 1.0 + abs(b) + np.abs(a).sum()
    assert a @ u >= b - 1e-9 * scale
    w = np.asarray(probe)
    if a @ w < b:  # move the probe into the halfspace
        w = w + a * (b - a @ w) / (a @ a)
    assert (u_nom - u) @ (w - u) <= 1e-9 * (1 + np.abs(w).sum())
    if not active:
        np.testing.assert_array_equal(u, u_nom)


def test_qp_matches_closed_form_when_limits_inactive():
    """Heading 0, huge box on both sides of the lateral sign: pick the stance that admits the
    projection."""
    rng = np.random.default_rng(3)
    x = _states(rng, 300)
    u_nom = _nominal(x) + rng.normal(0, 0.1, (300, 2))
    closed, active = dtcbf.project_footstep(x, u_nom, OBS, 0.9, A, B)
    assert active.sum() > 50
    f = footstep_qp.FootstepFilter(OBS, A, B, limits=WIDE)
    for i in range(300):
        stance = "right" if closed[i, 1] >= 0 else "left"
        if not (u_nom[i, 1] >= 0) == (stance == "right"):
            continue  # the nominal itself violates the lateral sign; the limits would bind
        res = f(x[i], u_nom[i], 0.9, heading=0.0, stance=stance)
        np.testing.assert_allclose(res.u, closed[i], atol=1e-6)
        assert res.slack == 0.0 and res.active == bool(active[i])


def test_unchanged_when_safe_and_within_limits():
    x = np.array([0.0, 0.0, 0.0165, 0.0165, 0.0378, 0.0378])
    u_nom = _nominal(x)
    heading = np.arctan2(u_nom[1], u_nom[0])  # step straight ahead: lateral component 0
    lim = footstep_qp.FootstepLimits(width_min=0.0)
    res = footstep_qp.FootstepFilter(OBS, A, B, limits=lim)(x, u_nom, 0.9, heading, "right")
    assert not res.active and res.slack == 0.0
    np.testing.assert_allclose(res.u, u_nom, atol=1e-7)


def test_limits_respected_and_dtcbf_holds_with_limits():
    rng = np.random.default_rng(4)
    lim = footstep_qp.FootstepLimits(step_min=-0.3, step_max=0.3, width_min=0.05, width_max=0.4)
    fe = footstep_qp.FootstepFilter(OBS, A, B, limits=lim)
    x = _states(rng, 400)
    u_nom = _nominal(x)
    n_slack = 0
    for i in range(400):
        heading, stance = rng.uniform(-np.pi, np.pi), ("left", "right")[i % 2]
        re = fe(x[i], u_nom[i], 0.9, heading, stance)
        c, s = np.cos(heading), np.sin(heading)
        w = np.array([[c, s], [-s, c]]) @ re.u
        lat_lo, lat_hi = lim.lateral_range(stance)
        assert (
            lim.step_min - 1e-12 <= w[0] <= lim.step_max + 1e-12
            and lat_lo - 1e-12 <= w[1] <= lat_hi + 1e-12
        )
        a, b = fe.halfspace(x[i], 0.9)
        assert a @ re.u >= b - re.slack - 1e-12
        n_slack += re.slack > 0
    assert n_slack > 0  # some random problems are infeasible within the limits


def test_exact_solver_is_optimal_against_brute_force():
    """Minimal distance among feasible grid points of the rotated box never beats the exact
    solution."""
    rng = np.random.default_rng(5)
    lim = footstep_qp.FootstepLimits(step_min=-0.3, step_max=0.3, width_min=0.05, width_max=0.4)
    grid = np.stack(
        np.meshgrid(np.linspace(-0.3, 0.3, 121), np.linspace(0.05, 0.4, 71)), -1
    ).reshape(-1, 2)
    for _ in range(40):
        hs = dtcbf.Halfspace(rng.normal(size=2), rng.normal(0, 0.2))
        u_nom, heading = rng.normal(0, 0.3, 2), rng.uniform(-np.pi, np.pi)
        qp = footstep_qp.footstep_qp(hs, u_nom, heading, "right", lim)
        u = footstep_qp.solve_footstep_exact(qp)
        c, s = np.cos(heading), np.sin(heading)
        pts = grid @ np.array([[c, s], [-s, c]])  # heading frame -> global
        ok = pts @ hs.a >= qp.l[0] - 1e-12
        if qp.slack > 0:
            assert hs.a @ u == pytest.approx(qp.l[0], abs=1e-9)
            assert np.all(pts @ hs.a <= qp.l[0] + 1e-9)  # slack is the exact shortfall
        if ok.any():
            assert (
                np.linalg.norm(u - u_nom) <= np.min(np.linalg.norm(pts[ok] - u_nom, axis=1)) + 1e-9
            )


def test_slack_reported_when_infeasible():
    """Walking straight at the obstacle with tiny steps allowed: the DTCBF row cannot be met."""
    x = np.array([0.55, 1.0, 0.0, 0.0, 0.6, 0.0])  # 0.036 m from the disk, 0.6 m/s towards it
    lim = footstep_qp.FootstepLimits(step_min=-0.02, step_max=0.02, width_min=0.0, width_max=0.02)
    res = footstep_qp.FootstepFilter(OBS, A, B, limits=lim)(x, _nominal(x), 0.9, 0.0, "right")
    a, b = dtcbf.dtcbf_halfspace(x, OBS, 0.9, A, B)
    assert res.slack > 0.01
    assert a @ res.u == pytest.approx(b - res.slack, abs=1e-9)
    with pytest.raises(ValueError, match="stances are"):
        lim.lateral_range("middle")


def test_exact_filter_repeats_problem_and_exact_solve_bit_for_bit():
    """The filter's scalar path (no QP arrays) gives the very numbers of problem() followed
    by solve_footstep_exact, and `active` means max |u - u_nom| > 1e-9."""
    rng = np.random.default_rng(11)
    lim = footstep_qp.FootstepLimits(step_min=-0.3, step_max=0.3, width_min=0.05, width_max=0.4)
    f = footstep_qp.FootstepFilter(OBS, A, B, limits=lim)
    x_all = _states(rng, 2000)
    for x in x_all:
        u_nom, alpha = _nominal(x) + rng.normal(0, 0.1, 2), rng.uniform(0.5, 1.0)
        heading, stance = rng.uniform(-np.pi, np.pi), ("left", "right")[rng.integers(2)]
        res = f(x, u_nom, alpha, heading, stance)
        qp = f.problem(x, u_nom, alpha, heading, stance)
        u = footstep_qp.solve_footstep_exact(qp)
        assert np.array_equal(res.u, u) and res.slack == qp.slack
        assert res.active == bool(np.max(np.abs(u - u_nom)) > 1e-9)


DURATIONS = np.linspace(0.20, 0.33, 9)  # the timing adaptation's range: t_min to T_SSP
STEP_MODELS = [hlip.planar_matrices(hlip.HlipConfig(t_ssp=float(t)))[:2] for t in DURATIONS]


def test_timing_robust_filter_meets_every_duration_and_is_the_multi_row_qp_optimum():
    """Against the QP with one DTCBF row per duration, brute force on a grid of the footstep box."""
    rng = np.random.default_rng(11)
    lim = footstep_qp.FootstepLimits(step_min=-0.3, step_max=0.3, width_min=0.05, width_max=0.4)
    robust = footstep_qp.FootstepFilter(OBS, A, B, limits=lim, step_models=STEP_MODELS)
    grid = np.stack(
        np.meshgrid(np.linspace(-0.3, 0.3, 241), np.linspace(0.05, 0.4, 141)), -1
    ).reshape(-1, 2)
    checked = 0
    for x in _states(rng, 300):
        u_nom, alpha = _nominal(x), rng.uniform(0.9, 1.0)
        res = robust(x, u_nom, alpha, 0.0, "right")
        rows = [dtcbf.dtcbf_halfspace(x, OBS, alpha, a, b) for a, b in STEP_MODELS]
        if res.slack > 0:
            continue
        for a, b in rows:  # each duration's own condition, in its own scale
            assert a @ res.u >= b - 1e-9
        feasible = np.all([grid @ a >= b - 1e-12 for a, b in rows], axis=0)
        if feasible.any():  # no feasible grid point is nearer the nominal step
            assert (
                np.linalg.norm(res.u - u_nom)
                <= np.min(np.linalg.norm(grid[feasible] - u_nom, axis=1)) + 1e-9
            )
            checked += 1
    assert checked > 100


def test_timing_robust_rows_contain_the_nominal_one_and_bad_models_are_refused():
    rng = np.random.default_rng(12)
    plain = footstep_qp.FootstepFilter(OBS, A, B)
    robust = footstep_qp.FootstepFilter(OBS, A, B, step_models=STEP_MODELS)
    for x in _states(rng, 50):
        a0, b0 = plain.halfspace(x, 0.99)
        a1, b1 = robust.halfspace(x, 0.99)
        assert np.array_equal(a0, a1) and b1 >= b0  # same row direction, never looser
    bad_a, bad_b = A.copy(), B.copy()
    bad_b[0, 1] = 0.1  # B[P] no longer a multiple of the identity
    with pytest.raises(ValueError, match="multiple of the identity"):
        footstep_qp.FootstepFilter(OBS, A, B, step_models=[(bad_a, bad_b)])
