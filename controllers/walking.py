"""HLIP walking controller: stepping planner + DTCBF footstep filter + whole-body QP.

The controller reads the plant's state (``MjData`` after ``mj_step1``) and returns actuator torques; it
never steps the simulation. A walk starts with a short double-support phase that shifts the COM onto the
HLIP orbit's post-impact velocity, then alternates single-support steps of planned duration ``T_SSP``:

* every tick the stepping planner predicts the pre-impact state and proposes a footstep, which passes
  through the optional footstep filter (the DTCBF), until the footstep is frozen late in the swing;
* the swing foot follows a smooth path to that footstep; touchdown is detected by contact (early contact
  after half the swing is accepted; a late foot keeps descending slowly), and at touchdown the stance
  switches and a :class:`StepEvent` records the step-to-step data;
* the whole-body QP tracks COM height, torso orientation, the swing foot and a posture, with the stance
  foot fixed, its centre of pressure held at the sole centre (``hold_cop``) so the robot behaves like the
  HLIP's point foot, friction cones and torque limits.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, NamedTuple

import mujoco
import numpy as np

from controllers import hlip
from controllers.robot import RobotModel
from controllers.stepping import GaitConfig, StepPlanner, heading_rotation
from controllers.swing import swing_reference
from controllers.wholebody import Contact, Task, WholeBodyQP, build_qp, torques_from


@dataclasses.dataclass(frozen=True)
class WalkConfig:
    gait: GaitConfig = GaitConfig()
    swing_height: float = 0.07  # apex clearance, m
    startup_time: float = 0.6  # initial double support, s
    freeze_phase: float = 0.85  # footstep frozen after this fraction of the swing
    touchdown_phase: float = 0.5  # earliest swing phase at which a contact counts as touchdown
    accel_limit: float = 0.25  # how fast the commanded velocity follows v_des, m/s^2
    velocity_integral_gain: float = 0.3  # per step; integral action on the step-average velocity error
    velocity_integral_limit: float = 0.15  # m/s
    touchdown_speed: float = 0.15  # downward swing-foot speed at the planned touchdown, m/s
    hold_cop: bool = True  # centre of pressure held at the sole centre (point-foot HLIP)
    mu: float = 0.6  # friction pyramid coefficient in the QP (inner approximation of mu = 1)
    # Task gains: natural frequency (rad/s) of the critically damped PD of each task.
    wn_com: float = 12.0
    wn_torso: float = 20.0
    wn_swing: float = 25.0
    wn_posture: float = 8.0
    foot_drift_damping: float = 20.0  # 1/s, stance-foot velocity feedback in the no-slip rows
    # Task weights.
    w_com_z: float = 100.0
    w_com_xy: float = 30.0
    w_torso: float = 30.0
    w_swing: float = 300.0
    w_posture: float = 0.001


class StepEvent(NamedTuple):
    """Step-to-step data recorded at touchdown k (the pre-impact instant)."""

    k: int
    time: float  # s
    stance: str  # side that was in stance before this impact
    x_pre: np.ndarray  # (6,) measured [p, c, v] relative to the old stance foot
    stance_xy: np.ndarray  # (2,) old stance sole centre
    landed_xy: np.ndarray  # (2,) new stance sole centre
    u_nom: np.ndarray  # (2,) last nominal footstep before the freeze
    u_cmd: np.ndarray  # (2,) commanded (filtered) footstep
    filter_active: bool
    filter_slack: float
    x_pre_planned: np.ndarray  # (6,) pre-impact state predicted when the footstep froze
    step_duration: float  # s


FootstepFilter = Callable[[np.ndarray, np.ndarray, float, str], tuple[np.ndarray, bool, float]]


def _pd(wn: float) -> tuple[float, float]:
    return wn * wn, 2.0 * wn


def _hermite(p0, v0, p1, v1, t, T):
    s = np.clip(t / T, 0.0, 1.0)
    h = np.array([2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2])
    dh = np.array([6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s]) / T
    ddh = np.array([12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2]) / T**2
    coef = np.stack([p0, v0 * T, p1, v1 * T])
    return h @ coef, dh @ coef, ddh @ coef


class WalkingController:
    """Torques for the biped from its measured state.

    Args:
      model: compiled model.
      config: walking parameters.
      v_des: desired walking velocity (2,), m/s, global frame (may be changed between ticks).
      footstep_filter: optional ``f(x_pre (6,), u_nom (2,), yaw, swing_side) -> (u, active, slack)``.
      prefix: name prefix of the robot in ``model``.
      first_stance: the foot that carries the first single-support step.
    """

    def __init__(self, model: mujoco.MjModel, config: WalkConfig = WalkConfig(), v_des=(0.0, 0.0),
                 footstep_filter: FootstepFilter | None = None, prefix: str = "", yaw: float = 0.0,
                 first_stance: str = "r"):
        self.config = config
        self.robot = RobotModel(model, prefix)
        self.planner = StepPlanner(config.gait)
        self.v_des = np.asarray(v_des, dtype=float)
        self.yaw = yaw
        self.footstep_filter = footstep_filter
        self.first_stance = first_stance
        nu = len(self.robot.act_dofs)
        self._qp = {1: WholeBodyQP(model.nv, 1, nu), 2: WholeBodyQP(model.nv, 2, nu)}
        corners = self.robot.feet["l"].corners_local
        # Centre-of-pressure rectangle: 90% of the corner polygon (margin for the contact spheres).
        self._sole = dict(x_front=0.9 * corners[:, 0].max(), x_back=-0.9 * corners[:, 0].min(),
                          y_half=0.9 * corners[:, 1].max())
        self.qp_failures = 0
        self.events: list[StepEvent] = []
        self._started = False
        self.phase, self.t_step = "startup", 0.0
        self.v_cmd = np.zeros(2)  # rate-limited velocity command, m/s
        self.v_int = np.zeros(2)  # integral correction of the step-average velocity error, m/s
        self._last_impact = None  # (time, COM xy) at the previous impact
        self._tau_prev = None
        self._jac_com_prev, self._jac_com_time = None, 0.0

    # --- state machine --------------------------------------------------------------------------
    def _start(self, data: mujoco.MjData) -> None:
        self._started = True
        self.phase = "startup"
        self.t0 = self._last_tick = data.time
        self.stance = self.first_stance
        com, _ = self.robot.com(data)
        self.com_start = com.copy()
        self.q_nominal = self.robot.joint_positions(data).copy()
        self.feet_start = {s: self.robot.foot_pose(data, s)[0] for s in "lr"}

    @property
    def swing(self) -> str:
        return "l" if self.stance == "r" else "r"

    def _begin_step(self, data: mujoco.MjData) -> None:
        self.phase = "single"
        self.t_step = data.time
        self.swing_start = self.robot.foot_pose(data, self.swing)[0]
        self.frozen = False
        self.u_nom = np.zeros(2)
        self.u_cmd = None
        self.filter_active, self.filter_slack = False, 0.0
        self.x_pre_planned = np.zeros(6)

    def __call__(self, data: mujoco.MjData) -> np.ndarray:
        if not self._started:
            self._start(data)
        robot, cfg = self.robot, self.config
        com, jac_com = robot.com(data)[0], robot.com_jacobian(data)
        com_vel = jac_com @ data.qvel
        # Jdot qd of the COM by a backward difference of its Jacobian (MuJoCo has no subtree jacDot).
        dt = data.time - self._jac_com_time if self._jac_com_prev is not None else 0.0
        self._com_bias = (jac_com - self._jac_com_prev) @ data.qvel / dt if dt > 0 else np.zeros(3)
        self._jac_com_prev, self._jac_com_time = jac_com, data.time
        if self.phase == "startup" and data.time - self.t0 >= cfg.startup_time:
            self._begin_step(data)
        if self.phase == "single":
            dt = data.time - self._last_tick
            step = np.clip(self.v_des - self.v_cmd, -cfg.accel_limit * dt, cfg.accel_limit * dt)
            self.v_cmd = self.v_cmd + step
        self._last_tick = data.time
        if self.phase == "single":
            self._update_footstep(data, com, com_vel)
            if self._touchdown(data):
                self._impact(data, com, com_vel)
        return self._whole_body(data, com, com_vel, jac_com)

    def _update_footstep(self, data, com, com_vel) -> None:
        cfg = self.config
        t_ssp = cfg.gait.hlip.t_ssp
        t_in = data.time - self.t_step
        if self.frozen:
            return
        stance_xy = self.robot.foot_pose(data, self.stance)[0][:2]
        plan = self.planner.plan(com[:2], com_vel[:2], stance_xy, t_ssp - t_in, self.swing,
                                 self.v_cmd + self.v_int, self.yaw)
        u = plan.u_nom
        active, slack = False, 0.0
        if self.footstep_filter is not None:
            u, active, slack = self.footstep_filter(plan.x_pre, plan.u_nom, self.yaw, self.swing)
        self.u_nom, self.u_cmd = plan.u_nom, np.asarray(u, dtype=float)
        self.filter_active, self.filter_slack = bool(active), float(slack)
        self.x_pre_planned = plan.x_pre
        self.target = np.array([stance_xy[0] + self.u_cmd[0], stance_xy[1] + self.u_cmd[1], 0.0])
        if t_in >= cfg.freeze_phase * t_ssp:
            self.frozen = True

    def _touchdown(self, data) -> bool:
        t_in = data.time - self.t_step
        early_ok = t_in >= self.config.touchdown_phase * self.config.gait.hlip.t_ssp
        return early_ok and self.robot.in_contact(data, self.swing)

    def _impact(self, data, com, com_vel) -> None:
        stance_xy = self.robot.foot_pose(data, self.stance)[0][:2]
        landed_xy = self.robot.foot_pose(data, self.swing)[0][:2]
        x_pre = np.concatenate([com[:2], com[:2] - stance_xy, com_vel[:2]])
        self.events.append(StepEvent(len(self.events), data.time, self.stance, x_pre, stance_xy,
                                     landed_xy, self.u_nom.copy(), self.u_cmd.copy(), self.filter_active,
                                     self.filter_slack, self.x_pre_planned.copy(),
                                     data.time - self.t_step))
        self._integrate_velocity_error(data.time, com[:2])
        self.stance = self.swing
        self._begin_step(data)

    def _integrate_velocity_error(self, time: float, com_xy: np.ndarray) -> None:
        """Integral action on the step-average COM velocity (removes the full body's steady drift)."""
        cfg = self.config
        ramping = np.any(np.abs(self.v_des - self.v_cmd) > 1e-9)
        if self._last_impact is not None and not ramping:  # no integration while ramping: no windup
            t_prev, p_prev = self._last_impact
            v_step = (com_xy - p_prev) / max(time - t_prev, 1e-3)
            lim = cfg.velocity_integral_limit
            self.v_int = np.clip(self.v_int + cfg.velocity_integral_gain * (self.v_cmd - v_step), -lim, lim)
        self._last_impact = (time, com_xy.copy())

    # --- whole-body QP --------------------------------------------------------------------------
    def _whole_body(self, data, com, com_vel, jac_com) -> np.ndarray:
        robot, cfg = self.robot, self.config
        tasks = [self._com_task(data, com, com_vel, jac_com), self._torso_task(data),
                 self._posture_task(data)]
        if self.phase == "startup":
            feet = ["l", "r"]
        else:
            feet = [self.stance]
            tasks.append(self._swing_task(data))
        contacts = [self._contact(data, side, hold_cop=cfg.hold_cop and self.phase == "single")
                    for side in feet]
        mass, bias = robot.mass_matrix(data), robot.bias(data)
        problem = build_qp(mass, bias, robot.act_dofs, robot.tau_lo, robot.tau_hi, tasks, contacts,
                           cfg.mu)
        x, status, _ = self._qp[len(feet)].solve(problem)
        if status not in ("solved", "solved inaccurate") and self._tau_prev is not None:
            self.qp_failures += 1  # keep the last good torques for this tick
            return self._tau_prev
        tau = np.clip(torques_from(x, mass, bias, robot.act_dofs, contacts), robot.tau_lo, robot.tau_hi)
        self._tau_prev = tau
        return tau

    def _contact(self, data, side, hold_cop) -> Contact:
        robot = self.robot
        site = robot.feet[side].site
        jac = robot.site_jacobian(data, site)
        acc = -robot.site_jacobian_dot_qd(data, site) - self.config.foot_drift_damping * (jac @ data.qvel)
        rot = data.site_xmat[site].reshape(3, 3)
        return Contact(jac, acc, rot, hold_cop, **self._sole)

    def _com_task(self, data, com, com_vel, jac_com) -> Task:
        cfg = self.config
        kp, kd = _pd(cfg.wn_com)
        z0 = cfg.gait.hlip.z0
        if self.phase == "startup":
            t = data.time - self.t0
            mid = 0.5 * (self.feet_start["l"] + self.feet_start["r"])
            _, x2, _, _ = hlip.period2_orbit(0.0, cfg.gait.width, z0, cfg.gait.hlip.t_ssp)
            # End at the feet's midpoint moving toward the first stance foot at the orbit's speed.
            v_lat = x2[1] if self.first_stance == "r" else -x2[1]
            v_end = heading_rotation(self.yaw) @ np.array([0.0, v_lat])
            p0 = np.array([self.com_start[0], self.com_start[1], self.com_start[2]])
            p1 = np.array([mid[0], mid[1], z0])
            pos, vel, acc = _hermite(p0, np.zeros(3), p1, np.append(v_end, 0.0), t, cfg.startup_time)
            a = acc + kp * (pos - com) + kd * (vel - com_vel)
            return Task(jac_com, a - self._com_bias, np.array([10.0, 10.0, cfg.w_com_z]))
        stance_xy = self.robot.foot_pose(data, self.stance)[0][:2]
        lam2 = cfg.gait.hlip.lam**2
        a_xy = lam2 * (com[:2] - stance_xy)  # the LIP's own acceleration: no horizontal COM tracking
        a_z = kp * (z0 - com[2]) - kd * com_vel[2]
        return Task(jac_com, np.array([a_xy[0], a_xy[1], a_z]) - self._com_bias,
                    np.array([cfg.w_com_xy, cfg.w_com_xy, cfg.w_com_z]))

    def _orientation_error(self, rot: np.ndarray, yaw_target: float) -> np.ndarray:
        c, s = np.cos(yaw_target), np.sin(yaw_target)
        rot_des = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        err = rot_des @ rot.T  # world-frame rotation from current to desired
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, err.reshape(-1))
        vec = np.zeros(3)
        mujoco.mju_quat2Vel(vec, quat, 1.0)
        return vec

    def _torso_task(self, data) -> Task:
        robot, cfg = self.robot, self.config
        kp, kd = _pd(cfg.wn_torso)
        site = robot.torso_site
        jac = robot.site_jacobian(data, site)[3:]
        err = self._orientation_error(data.site_xmat[site].reshape(3, 3), self.yaw)
        jdot = robot.site_jacobian_dot_qd(data, site)[3:]
        return Task(jac, kp * err - kd * (jac @ data.qvel) - jdot, cfg.w_torso)

    def _posture_task(self, data) -> Task:
        robot, cfg = self.robot, self.config
        kp, kd = _pd(cfg.wn_posture)
        jac = np.zeros((len(robot.act_dofs), robot.nv))
        jac[np.arange(len(robot.act_dofs)), robot.act_dofs] = 1.0
        acc = kp * (self.q_nominal - robot.joint_positions(data)) - kd * robot.joint_velocities(data)
        return Task(jac, acc, cfg.w_posture)

    def _swing_task(self, data) -> Task:
        robot, cfg = self.robot, self.config
        kp, kd = _pd(cfg.wn_swing)
        t_ssp = cfg.gait.hlip.t_ssp
        t_in = data.time - self.t_step
        ref = swing_reference(self.swing_start, self.target, t_in, t_ssp, cfg.swing_height,
                              cfg.touchdown_speed)
        pos_des, vel_des, acc_des = ref
        if t_in > t_ssp:  # late: keep descending at the touchdown speed until contact
            pos_des = pos_des - np.array([0.0, 0.0, cfg.touchdown_speed * (t_in - t_ssp)])
            vel_des = np.array([0.0, 0.0, -cfg.touchdown_speed])
        site = robot.feet[self.swing].site
        jac = robot.site_jacobian(data, site)
        vel = jac @ data.qvel
        pos = data.site_xpos[site]
        err_rot = self._orientation_error(data.site_xmat[site].reshape(3, 3), self.yaw)
        a_lin = acc_des + kp * (pos_des - pos) + kd * (vel_des - vel[:3])
        a_rot = kp * err_rot - kd * vel[3:]
        jdot = robot.site_jacobian_dot_qd(data, site)
        return Task(jac, np.concatenate([a_lin, a_rot]) - jdot, cfg.w_swing)
