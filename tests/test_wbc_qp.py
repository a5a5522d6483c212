"""The whole-body QP against ground truth: MuJoCo's own dynamics, the full QP, and its
constraints."""

import mujoco
import numpy as np
import pytest

import models
from controllers.wbc import Objective, QpBuilder, QpProblem, ReducedQpBuilder, WholeBodyQP
from models import load_biped
from testbed.sim.walk import Walker, WalkSpec


@pytest.fixture(scope="module")
def single_support():
    """A walk paused mid-step: (model, data, controller) with its last QP still in the solvers."""
    model = load_biped()
    walker = Walker(model, WalkSpec(v_des=(0.2, 0.1), seconds=5.0), np.random.default_rng(0))
    walker.run_until(3)
    for _ in range(20):  # into the single-support phase of the next step
        walker.plant.step(walker.controller)
    return model, walker


def _capture(model, walker, hold_cop=True):
    """Rebuild the controller's current single-support QP with both builders."""
    ctrl = walker.controller
    data = walker.plant.data
    mujoco.mj_forward(model, data)
    wbc = ctrl.wbc
    robot = ctrl.robot
    wbc.torques(
        data,
        stance=(ctrl.stance,),
        hold_cop=hold_cop,
        com_jac=robot.com_jacobian(data),
        com_bias=np.zeros(3),
        com=robot.com(data)[0],
        com_vel=robot.com_jacobian(data) @ data.qvel,
        com_ref=np.array([robot.com(data)[0], np.zeros(3), np.zeros(3)]),
        com_xy_weight=30.0,
        com_z_weight=wbc.gains.w_com_z,
        yaw=0.0,
        swing=(ctrl.swing, ctrl.swing_reference(data)),
    )
    contacts = wbc.contacts[:1]
    mass, bias = robot.mass_matrix(data).copy(), robot.bias(data).copy()
    objective = Objective(*(a.copy() for a in wbc.objective))
    return data, robot, mass, bias, objective, contacts


def _solve_tight(builder, problem):
    solver = WholeBodyQP(builder, eps=1e-10, max_iter=200000)
    x, status, _ = solver.solve(QpProblem(*(a.copy() for a in problem)))
    assert status == "solved"
    return x


def test_reduced_qp_equals_full_qp(single_support):
    model, walker = single_support
    data, robot, mass, bias, objective, contacts = _capture(model, walker)
    limits = (robot.act_dofs, robot.tau_lo, robot.tau_hi, 0.6)
    problem = dict(mass=mass, bias=bias, objective=objective, contacts=contacts)
    full = QpBuilder(model.nv, 1, *limits)
    x_full = _solve_tight(full, full.build(**problem))
    reduced = ReducedQpBuilder(model.nv, *limits)
    z = _solve_tight(reduced, reduced.build(**problem))
    np.testing.assert_allclose(reduced.qdd(z), x_full[: model.nv], atol=1e-5)
    np.testing.assert_allclose(reduced.wrench(z), x_full[model.nv :], atol=1e-4)
    np.testing.assert_allclose(reduced.torques(z), full.torques(x_full, mass, bias), atol=1e-4)


def test_qp_torques_reproduce_its_accelerations_through_mujoco(single_support):
    """Apply the QP's torques and its ground wrench (as an external force, contacts off): MuJoCo's
    forward dynamics gives back the QP's accelerations."""
    model, walker = single_support
    data, robot, mass, bias, objective, contacts = _capture(model, walker)
    reduced = ReducedQpBuilder(model.nv, robot.act_dofs, robot.tau_lo, robot.tau_hi, 0.6)
    problem = dict(mass=mass, bias=bias, objective=objective, contacts=contacts)
    z = _solve_tight(reduced, reduced.build(**problem))
    qdd, wrench, tau = reduced.qdd(z), reduced.wrench(z), reduced.torques(z)
    free = mujoco.MjModel.from_xml_string(_xml_without_contacts())
    d2 = mujoco.MjData(free)
    d2.qpos[:], d2.qvel[:] = data.qpos, data.qvel
    d2.ctrl[:] = 0.0
    d2.ctrl[robot.actuators] = tau
    site = robot.feet[walker.controller.stance].site
    body = free.site_bodyid[site]
    mujoco.mj_kinematics(free, d2)
    mujoco.mj_comPos(free, d2)
    # xfrc_applied acts at the body's COM: move the sole-centre wrench there.
    arm = d2.site_xpos[site] - d2.xipos[body]
    d2.xfrc_applied[body, :3] = wrench[:3]
    d2.xfrc_applied[body, 3:] = wrench[3:] + np.cross(arm, wrench[:3])
    mujoco.mj_forward(free, d2)
    np.testing.assert_allclose(d2.qacc, qdd, atol=1e-6 * max(1.0, np.abs(qdd).max()))


def _xml_without_contacts() -> str:
    spec = mujoco.MjSpec.from_file(models.BIPED_XML)
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return spec.to_xml()


def test_constraints_hold_along_a_walk():
    """Every QP solution of a pushed walk respects the friction pyramid, the centre of pressure at
    the sole centre, the torsion and torque limits; MuJoCo's contact forces lie in its friction
    cone."""
    model = load_biped()
    walker = Walker(
        model, WalkSpec(v_des=(0.1, 0.1), seconds=3.0, dmax=0.1), np.random.default_rng(3)
    )
    wbc_solutions = []
    ctrl = walker.controller
    walker.run_until(1)
    builder, solver = ctrl.wbc.builders[1], ctrl.wbc.solvers[1]
    original = solver.solve

    def spy(problem):
        out = original(problem)
        wbc_solutions.append(
            (
                builder.wrench(out[0]),
                builder.torques(out[0]),
                builder.A @ out[0] - builder.l,
                builder.u - builder.A @ out[0],
            )
        )
        return out

    solver.solve = spy
    cone_ok = []
    for _ in range(int(2.0 / walker.plant.dt)):
        walker.plant.step(ctrl)
        d = walker.plant.data
        for i in range(d.ncon):
            f = np.zeros(6)
            mujoco.mj_contactForce(model, d, i, f)
            friction = model.geom_friction[d.contact[i].geom1, 0]
            cone_ok.append(np.hypot(f[1], f[2]) <= friction * f[0] * (1 + 1e-6) + 1e-9)
    assert walker.plant.outcome is None
    assert len(wbc_solutions) > 100 and all(cone_ok)
    for wrench, tau, slack_lo, slack_hi in wbc_solutions:
        fz = wrench[2]
        assert fz > 0
        assert (
            abs(wrench[0]) <= 0.6 * fz * 1.001 + 1e-3 and abs(wrench[1]) <= 0.6 * fz * 1.001 + 1e-3
        )
        assert abs(wrench[3]) <= 1e-3 * fz and abs(wrench[4]) <= 1e-3 * fz  # CoP at the sole centre
        assert np.all(tau >= ctrl.robot.tau_lo - 1e-2) and np.all(tau <= ctrl.robot.tau_hi + 1e-2)
        assert slack_lo.min() >= -1e-2 and slack_hi.min() >= -1e-2
    assert walker.plant.audit.max_ctrl_ratio <= 1.0 + 1e-12
