"""The walking controller of the timing-aware arm: one decision ``(u, r)`` per step at its sampling
instant (`controllers.timing.commit`), instead of the re-planned, filtered footstep and timing
adaptation of `controllers.walking.WalkingController`.

Until the commit the HLIP law's footstep for the nominal remaining time ``r_nom`` steers the swing
path (no footstep filter, no timing adaptation); the swing clock runs on
`TimingCommit.clock_duration` (the longest step for push-ended samples, so the foot is still in the
air at any commit). At the commit the footstep and the
remaining time are fixed: the swing is retargeted to land at ``u`` after ``r`` (the clock keeps the
phase continuous) and nothing is re-decided after it. A contact counts as touchdown only after the
commit.

With predicted-end sampling (`TimingCommit.predicted`) the gait has balance feedback: the nominal
remaining time is today's rescue timing (`controllers.stepping.StepPlanner.adapt_duration`, a
saturated step shortened) and the nominal footstep the HLIP law's for it, from the step's start;
after the commit the decision is re-made every ``replan_every`` ticks until the footstep freezes
(``freeze_phase`` of the step, or the commit's earliest touchdown), by `TimingCommit.redecide`
against the commit's row. With `TimingCommit.through` the re-decisions run until the footstep
freezes (``freeze_phase`` of the planned step), also after a capped commit whose push was still
pending, over this tick's range and against the commit's row shifted by the push's innovation
(`TimingCommit.innovation`; with `TimingCommit.compensate` unshifted), or with
`TimingCommit.moving` against each tick's own row at its predicted end (no push acting); with
`TimingCommit.preview` the swing steers before the commit to the decision a commit at that tick
would make. With `TimingCommit.swing_rescue` the swing clock
runs, until the commit, on ``t_in + r_nom`` (re-set every tick), so that at the commit the swing
is where a step of the rescue-timed duration would have it. With `TimingCommit.reach` the commit's
footstep stays within the swing's reach of the HLIP law's footstep at that tick (the one the
swing is heading for) and each re-decision's within reach of the decision in force; with
`TimingCommit.lag` on each decision gets the swing's tracking state (`_swing_lag`: the reference
heading for the footstep in force and the foot's measured position and velocity). With a capped
commit (`TimingCommit.cap`) that came while this step's push was pending or acting the commit is
final (unless ``through``). ``finals`` holds each step's last decision, ``final_samples`` the
measured state it was made from and ``final_shifts`` its row's innovation shift (m); ``decisions``
counts the decisions made (commits and re-decisions), ``touchdown_samples`` the measured state at
each impact. With `TimingCommit.state` "alip" or "alip_model" every decision, sample and
touchdown state takes the ALIP's velocity (`controllers.timing.alip`: the angular momentum about
the stance sole centre over ``m z0``) for the COM's; with "alip" the HLIP law's footstep and the
rescue timing take it too, with "alip_model" they keep the COM's (so the nominal gait is
unchanged). The whole-body tasks keep the COM's.
"""

from __future__ import annotations

import functools

import numpy as np

from controllers.timing.alip import AlipMeter
from controllers.timing.commit import CONTROL_PERIOD
from controllers.timing.expectation import measured_sample
from controllers.timing.placement import SwingLag
from controllers.timing.touchdown import SwingDescent
from controllers.walking import WalkingController


class TimedWalkingController(WalkingController):
    """`WalkingController` with the footstep and step time decided at the sampling instant.

    Args:
      model, config, v_des, ...: as `WalkingController` (no footstep filter, no timing guard).
      timing_commit: the decision (`controllers.timing.commit.TimingCommit`).
      acting_push: ``acting_push() -> (end s, latest) | None``, the push acting now
        (`testbed.sim.plant.Plant.acting_push`): its end time and whether it is this step's,
        read only while a push is observed acting.
    """

    FIXED = WalkingController.FIXED + ("timing_commit", "acting_push")

    def __init__(self, model, config, v_des, timing_commit, acting_push, **kwargs):
        super().__init__(model, config, v_des, **kwargs)
        self.timing_commit, self.acting_push = timing_commit, acting_push
        self.commits = []  # controllers.timing.commit.CommitEvent per sampling instant
        self.finals = []  # the last StepChoice of each commit's step (the commit's own if none)
        self.final_samples, self.final_shifts = [], []  # its SampleState and innovation shift, m
        self.final_lags = []  # with TimingCommit.lag: its swing tracking state (SwingLag)
        self.decisions = 0  # commits and re-decisions made so far
        self.touchdown_samples = []  # SampleState at each impact (its tick's measured state)
        self.alip = None  # state "alip": the meter of the ALIP's velocity
        if timing_commit.state != "com":
            robot = self.robot
            self.alip = AlipMeter(robot.model, robot.root_body, robot.mass, config.gait.hlip.z0)

    def _begin_step(self, data) -> None:
        super()._begin_step(data)
        self.clock, self.push_seen = self.new_clock(self.timing_commit.clock_duration), False
        self.committed, self.nominal_duration = False, self.config.gait.hlip.t_ssp
        self.push_shift, self.preview_end = 0.0, None  # through: innovation; preview: touchdown
        self.seen_push = None  # through: (start, accel) of the push pending at the commit, seen

    def _push_status(self, data, t_in: float, pending: bool):
        """This step's push as the observer sees it at this tick: ``(accel, remaining)`` while it
        acts, "pending" if it has not been seen and may still come, None once over; "late" if it
        has not been seen by its latest start or an earlier step's push acts (the tick waits)."""
        own, previous = self._observe(data)
        if previous:
            return "late"
        if own:
            return self._measured(data)
        if pending and not self.push_seen:
            return "pending" if t_in <= self.timing_commit.model.push.last_start else "late"
        return None

    def _observe(self, data) -> tuple[bool, bool]:
        """The force observer at this tick: (this step's push acts, the previous step's push acts).
        A push that began before this single support (a shortened step's, still acting after
        its impact; this step's push waits for it) is not this step's: the commit waits for its
        end, since F_k then holds this step's push as pending."""
        if not np.any(data.xfrc_applied[self.robot.torso_body, :3]):
            return False, False
        own = self.acting_push()[1]
        return own, not own

    def push_end(self) -> float:
        """End time of the push acting now, s (`acting_push`)."""
        return self.acting_push()[0]

    def _measured(self, data) -> tuple[np.ndarray, float]:
        """The acting push as the observer measures it: its force over the robot's mass (m/s^2)
        and the time it still acts (s)."""
        force = data.xfrc_applied[self.robot.torso_body, :2]
        return force / self.robot.mass, max(self.push_end() - data.time, 0.0)

    def _status_before_commit(self, data, acting: bool):
        """This step's push before the commit: measured while it acts, "pending" if not seen yet
        (and one is expected), None once over (`TimingCommit.commit`'s ``push``)."""
        if acting:
            return self._measured(data)
        return None if self.push_seen or not self.timing_commit.expects_push else "pending"

    def _touchdown(self, data) -> bool:
        return self.committed and super()._touchdown(data)

    def _state_velocity(self, data, com, com_vel, stance) -> np.ndarray:
        """The velocity (3,) of the state the decisions take (`TimingCommit.state`): the COM's, or
        the ALIP's about the stance sole centre ``stance`` (3,) with the COM's vertical one."""
        if self.alip is None:
            return com_vel
        if self.timing_commit.state == "centroidal":
            return np.r_[self.alip.centroidal(data, com_vel), com_vel[2]]
        return np.r_[self.alip.velocity(data, com, com_vel, stance), com_vel[2]]

    def _impact(self, data, com, com_vel) -> None:
        """The impact, and the measured state there as a `SampleState` (``touchdown_samples``):
        the old stance foot, the step's time, this step's push as the observer sees it (acting:
        measured; not seen by its latest start: pending; else over)."""
        t_in = data.time - self.t_step
        push = self._status_before_commit(data, self._observe(data)[0])
        if push == "pending" and t_in > self.timing_commit.model.push.last_start:
            push = None  # not seen by its latest start: it does not come in this step
        stance = self.robot.foot_pose(data, self.stance)[0]
        vel = self._state_velocity(data, com, com_vel, stance)
        self.touchdown_samples.append(measured_sample(com, vel, stance[:2].copy(), t_in, push))
        super()._impact(data, com, com_vel)

    def _footstep_tick(self, data, com, com_vel) -> None:
        """Every tick until the commit: observe the push, steer the swing by the HLIP law, and at
        the sampling instant (this step's push seen to start and to end, or none expected) fix
        the footstep and the step time."""
        if self.frozen:
            return
        commit, t_in = self.timing_commit, data.time - self.t_step
        stance = self.robot.foot_pose(data, self.stance)[0]
        stance_xy = stance[:2].copy()
        # the decisions' state velocity, computed only on the ticks that decide (or steer by it)
        state_vel = functools.cache(lambda: self._state_velocity(data, com, com_vel, stance))
        law_vel = state_vel() if commit.state == "alip" else com_vel
        if self.committed:  # predicted-end sampling: re-decide
            if commit.through and not commit.moving:
                self._observe_after_commit(data)
            if self._ticks % self.config.replan_every == 0:
                if commit.through:
                    self._redecide_through(data, com, state_vel(), stance_xy, t_in, law_vel)
                else:
                    self._redecide(data, com, state_vel(), stance_xy, t_in, law_vel)
            return
        acting, previous = self._observe(data)
        self.push_seen = self.push_seen or acting
        r_nom, v_goal = commit.r_range(t_in)[1], self.v_cmd + self.v_int
        if commit.predicted:
            r_nom = self._rescue_r_nom(com, law_vel, stance_xy, t_in)
            if commit.swing_rescue:
                self.clock.set_duration(t_in, t_in + r_nom)
        plan = self.planner.plan(
            com[:2], law_vel[:2], stance_xy, r_nom, self.swing, v_goal, self.yaw
        )
        self.u_nom, self.u_cmd, self.x_pre_planned = plan.u_nom, plan.u_nom, plan.x_pre
        if not previous and commit.ready(t_in, self.push_seen, acting):
            push = self._status_before_commit(data, acting)
            lag = self._swing_lag(data, stance_xy, t_in, plan.u_nom)
            ev = commit.commit(
                len(self.events), data.time, com, state_vel(), stance_xy, t_in, plan.u_nom, r_nom,
                self.yaw, self.swing, push, u_ref=plan.u_nom, swing_lag=lag,
            )  # fmt: skip
            self.commits.append(ev)
            self.finals.append(ev.choice)
            self.final_samples.append(ev.sample)
            self.final_shifts.append(0.0)
            self.final_lags.append(lag)
            self.decisions += 1
            # a push pending or acting: final, unless re-decided through the step
            final = not commit.predicted or (push is not None and not commit.through)
            self.u_cmd, self.committed, self.frozen = ev.choice.u, True, final
            self.filter_active, self.filter_slack = ev.choice.active, ev.choice.slack
            self.clock.set_duration(t_in, t_in + ev.choice.r)
        elif commit.preview and not previous:
            self._preview(data, com, state_vel, stance_xy, t_in, plan.u_nom, r_nom, acting)
        self.target = np.array([stance_xy[0] + self.u_cmd[0], stance_xy[1] + self.u_cmd[1], 0.0])

    def _preview(self, data, com, state_vel, stance_xy, t_in, u_nom, r_nom, acting) -> None:
        """Before the commit (``preview``): steer the swing to the decision a commit at this tick
        would make (re-made every ``replan_every`` ticks; its touchdown time kept between). A push
        not seen by its latest start keeps the last preview (or the nominal) until it is.
        ``state_vel() -> (3,)``: the decisions' state velocity (`_state_velocity`)."""
        if self._ticks % self.config.replan_every == 0 or self.preview_end is None:
            push = self._status_before_commit(data, acting)
            if push != "pending" or t_in <= self.timing_commit.model.push.last_start:
                sample = measured_sample(com, state_vel(), stance_xy, t_in, push)
                choice = self.timing_commit(
                    sample, u_nom, self.yaw, self.swing, r_nom, self.timing_commit.point(sample)
                )
                self.preview_u, self.preview_end = choice.u, t_in + choice.r
        if self.preview_end is None:
            return
        self.u_cmd = self.preview_u
        self.clock.set_duration(t_in, max(self.preview_end, t_in + self.config.gait.min_remaining))

    def _observe_after_commit(self, data) -> None:
        """``through``: the first tick that sees the push that was pending at the commit fixes its
        innovation (`TimingCommit.innovation`)."""
        ev = self.commits[-1]
        if self.push_seen or not ev.sample.push_pending:
            return
        if self._observe(data)[0]:  # this step's own push (an earlier step's may start late)
            self.push_seen = True
            accel = self._measured(data)[0]
            start = self.push_end() - self.timing_commit.model.push.duration
            self.push_shift = self.timing_commit.innovation(ev, start, accel)
            self.seen_push = (start, accel)

    def _redecide_through(self, data, com, com_vel, stance_xy, t_in: float, law_vel) -> None:
        """``through``: the decision re-made from the measured state and push status against the
        commit's row plus the innovation, over this tick's range, until the footstep freezes;
        ``law_vel``: the velocity the HLIP law and the rescue timing take."""
        ev = self.commits[-1]
        push = self._push_status(data, t_in, ev.sample.push_pending)
        if push == "late" or (self.timing_commit.moving and isinstance(push, tuple)):
            return  # wait for the push to be seen (moving: to end)
        if self.timing_commit.from_model:  # the model's state: the commit's and the pushes only
            com, com_vel = self.timing_commit.model_state(ev, data.time, self.seen_push)
            law_vel = com_vel
        current = max(self.clock.duration - t_in, 0.0)  # the decision in force stays available
        r_min, _, r_max = self.timing_commit.r_range(t_in)
        r_nom = self._rescue_r_nom(com, law_vel, stance_xy, t_in, (min(r_min, current), r_max))
        plan = self.planner.plan(
            com[:2], law_vel[:2], stance_xy, r_nom, self.swing, self.v_cmd + self.v_int, self.yaw
        )
        shift = 0.0 if self.timing_commit.compensate else self.push_shift  # the row's, applied
        lag = self._swing_lag(data, stance_xy, t_in, self.u_cmd)
        choice = self.timing_commit.redecide_through(
            ev, com, com_vel, stance_xy, t_in, plan.u_nom, r_nom, self.yaw, self.swing, push,
            shift, current, u_ref=self.u_cmd, swing_lag=lag,
        )  # fmt: skip
        sample = measured_sample(com, com_vel, stance_xy, t_in, push)
        self._apply_redecision(choice, plan, stance_xy, t_in, sample, lag, shift)

    def _rescue_r_nom(self, com, com_vel, stance_xy, t_in: float, bounds=None) -> float:
        """The nominal remaining time, s: today's rescue timing on its own running duration,
        clipped to ``bounds`` (default `TimingCommit.r_range`'s)."""
        if self.config.gait.adapt_timing:
            self.nominal_duration = self.planner.adapt_duration(
                com[:2], com_vel[:2], stance_xy, t_in, self.nominal_duration, self.swing,
                self.v_cmd + self.v_int, self.yaw,
            )  # fmt: skip
        r_min, _, r_max = self.timing_commit.r_range(t_in)
        if bounds is not None:
            r_min, r_max = bounds
        return min(max(self.nominal_duration - t_in, r_min), r_max)

    def _redecide(self, data, com, com_vel, stance_xy, t_in: float, law_vel) -> None:
        """The decision re-made from the measured state against the commit's row; the footstep
        freezes at ``freeze_phase`` of the step or at the commit's earliest touchdown
        (`TimingCommit.can_redecide`); ``law_vel``: as `_redecide_through`'s."""
        ev = self.commits[-1]
        if not self.timing_commit.can_redecide(ev, t_in):
            self.frozen = True
            return
        shift = t_in - ev.sample.elapsed
        r_min, _, r_max = self.timing_commit.r_range(ev.sample.elapsed)
        r_nom = self._rescue_r_nom(com, law_vel, stance_xy, t_in, (r_min - shift, r_max - shift))
        plan = self.planner.plan(
            com[:2], law_vel[:2], stance_xy, r_nom, self.swing, self.v_cmd + self.v_int, self.yaw
        )
        lag = self._swing_lag(data, stance_xy, t_in, self.u_cmd)
        choice = self.timing_commit.redecide(
            self.commits[-1], com, com_vel, stance_xy, t_in, plan.u_nom, r_nom, self.yaw,
            self.swing, u_ref=self.u_cmd, swing_lag=lag,
        )  # fmt: skip
        self._apply_redecision(
            choice, plan, stance_xy, t_in, measured_sample(com, com_vel, stance_xy, t_in), lag
        )

    def _swing_lag(self, data, stance_xy, t_in: float, u_force) -> SwingLag | None:
        """With `TimingCommit.lag`: the swing's tracking state now (`SwingLag`), its reference
        heading for ``u_force`` (global axes from the stance foot, m); else None."""
        if self.timing_commit.lag == "off":
            return None
        cfg = self.config
        target = np.array([stance_xy[0] + u_force[0], stance_xy[1] + u_force[1], 0.0])
        ref = self.clock.reference(
            self.swing_start, target, t_in, cfg.swing_height, cfg.touchdown_speed, cfg.late_speed
        )
        site = self.robot.feet[self.swing].site
        foot_vel = self.robot.site_jacobian(data, site)[:3] @ data.qvel
        descent = SwingDescent(
            self.clock.phase(t_in),
            float(data.site_xpos[site][2]),
            float(self.swing_start[2]),
            float(target[2]),
            float(ref[0, 2]),
            cfg.swing_height,
            cfg.touchdown_speed,
            cfg.late_speed,
            CONTROL_PERIOD,
        )
        return SwingLag(
            cfg.gains.wn_swing,
            self.clock.phase(t_in),
            ref[0, :2] - data.site_xpos[site][:2],
            foot_vel[:2],
            target[:2] - self.swing_start[:2],
            np.asarray(u_force, dtype=float)[:2].copy(),
            descent,
        )

    def _apply_redecision(self, choice, plan, stance_xy, t_in, sample, lag, shift=0.0) -> None:
        self.finals[-1], self.final_samples[-1], self.final_shifts[-1] = choice, sample, shift
        self.final_lags[-1] = lag
        self.decisions += 1
        self.u_nom, self.u_cmd, self.x_pre_planned = plan.u_nom, choice.u, plan.x_pre
        self.filter_active, self.filter_slack = choice.active, choice.slack
        self.clock.set_duration(t_in, t_in + choice.r)
        self.frozen = t_in >= self.config.freeze_phase * self.clock.duration
        self.target = np.array([stance_xy[0] + self.u_cmd[0], stance_xy[1] + self.u_cmd[1], 0.0])
