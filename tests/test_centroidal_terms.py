"""experiments.centroidal_terms: the LIP's response to a piecewise-constant forcing and its
two-pivot flow against numerical integration, the forcing's split on trajectories integrated under
one departure from the LIP at a time, the contact wrench against statics, and (slow) the account
on a re-walked quick study."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from experiments import centroidal_terms as ct
from experiments import timing_aware_study
from experiments.rewalk import load_cell
from tests.quick_study import quick_study

LAM, G, M = 3.98, 9.81, 30.0
Z0 = G / LAM**2


def _integrate(rhs, y0, t):
    sol = solve_ivp(rhs, (t[0], t[-1]), y0, t_eval=t, rtol=1e-12, atol=1e-13, max_step=1e-3)
    return sol.y.T


def test_response_is_the_integrated_lip_offset():
    rng = np.random.default_rng(0)
    edges = np.sort(np.r_[0.0, rng.uniform(0.0, 0.4, 7), 0.4])
    forcing = rng.normal(size=(len(edges) - 1, 2))
    tau = 0.17

    def rhs(t, y):
        k = min(np.searchsorted(edges, t, side="right") - 1, len(forcing) - 1)
        return np.r_[y[2:], LAM**2 * y[:2] + forcing[k]]

    e = _integrate(rhs, np.zeros(4), np.array([0.0, 0.4]))[-1]
    expected = e[:2] * np.cosh(LAM * tau) + e[2:] * np.sinh(LAM * tau) / LAM
    got = ct.response(forcing, edges[:-1], edges[1:], 0.4, LAM, tau)
    np.testing.assert_allclose(got, expected, atol=1e-9)


def test_lip_state_is_the_integrated_two_pivot_flow_with_the_push():
    c0, v0 = np.array([0.02, -0.03]), np.array([0.35, 0.12])
    stance, landed = np.array([0.0, 0.0]), np.array([0.25, 0.1])
    t_touch, t_end = 0.13, 0.27
    push = (0.15, 0.2, np.array([2.0, -3.0]))  # after the touchdown, as in the walk

    def rhs(t, y):
        p = stance if t < t_touch else landed
        a = push[2] if push[0] <= t < push[1] else 0.0
        return np.r_[y[2:], LAM**2 * (y[:2] - p) + a]

    t = np.array([0.0, t_touch, push[0], push[1], t_end])
    y = np.r_[c0, v0]
    for a, b in zip(t[:-1], t[1:]):
        y = _integrate(rhs, y, np.array([a, b]))[-1]
    got = ct.lip_state(c0, v0, stance, t_touch, landed, push, t_end, LAM)
    np.testing.assert_allclose(np.concatenate(got), y, atol=1e-9)


def _log(cop, zc, fz, pivot, t_end=0.3, dt=0.01):
    """Ticks of a COM integrated under ``c'' = F_z / (m zc) (c - cop)`` (``cop``, ``zc``, ``fz``
    functions of time), the rows `forcing_parts` reads."""

    def rhs(t, y):
        return np.r_[y[2:], fz(t) / (M * zc(t)) * (y[:2] - cop(t))]

    t = np.arange(0.0, t_end + 1e-12, dt)
    y = _integrate(rhs, np.r_[pivot + [0.01, -0.02], 0.4, 0.15], t)
    rows = [(ti, yi[0], yi[1], zc(ti), yi[2], yi[3], fz(ti), *cop(ti), 0.0) for ti, yi in zip(t, y)]
    return np.array(rows)


def _split(which, dt):
    """The forcing's parts on a COM integrated under one departure from the LIP, on ticks of
    ``dt``: (the part named ``which`` minus the whole, the largest other part) over the whole's
    largest magnitude."""
    pivot = np.array([0.1, -0.05])
    offset = np.array([0.012, -0.008])
    cop = (lambda t: pivot + offset) if which == "cop" else (lambda t: pivot)
    zc = (lambda t: Z0 + 0.03) if which == "height" else (lambda t: Z0)
    fz = (lambda t: M * (G + 1.5 * np.sin(20 * t))) if which == "vertical" else (lambda t: M * G)
    log = _log(cop, zc, fz, pivot, dt=dt)
    piv = np.broadcast_to(pivot, (len(log) - 1, 2))
    parts = ct.forcing_parts(log, piv, np.zeros_like(piv), LAM, M, G)
    total, named = parts[:, 0], dict(zip(ct.PARTS, np.moveaxis(parts[:, 1:], 1, 0)))
    scale = np.abs(total).max()
    assert scale > 1e-3  # the departure is there
    own = np.abs(named[which] - total).max() / scale
    others = max(np.abs(p).max() for name, p in named.items() if name != which) / scale
    return own, others


@pytest.mark.parametrize("which", ["cop", "height", "vertical"])
def test_each_departure_from_the_lip_lands_in_its_own_part(which):
    # On the walk's 10 ms control ticks the midpoint rounding is below 1% of the forcing, and it
    # is rounding: a quarter of the tick divides it by about 16 (second order).
    own, others = _split(which, 0.01)
    assert own < 1e-2 and others < 1e-2
    fine_own, fine_others = _split(which, 0.0025)
    assert fine_own < max(own / 10, 1e-9) and fine_others < max(others / 10, 1e-9)


FLOORS = {  # a plane collides as geom1 with the corners, a box as geom2 (MuJoCo orders by type)
    "plane": '<geom name="floor" type="plane" size="1 1 0.1"/>',
    "box": '<geom name="floor" type="box" size="1 1 0.1" pos="0 0 -0.1"/>',
}


@pytest.mark.parametrize("floor", sorted(FLOORS))
def test_the_contact_wrench_of_a_resting_plate_is_its_weight_under_its_com(floor):
    import mujoco  # noqa: PLC0415

    corners = "".join(
        f'<geom name="c{i}" type="sphere" size="0.01" pos="{x} {y} 0" mass="0.05"/>'
        for i, (x, y) in enumerate([(0.1, 0.05), (0.1, -0.05), (-0.1, 0.05), (-0.1, -0.05)])
    )
    xml = f"""<mujoco><option timestep="0.002"/><worldbody>
      {FLOORS[floor]}
      <body pos="0 0 0.02"><freejoint/>{corners}
        <geom type="box" size="0.1 0.05 0.005" pos="0 0 0.01" mass="0.2"/>
        <geom type="sphere" size="0.01" pos="0.04 -0.02 0.03" mass="1.0" contype="0"
              conaffinity="0"/>
      </body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    for _ in range(1500):
        mujoco.mj_step(model, data)
    geoms = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"c{i}") for i in range(4)}
    corner_first = {data.contact[i].geom1 in geoms for i in range(data.ncon)}
    assert data.ncon >= 4 and corner_first == {floor == "box"}  # both of foot_wrench's branches
    fz, cop, height = ct.foot_wrench(model, data, geoms)
    mass = float(model.body_subtreemass[1])
    assert fz == pytest.approx(mass * 9.81, rel=1e-3)
    np.testing.assert_allclose(cop, data.subtree_com[1][:2], atol=1e-4)
    assert abs(height) < 2e-3  # the contacts at the floor
    assert ct.foot_wrench(model, data, set())[0] == 0.0


def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    from testbed.runner.cli import cli_main  # noqa: PLC0415

    with pytest.raises(SystemExit) as exc:
        cli_main(lambda: ct.main(["--cells", str(tmp_path), "--out", str(tmp_path / "o")]))
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: --cells") and "\n" not in err


@pytest.mark.slow
def test_the_account_explains_the_lip_error_of_a_rewalked_study(tmp_path_factory, tmp_path):
    out = quick_study(tmp_path_factory.mktemp("centroidal"), "aware_ontime")
    (cell,) = timing_aware_study.cells(out, "aware_ontime")
    _, config, recs, seed = load_cell(cell, "aware_ontime", 0, 2)
    rows = np.array([r for t in range(2) for r in ct.trial_rows(config, seed, t, recs[t])])
    assert len(rows) >= 8
    lip_error, forcing = rows[:, 4], rows[:, 5]
    assert np.corrcoef(lip_error, forcing)[0, 1] > 0.9  # measured accelerations vs exact LIP
    np.testing.assert_allclose(rows[:, 6:10].sum(axis=1), lip_error, atol=1e-12)
    res = tmp_path / "res"
    argv = ["--cells", str(cell), "--trials", "2", "--out", str(res)]
    assert ct.main(argv) == 0
    (row,) = list(csv.DictReader(open(res / "centroidal_terms.csv")))
    assert int(row["nominal_steps"]) + int(row["retimed_steps"]) == len(rows)
    assert (res / "centroidal_terms.png").stat().st_size > 0
    steps = list(csv.DictReader(open(res / "steps.csv")))
    assert len(steps) == len(rows)
    np.testing.assert_allclose(
        [float(s["residual_mm"]) for s in steps], 1e3 * rows[:, 3], rtol=1e-5, atol=1e-9
    )
    assert all(float(s["step_length_mm"]) > 0 for s in steps)
