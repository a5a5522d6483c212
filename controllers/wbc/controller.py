"""Whole-body control tick: task references -> named tasks -> stacked objective -> QP -> torques.

The tasks (:mod:`controllers.wbc.tasks`), in row order: COM (3 rows), torso orientation (3), swing
foot (6, single support only), posture (one per joint). Single support solves the reduced
(equality-eliminated) QP of :mod:`controllers.wbc.reduced`, double support the full QP of
:mod:`controllers.wbc.qp`, each with its own OSQP problem (:mod:`controllers.wbc.solver`).
"""

from __future__ import annotations

import types
from typing import NamedTuple

import mujoco
import numpy as np

from controllers.robot import RobotModel
from controllers.wbc._task_kernel import foot_acceleration, joint_acc_bounds
from controllers.wbc.gains import WbcGains, pd
from controllers.wbc.qp import Contact, QpBuilder
from controllers.wbc.reduced import ReducedQpBuilder
from controllers.wbc.solver import WholeBodyQP
from controllers.wbc.tasks import (
    ComTask,
    FootTask,
    Objective,
    OrientationTask,
    PostureTask,
    TaskStack,
)
from controllers.wbc.tasks.task import site_jacobians


class Reference(NamedTuple):
    """A point of a reference path (the start-up COM path)."""

    pos: np.ndarray  # (3,) m
    vel: np.ndarray  # (3,) m/s
    acc: np.ndarray  # (3,) m/s^2


def yaw_frame(yaw: float) -> np.ndarray:
    """Upright frame (3, 3) with heading ``yaw``."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class WholeBodyController:
    """Turns task references into torques through the whole-body QP (one OSQP problem per foot
    count).

    Args:
      robot: the robot's ids and queries.
      gains: task gains and weights.
      q_nominal: (nu,) posture the regularization pulls toward, rad.
      sole: centre-of-pressure rectangle ``dict(x_front, x_back, y_half)`` in m.
    """

    def __init__(self, robot: RobotModel, gains: WbcGains, q_nominal: np.ndarray, sole: dict):
        self.robot, self.gains, self.sole = robot, gains, sole
        self.q_nominal = np.asarray(q_nominal, dtype=float)
        nv, nu = robot.nv, len(robot.act_dofs)
        limits = (robot.act_dofs, robot.tau_lo, robot.tau_hi, gains.mu)
        # Single support uses the reduced (equality-eliminated) QP; double support the full one.
        self._builders = {1: ReducedQpBuilder(nv, *limits), 2: QpBuilder(nv, 2, *limits)}
        self._solvers = {n: WholeBodyQP(b) for n, b in self._builders.items()}
        sizes = [("com", ComTask.size), ("torso", OrientationTask.size), ("swing", FootTask.size)]
        self._stack = TaskStack(nv, [*sizes, ("posture", nu)])
        stack, model = self._stack, robot.model
        self._com = ComTask(stack["com"], *pd(gains.wn_com))
        self._torso = OrientationTask(
            stack["torso"], model, robot.torso_site, *pd(gains.wn_torso), gains.w_torso
        )
        self._swing = FootTask(stack["swing"], model, *pd(gains.wn_swing), gains.w_swing)
        self._posture = PostureTask(
            stack["posture"], robot.act_dofs, *pd(gains.wn_posture), gains.w_posture
        )
        self._objective: Objective | None = None
        self._foot_jacs = {side: np.zeros((6, nv)) for side in robot.feet}
        self._foot_jdots = {side: np.zeros((6, nv)) for side in robot.feet}
        self._foot_accs = {side: np.zeros(6) for side in robot.feet}
        self._yaw, self._rot_des = 0.0, yaw_frame(0.0)
        self._acc_lo, self._acc_hi = np.zeros(nv - 6), np.zeros(nv - 6)
        self._contact_data, self._contacts = None, {}  # Contact per (side, hold_cop), one MjData
        self._last_contacts: list[Contact] = []
        self.failures = 0
        self.last_status = ""
        self._tau_prev: np.ndarray | None = None
        # Soft joint limits in dof order (z = qdd[6:]).
        model = robot.model
        dof_joint = model.dof_jntid[6:]
        self._q_adr = model.jnt_qposadr[dof_joint]
        if np.array_equal(
            self._q_adr, np.arange(self._q_adr[0], self._q_adr[0] + len(self._q_adr))
        ):
            self._q_adr = slice(int(self._q_adr[0]), int(self._q_adr[0]) + len(self._q_adr))
        self._q_lo = model.jnt_range[dof_joint, 0] + gains.limit_margin
        self._q_hi = model.jnt_range[dof_joint, 1] - gains.limit_margin
        for j, jid in enumerate(dof_joint):
            if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, jid).endswith("knee"):
                self._q_lo[j] = max(self._q_lo[j], gains.knee_min)

    def torques(
        self,
        data: mujoco.MjData,
        *,
        stance: tuple[str, ...],
        hold_cop: bool,
        com_jac: np.ndarray,
        com_bias: np.ndarray,
        com: np.ndarray,
        com_vel: np.ndarray,
        com_ref: np.ndarray,
        com_xy_weight: float,
        com_z_weight: float,
        yaw: float,
        swing: tuple[str, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Torques (nu,) for one tick.

        Args:
          data: plant state after the position and velocity stages.
          stance: sides of the feet in contact.
          hold_cop: hold the centre of pressure at the sole centre.
          com_jac, com_bias: COM Jacobian (3, nv) and ``Jdot qd`` (3,), m/s^2.
          com, com_vel: COM position (m) and velocity (m/s), (3,).
          com_ref: COM reference (3, 3) [pos; vel; acc] (in single support the walking controller
            passes the measured horizontal state with the LIP's acceleration: only the height is
            tracked).
          com_xy_weight, com_z_weight: weights of the horizontal COM rows and of the height row.
          yaw: heading, rad.
          swing: ``(side, reference (3, 3) [pos; vel; acc])`` of the swing foot; None (the
            default) in double support.
        """
        robot = self.robot
        if yaw != self._yaw:
            self._yaw, self._rot_des = yaw, yaw_frame(yaw)
        self._com.update(
            jacobian=com_jac,
            bias=com_bias,
            com=com,
            com_vel=com_vel,
            reference=np.asarray(com_ref),
            w_xy=com_xy_weight,
            w_z=com_z_weight,
        )
        self._torso.update(data, rot_des=self._rot_des)
        if swing is None:
            self._swing.clear()
        else:
            side, ref = swing
            self._swing.update(
                data, site=robot.feet[side].site, reference=np.asarray(ref), rot_des=self._rot_des
            )
        self._posture.update(
            q=robot.joint_positions(data),
            qd=robot.joint_velocities(data),
            q_nominal=self.q_nominal,
        )
        self._objective = self._stack.objective()
        return self._solve(data, self._stance_contacts(data, stance, hold_cop))

    @property
    def objective(self) -> Objective | None:
        """The stacked objective of the last tick (None before the first; read only)."""
        return self._objective

    @property
    def contacts(self) -> list[Contact]:
        """The feet in contact in the last tick's QP."""
        return list(self._last_contacts)

    @property
    def builders(self) -> types.MappingProxyType:
        """QP builder per number of feet in contact (1: reduced, 2: full)."""
        return types.MappingProxyType(self._builders)

    @property
    def solvers(self) -> types.MappingProxyType:
        """OSQP problem per number of feet in contact."""
        return types.MappingProxyType(self._solvers)

    def _stance_contacts(self, data, stance, hold_cop: bool) -> list[Contact]:
        """Each stance foot's :class:`Contact`, with this tick's Jacobian and sole acceleration."""
        robot, g, qvel = self.robot, self.gains, data.qvel
        if data is not self._contact_data:  # the Contacts hold views into this data's site frames
            self._contact_data, self._contacts = data, {}
        contacts = []
        for side in stance:
            site = robot.feet[side].site
            fj, fjd, facc = self._foot_jacs[side], self._foot_jdots[side], self._foot_accs[side]
            site_jacobians(robot.model, data, site, fj[:3], fj[3:], fjd[:3], fjd[3:])
            foot_acceleration(qvel, fj, fjd, g.foot_drift_damping, facc)
            contact = self._contacts.get((side, hold_cop))
            if contact is None:  # made once: its arrays are the buffers above and a view of xmat
                contact = self._contacts[side, hold_cop] = Contact(
                    fj, facc, data.site_xmat[site].reshape(3, 3), hold_cop, **self.sole
                )
            contacts.append(contact)
        self._last_contacts = contacts
        return contacts

    def _joint_acc_bounds(self, data) -> tuple[np.ndarray, np.ndarray]:
        """Accelerations that stop each joint before its soft limit within the horizon."""
        joint_acc_bounds(
            data.qpos[self._q_adr],
            data.qvel[6:],
            self._q_lo,
            self._q_hi,
            self.gains.limit_horizon,
            self._acc_lo,
            self._acc_hi,
        )
        return self._acc_lo, self._acc_hi

    def snapshot(self) -> dict:
        """Counters, last torques and each OSQP problem's warm start."""
        return dict(
            q_nominal=self.q_nominal.copy(),
            failures=self.failures,
            last_status=self.last_status,
            tau_prev=None if self._tau_prev is None else self._tau_prev.copy(),
            warm={n: s.warm_state() for n, s in self._solvers.items()},
        )

    def restore(self, state: dict) -> None:
        self.failures, self.last_status = state["failures"], state["last_status"]
        self._tau_prev = None if state["tau_prev"] is None else state["tau_prev"].copy()
        for n, warm in state["warm"].items():
            self._solvers[n].set_warm_state(warm)

    def _solve(self, data, contacts) -> np.ndarray:
        robot = self.robot
        builder, solver = self._builders[len(contacts)], self._solvers[len(contacts)]
        mass, bias = robot.mass_matrix(data), robot.bias(data)
        if len(contacts) == 1:
            problem = builder.build(
                mass=mass,
                bias=bias,
                objective=self._objective,
                contacts=contacts,
                joint_acc_bounds=self._joint_acc_bounds(data),
            )
        else:
            problem = builder.build(
                mass=mass, bias=bias, objective=self._objective, contacts=contacts
            )
        x, status, _ = solver.solve(problem)
        self.last_status = status
        if status not in ("solved", "solved inaccurate") and self._tau_prev is not None:
            self.failures += 1  # keep the last good torques for this tick
            return self._tau_prev
        tau = builder.torques(x, mass, bias)  # a fresh array: clipped in place
        np.minimum(np.maximum(tau, robot.tau_lo, out=tau), robot.tau_hi, out=tau)
        self._tau_prev = tau
        return tau
