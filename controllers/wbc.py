"""Whole-body control tick: task references -> stacked tasks -> QP -> actuator torques.

Tasks (rows of the stacked least-squares objective), each a critically damped PD on its error plus
the reference's feed-forward acceleration, minus ``Jdot qd``:

* COM (3 rows): height held at ``z0``; horizontally the LIP's own acceleration
  ``lam^2 (com - foot)`` in single support (no horizontal tracking: the pendulum is passive,
  footsteps steer it) or a reference trajectory in double support;
* torso orientation (3): upright, facing the heading;
* swing foot (6): position and orientation along the swing path (single support only);
* posture (12): a weak pull to the stand pose, which only resolves redundancy.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import mujoco
import numpy as np

from controllers._task_kernel import fill_tasks, foot_acceleration, joint_acc_bounds
from controllers.reduced_qp import ReducedQpBuilder
from controllers.robot import RobotModel
from controllers.wholebody import Contact, QpBuilder, WholeBodyQP


@dataclasses.dataclass(frozen=True)
class WbcGains:
    """Task natural frequencies (rad/s, critically damped) and weights.

    ``w_com_z_rescue`` (used in re-timed rescue steps) sits above ``w_swing``: in those fast steps
    the swing foot lags its path by 5-9 cm, and with the height weight below the swing weight (100
    vs 300) the QP bought swing tracking by straightening the stance knee, lifting the COM from 0.62
    to 0.78 m within two steps; the pendulum then no longer followed the LIP (0.3 m/s lateral
    residual in one step) and the robot fell where the reduced LIP under the same pushes recovered
    (1/50 falls at dmax 0.25 with 1000 everywhere against 7/50 with 100). Normal steps keep 100:
    1000 there costs sagittal fidelity in forward walking (RMS c 0.85 -> 1.15 cm at 0.3 m/s) and the
    ankle mode's velocity tracking (-0.043 m/s error).
    """

    wn_com: float = 12.0
    wn_torso: float = 20.0
    wn_swing: float = 25.0
    wn_posture: float = 8.0
    foot_drift_damping: float = 20.0  # 1/s, stance-foot velocity feedback in the no-slip rows
    w_com_xy: float = 30.0  # centre of pressure held: the pendulum's acceleration is only a guide
    w_com_xy_ankle: float = (
        3000.0  # centre of pressure free: the ankle makes the COM follow the LIP
    )
    w_com_z: float = 100.0
    w_com_z_rescue: float = 1000.0  # in re-timed steps: above the swing task (see the class note)
    w_torso: float = 30.0
    w_swing: float = 300.0
    w_posture: float = 0.001
    mu: float = 0.6  # friction pyramid coefficient in the QP (inner approximation of mu = 1)
    limit_margin: float = 0.05  # soft joint limits: the model's range shrunk by this, rad
    knee_min: float = 0.35  # soft lower knee limit: keeps the stance leg off its singularity, rad
    limit_horizon: float = 0.1  # joint-limit avoidance horizon, s


class Reference(NamedTuple):
    pos: np.ndarray  # (3,)
    vel: np.ndarray  # (3,)
    acc: np.ndarray  # (3,)


def _pd(wn: float) -> tuple[float, float]:
    return wn * wn, 2.0 * wn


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
        k = 3 + 3 + 6 + nu
        self._jac = np.zeros((k, nv))
        self._acc = np.zeros(k)
        self._w = np.zeros(k)
        self._jac[12 + np.arange(nu), robot.act_dofs] = 1.0  # posture rows select joint dofs
        self._foot_jacs = {side: np.zeros((6, nv)) for side in robot.feet}
        self._foot_jdots = {side: np.zeros((6, nv)) for side in robot.feet}
        self._foot_accs = {side: np.zeros(6) for side in robot.feet}
        self._torso_jac, self._torso_jdot = np.zeros((6, nv)), np.zeros((6, nv))
        self._swing_jac, self._swing_jdot = np.zeros((6, nv)), np.zeros((6, nv))
        self._com_gains = np.array([*_pd(gains.wn_com), gains.w_com_xy, gains.w_com_z])
        self._yaw, self._rot_des = 0.0, yaw_frame(0.0)
        self._torso_gains = np.array([*_pd(gains.wn_torso), gains.w_torso])
        self._swing_gains = np.array([*_pd(gains.wn_swing), gains.w_swing])
        self._posture_gains = np.array([*_pd(gains.wn_posture), gains.w_posture])
        self._zero3, self._eye3, self._zero33 = np.zeros(3), np.eye(3), np.zeros((3, 3))
        self._acc_lo, self._acc_hi = np.zeros(nv - 6), np.zeros(nv - 6)
        self._contact_data, self._contacts = (
            None,
            {},
        )  # Contact per (side, hold_cop), for one MjData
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
        stance: list[str],
        hold_cop: bool,
        com_jac: np.ndarray,
        com_bias: np.ndarray,
        com: np.ndarray,
        com_vel: np.ndarray,
        com_ref: Reference | None,
        com_xy_weight: float,
        swing: tuple[str, Reference] | None,
        yaw: float,
        com_z_weight: float | None = None,
    ) -> np.ndarray:
        """Torques (nu,) for one tick.

        Args:
          data: plant state after the position and velocity stages.
          stance: sides of the feet in contact.
          hold_cop: hold the centre of pressure at the sole centre.
          com_jac, com_bias: COM Jacobian (3, nv) and ``Jdot qd`` (3,).
          com, com_vel: COM position and velocity (3,).
          com_ref: COM reference (3, 3) [pos; vel; acc] (in single support the walking controller
            passes the measured horizontal state with the LIP's acceleration: only the height is
            tracked).
          com_xy_weight: weight of the horizontal COM rows.
          com_z_weight: weight of the COM height row (None: ``gains.w_com_z``).
          swing: ``(side, reference)`` of the swing foot, or None in double support.
          yaw: heading, rad.
        """
        g, robot = self.gains, self.robot
        qvel = data.qvel
        torso = robot.torso_site
        self._site_jacobians(data, torso, self._torso_jac, self._torso_jdot, rotation_only=True)
        has_swing = swing is not None
        if has_swing:
            side, ref = swing
            site = robot.feet[side].site
            self._site_jacobians(data, site, self._swing_jac, self._swing_jdot)
            swing_pos, swing_rot, ref_swing = (
                data.site_xpos[site],
                data.site_xmat[site],
                np.asarray(ref),
            )
        else:
            swing_pos, swing_rot, ref_swing = self._zero3, self._eye3.reshape(-1), self._zero33
        self._com_gains[2] = com_xy_weight
        self._com_gains[3] = g.w_com_z if com_z_weight is None else com_z_weight
        if yaw != self._yaw:
            self._yaw, self._rot_des = yaw, yaw_frame(yaw)
        fill_tasks(
            qvel,
            com_jac,
            com,
            com_vel,
            np.asarray(com_ref),
            com_bias,
            self._com_gains,
            self._torso_jac,
            self._torso_jdot,
            data.site_xmat[torso].reshape(3, 3),
            self._rot_des,
            self._torso_gains,
            has_swing,
            self._swing_jac,
            self._swing_jdot,
            swing_pos,
            swing_rot.reshape(3, 3),
            ref_swing,
            self._swing_gains,
            robot.joint_positions(data),
            robot.joint_velocities(data),
            self.q_nominal,
            self._posture_gains,
            self._jac,
            self._acc,
            self._w,
        )
        if data is not self._contact_data:  # the Contacts hold views into this data's site frames
            self._contact_data, self._contacts = data, {}
        contacts = []
        for side in stance:
            site = robot.feet[side].site
            fj, fjd, facc = self._foot_jacs[side], self._foot_jdots[side], self._foot_accs[side]
            self._site_jacobians(data, site, fj, fjd)
            foot_acceleration(qvel, fj, fjd, g.foot_drift_damping, facc)
            contact = self._contacts.get((side, hold_cop))
            if (
                contact is None
            ):  # made once: its arrays are the buffers above and a view of site_xmat
                contact = self._contacts[side, hold_cop] = Contact(
                    fj, facc, data.site_xmat[site].reshape(3, 3), hold_cop, **self.sole
                )
            contacts.append(contact)
        self._last_contacts = contacts  # kept for inspection (tests rebuild the tick's QP)
        return self._solve(data, contacts)

    def _site_jacobians(
        self, data, site: int, jac: np.ndarray, jdot: np.ndarray, rotation_only: bool = False
    ) -> None:
        """A site's 6-D Jacobian and its time derivative, into (6, nv) buffers (``rotation_only``:
        the rotational rows 3-5 only, the translational rows are left as they are; the torso task
        needs no more)."""
        m = self.robot.model
        jacp, jdotp = (None, None) if rotation_only else (jac[:3], jdot[:3])
        mujoco.mj_jacSite(m, data, jacp, jac[3:], site)
        mujoco.mj_jacDot(m, data, jdotp, jdot[3:], data.site_xpos[site], m.site_bodyid[site])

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
        bounds = self._joint_acc_bounds(data) if len(contacts) == 1 else None
        args = (mass, bias, self._jac, self._acc, self._w, contacts)
        problem = (
            builder.build(*args, joint_acc_bounds=bounds)
            if bounds is not None
            else builder.build(*args)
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
