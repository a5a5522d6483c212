"""HLIP walking controller: stepping planner + DTCBF footstep filter + whole-body QP.

The controller reads the plant's state (``MjData`` after ``mj_step1``) and returns actuator torques;
it never steps the simulation. A walk starts with a short double-support phase that shifts the COM
onto the HLIP orbit's post-impact velocity (:mod:`controllers.startup`), then alternates
single-support steps of planned duration ``T_SSP``:

* every tick the stepping planner predicts the pre-impact state and proposes a footstep, which
  passes through the optional footstep filter (the DTCBF), until the footstep is frozen late in the
  swing;
* while the footstep saturates at its limits the planner may re-time the step
  (``GaitConfig.adapt_timing``, see :mod:`controllers.stepping`); the swing phase is then re-scaled
  so the swing path stays continuous and reaches the footstep at the new time
  (:class:`controllers.swing.SwingClock`);
* the swing foot follows a smooth path to that footstep; touchdown is detected by contact (early
  contact after half the swing is accepted; a late foot keeps descending at ``late_speed``), and at
  touchdown the stance switches and a :class:`StepEvent` records the step-to-step data;
* the whole-body QP (:mod:`controllers.wbc`) tracks COM height, torso orientation, the swing foot
  and a posture, with the stance foot fixed, its centre of pressure held at the sole centre
  (``hold_cop``) so the robot behaves like the HLIP's point foot, friction cones and torque limits.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
from collections.abc import Callable

import mujoco
import numpy as np

from controllers.robot import RobotModel
from controllers.startup import hermite, startup_com_path
from controllers.step_event import StepEvent
from controllers.stepping import GaitConfig, StepPlanner
from controllers.swing import SwingClock
from controllers.wbc import Reference, WbcGains, WholeBodyController


@dataclasses.dataclass(frozen=True)
class WalkConfig:
    gait: GaitConfig = GaitConfig()
    swing_height: float = 0.07  # apex clearance, m
    startup_time: float = 0.6  # initial double support, s
    freeze_phase: float = 0.85  # footstep frozen after this fraction of the swing
    touchdown_phase: float = 0.5  # earliest swing phase at which a contact counts as touchdown
    accel_limit: float = 0.25  # how fast the commanded velocity follows v_des, m/s^2
    velocity_integral_gain: float = 0.1  # per step; integral action on the step-average velocity
    velocity_integral_limit: float = 0.05  # m/s
    touchdown_speed: float = 0.15  # downward swing-foot speed at the planned touchdown, m/s
    hold_cop: bool = True  # centre of pressure held at the sole centre (point-foot HLIP)
    late_speed: float = 0.4  # descent speed of a swing foot not down by the plan, m/s
    replan_every: int = 3  # ticks between footstep re-plans (30 ms; the filter runs with the plan)
    swing_replan: bool = False  # re-plan the swing's horizontal path at a new target (swing.py)
    gains: WbcGains = WbcGains()


FootstepFilter = Callable[[np.ndarray, np.ndarray, float, str], tuple[np.ndarray, bool, float]]


class WalkingController:
    """Torques for the biped from its measured state.

    Args:
      model: compiled model.
      config: walking parameters.
      v_des: desired walking velocity (2,), m/s, global frame (may be changed between ticks).
      footstep_filter: optional
        ``f(x_pre (6,), u_nom (2,), yaw, swing_side) -> (u, active, slack)``.
      timing_guard: optional ``g(x_start (6,), p (n, 2)) -> (n,) bool``: which candidate pre-impact
        COM positions timing adaptation may choose in a step that began at ``x_start`` (see
        `StepPlanner.adapt_duration`'s ``allowed``); None: all.
      prefix: name prefix of the robot in ``model``.
      first_stance: the foot that carries the first single-support step.
    """

    FIXED = ("robot", "planner", "wbc", "footstep_filter", "timing_guard", "config")  # not state

    def __init__(
        self,
        model: mujoco.MjModel,
        config: WalkConfig = WalkConfig(),
        v_des=(0.0, 0.0),
        footstep_filter: FootstepFilter | None = None,
        prefix: str = "",
        yaw: float = 0.0,
        first_stance: str = "r",
        timing_guard=None,
    ):
        self.config = config
        self.robot = RobotModel(model, prefix)
        self.planner = StepPlanner(config.gait)
        self.v_des = np.asarray(v_des, dtype=float)
        self.yaw = yaw
        self.footstep_filter = footstep_filter
        self.timing_guard = timing_guard
        self.first_stance = first_stance
        corners = self.robot.feet["l"].corners_local
        # Centre-of-pressure rectangle: 90% of the corner polygon (margin for the contact spheres).
        self._sole = dict(
            x_front=0.9 * corners[:, 0].max(),
            x_back=-0.9 * corners[:, 0].min(),
            y_half=0.9 * corners[:, 1].max(),
        )
        self.wbc: WholeBodyController | None = (
            None  # built at the first tick (needs the stand pose)
        )
        self._com_jac = np.zeros((3, model.nv))
        self._lam2 = config.gait.hlip.lam**2
        self._com_ref = np.zeros((3, 3))  # single-support COM reference [pos; vel; acc]
        self._com_ref[0, 2] = config.gait.hlip.z0
        self._ticks = 0
        self.events: list[StepEvent] = []
        self._started = False
        self.phase, self.t_step = "startup", 0.0
        self.v_cmd = np.zeros(2)  # rate-limited velocity command, m/s
        self.v_int = np.zeros(2)  # integral correction of the step-average velocity error, m/s
        self._last_impact = None  # (time, COM xy) at the previous impact
        self._jac_com_prev, self._jac_com_time = None, 0.0

    # --- state machine --------------------------------------------------------------------------
    def _start(self, data: mujoco.MjData) -> None:
        self._started = True
        self.phase = "startup"
        self.t0 = self._last_tick = data.time
        self.stance = self.first_stance
        com, _ = self.robot.com(data)
        self.com_start = com.copy()
        self.wbc = WholeBodyController(
            self.robot, self.config.gains, self.robot.joint_positions(data), self._sole
        )
        self.feet_start = {s: self.robot.foot_pose(data, s)[0] for s in "lr"}
        self._startup_coef = startup_com_path(
            self.com_start,
            self.feet_start,
            self.config.gait,
            self.config.startup_time,
            self.first_stance,
            self.yaw,
        )

    def snapshot(self):
        """The controller's state (phase, plan, integrators, events, QP warm starts) for
        :meth:`restore`."""
        state = {k: copy.deepcopy(v) for k, v in self.__dict__.items() if k not in self.FIXED}
        return state, (self.wbc.snapshot() if self.wbc is not None else None)

    def restore(self, snap) -> None:
        state, wbc_state = snap
        self.__dict__.update(copy.deepcopy(state))
        if wbc_state is not None:
            if self.wbc is None:
                self.wbc = WholeBodyController(
                    self.robot, self.config.gains, wbc_state["q_nominal"], self._sole
                )
            self.wbc.restore(wbc_state)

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
        self.clock = self.new_clock(self.config.gait.hlip.t_ssp)  # the duration may change

    def new_clock(self, duration: float) -> SwingClock:
        """A step's swing clock: re-planned at a new target with ``swing_replan``, its segments
        at least ``2 / wn_swing`` long (controllers/swing.py)."""
        cfg = self.config
        return SwingClock(duration, replan=cfg.swing_replan, min_segment=2.0 / cfg.gains.wn_swing)

    @property
    def retimed(self) -> bool:
        """Whether timing adaptation has shortened the current step."""
        return self.clock.duration < self.config.gait.hlip.t_ssp

    def __call__(self, data: mujoco.MjData) -> np.ndarray:
        if not self._started:
            self._start(data)
        robot, cfg = self.robot, self.config
        com, jac_com = robot.com_position(data), robot.com_jacobian(data, self._com_jac)
        qvel = data.qvel
        # ndarray.dot, not @: the same BLAS call (bit for bit) without the matmul ufunc's ~2 us
        # overhead
        com_vel = jac_com.dot(qvel)
        # Jdot qd of the COM by a backward difference of its Jacobian (MuJoCo has no subtree
        # jacDot).
        dt = data.time - self._jac_com_time if self._jac_com_prev is not None else 0.0
        if dt > 0:
            self._com_bias = (com_vel - self._jac_com_prev.dot(qvel)) / dt
            self._jac_com_prev[:] = jac_com
        else:
            self._com_bias, self._jac_com_prev = np.zeros(3), jac_com.copy()
        self._jac_com_time = data.time
        if self.phase == "startup" and data.time - self.t0 >= cfg.startup_time:
            self._begin_step(data)
        if self.phase == "single" and (
            self.v_cmd[0] != self.v_des[0] or self.v_cmd[1] != self.v_des[1]
        ):
            lim = cfg.accel_limit * (data.time - self._last_tick)
            self.v_cmd = self.v_cmd + np.minimum(np.maximum(self.v_des - self.v_cmd, -lim), lim)
        self._last_tick = data.time
        self._ticks += 1
        if self.phase == "single":
            self._footstep_tick(data, com, com_vel)
            if self._touchdown(data):
                self._impact(data, com, com_vel)
        return self._whole_body(data, com, com_vel, jac_com)

    def _footstep_tick(self, data, com, com_vel) -> None:
        """Re-plan the footstep every ``replan_every`` ticks (and at a step's first tick)."""
        if self._ticks % self.config.replan_every == 0 or self.u_cmd is None:
            self._update_footstep(data, com, com_vel)

    def _update_footstep(self, data, com, com_vel) -> None:
        cfg = self.config
        t_in = data.time - self.t_step
        if self.frozen:
            return
        stance_xy = self.robot.foot_pose(data, self.stance)[0][:2]
        v_goal = self.v_cmd + self.v_int
        if cfg.gait.adapt_timing:
            allowed = None
            if (
                self.timing_guard is not None and self.events
            ):  # the step began at the last impact's x_pre
                allowed = functools.partial(self.timing_guard, self.events[-1].x_pre)
            self.clock.set_duration(
                t_in,
                self.planner.adapt_duration(
                    com[:2],
                    com_vel[:2],
                    stance_xy,
                    t_in,
                    self.clock.duration,
                    self.swing,
                    v_goal,
                    self.yaw,
                    allowed,
                ),
            )
        plan = self.planner.plan(
            com[:2],
            com_vel[:2],
            stance_xy,
            self.clock.duration - t_in,
            self.swing,
            v_goal,
            self.yaw,
        )
        u = plan.u_nom
        active, slack = False, 0.0
        if self.footstep_filter is not None:
            u, active, slack = self.footstep_filter(plan.x_pre, plan.u_nom, self.yaw, self.swing)
        self.u_nom, self.u_cmd = plan.u_nom, np.asarray(u, dtype=float)
        self.filter_active, self.filter_slack = bool(active), float(slack)
        self.x_pre_planned = plan.x_pre
        self.target = np.array([stance_xy[0] + self.u_cmd[0], stance_xy[1] + self.u_cmd[1], 0.0])
        if t_in >= cfg.freeze_phase * self.clock.duration:
            self.frozen = True

    def _touchdown(self, data) -> bool:
        early_ok = self.clock.phase(data.time - self.t_step) >= self.config.touchdown_phase
        return early_ok and self.robot.in_contact(data, self.swing)

    def _impact(self, data, com, com_vel) -> None:
        stance_xy = self.robot.foot_pose(data, self.stance)[0][:2]
        landed_xy = self.robot.foot_pose(data, self.swing)[0][:2]
        x_pre = np.concatenate([com[:2], com[:2] - stance_xy, com_vel[:2]])
        self.events.append(
            StepEvent(
                len(self.events),
                data.time,
                self.stance,
                x_pre,
                stance_xy,
                landed_xy,
                self.u_nom.copy(),
                self.u_cmd.copy(),
                self.filter_active,
                self.filter_slack,
                self.x_pre_planned.copy(),
                data.time - self.t_step,
                self.clock.duration,
                self.retimed,
            )
        )
        self._integrate_velocity_error(data.time, com[:2])
        self.stance = self.swing
        self._begin_step(data)

    def _integrate_velocity_error(self, time: float, com_xy: np.ndarray) -> None:
        """Integral action on the step-average COM velocity (removes the full body's steady
        drift)."""
        cfg = self.config
        ramping = np.any(np.abs(self.v_des - self.v_cmd) > 1e-9)
        # Anti-windup: no integration while the command ramps or while the footstep filter (or the
        # footstep limits) overrode the nominal step, since then the velocity error is intended.
        overridden = self.filter_active or np.any(np.abs(self.u_cmd - self.u_nom) > 1e-6)
        if self._last_impact is not None and not ramping and not overridden:
            t_prev, p_prev = self._last_impact
            v_step = (com_xy - p_prev) / max(time - t_prev, 1e-3)
            lim = cfg.velocity_integral_limit
            self.v_int = np.clip(
                self.v_int + cfg.velocity_integral_gain * (self.v_cmd - v_step), -lim, lim
            )
        self._last_impact = (time, com_xy.copy())

    # --- whole-body references -----------------------------------------------------------------
    @property
    def qp_failures(self) -> int:
        return self.wbc.failures if self.wbc is not None else 0

    def _whole_body(self, data, com, com_vel, jac_com) -> np.ndarray:
        cfg = self.config
        com_state = dict(com_jac=jac_com, com_bias=self._com_bias, com=com, com_vel=com_vel)
        if self.phase == "startup":
            return self.wbc.torques(
                data,
                stance=("l", "r"),
                hold_cop=False,
                **com_state,
                com_ref=self._startup_reference(data),
                com_xy_weight=cfg.gains.w_com_xy_startup,
                com_z_weight=cfg.gains.w_com_z,
                yaw=self.yaw,
            )
        stance = data.site_xpos[self.robot.feet[self.stance].site]
        lam2 = self._lam2
        # Horizontally the measured state with the pendulum's own acceleration; the height held at
        # z0.
        com_ref = self._com_ref  # rows [pos; vel; acc], height z0 and zero vertical rows set once
        com_ref[0, :2], com_ref[1, :2] = com[:2], com_vel[:2]
        com_ref[2, 0], com_ref[2, 1] = lam2 * (com[0] - stance[0]), lam2 * (com[1] - stance[1])
        # With the centre of pressure released (ankle strategy) the horizontal COM rows dominate:
        # the ankle torque then makes the COM follow the HLIP about the sole centre, compensating
        # the legs' angular momentum; with a weak weight the QP spends the ankle on the other tasks
        # and the offset CoP drives a steady drift (-0.4 m/s measured with 30).
        w_xy = cfg.gains.w_com_xy if cfg.hold_cop else cfg.gains.w_com_xy_ankle
        w_z = cfg.gains.w_com_z_rescue if self.retimed else cfg.gains.w_com_z  # re-timed: height
        return self.wbc.torques(
            data,
            stance=(self.stance,),
            hold_cop=cfg.hold_cop,
            **com_state,
            com_ref=com_ref,
            com_xy_weight=w_xy,
            com_z_weight=w_z,
            yaw=self.yaw,
            swing=(self.swing, self.swing_reference(data)),
        )

    def _startup_reference(self, data) -> Reference:
        """COM reference of the initial double support now (the path of `startup_com_path`)."""
        pos, vel, acc = hermite(self._startup_coef, data.time - self.t0, self.config.startup_time)
        return Reference(pos, vel, acc)

    def swing_reference(self, data) -> np.ndarray:
        """The swing foot's reference now: (3, 3) rows [pos; vel; acc] (single support only)."""
        cfg = self.config
        return self.clock.reference(
            self.swing_start,
            self.target,
            data.time - self.t_step,
            cfg.swing_height,
            cfg.touchdown_speed,
            cfg.late_speed,
        )
