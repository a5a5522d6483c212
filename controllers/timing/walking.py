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
"""

from __future__ import annotations

import numpy as np

from controllers.swing import SwingClock
from controllers.walking import WalkingController


class TimedWalkingController(WalkingController):
    """`WalkingController` with the footstep and step time decided at the sampling instant.

    Args:
      model, config, v_des, ...: as `WalkingController` (no footstep filter, no timing guard).
      timing_commit: the decision (`controllers.timing.commit.TimingCommit`).
      push_end: ``push_end() -> float``, the end time (s) of the push the plant has scheduled
        (`testbed.sim.plant.Plant.push_end`), read only while a push is observed acting.
    """

    FIXED = WalkingController.FIXED + ("timing_commit", "push_end")

    def __init__(self, model, config, v_des, timing_commit, push_end, **kwargs):
        super().__init__(model, config, v_des, **kwargs)
        self.timing_commit, self.push_end = timing_commit, push_end
        self.commits = []  # controllers.timing.commit.CommitEvent per sampling instant

    def _begin_step(self, data) -> None:
        super()._begin_step(data)
        self.clock, self.push_seen = SwingClock(self.timing_commit.clock_duration), False

    def _touchdown(self, data) -> bool:
        return self.frozen and super()._touchdown(data)

    def _footstep_tick(self, data, com, com_vel) -> None:
        """Every tick until the commit: observe the push, steer the swing by the HLIP law, and at
        the sampling instant (this step's push seen to start and to end, or none expected) fix
        the footstep and the step time."""
        if self.frozen:
            return
        commit, t_in = self.timing_commit, data.time - self.t_step
        acting = bool(np.any(data.xfrc_applied[self.robot.torso_body, :3]))  # the force observer
        self.push_seen = self.push_seen or acting
        stance_xy = self.robot.foot_pose(data, self.stance)[0][:2].copy()
        r_nom, v_goal = commit.r_range(t_in)[1], self.v_cmd + self.v_int
        plan = self.planner.plan(
            com[:2], com_vel[:2], stance_xy, r_nom, self.swing, v_goal, self.yaw
        )
        self.u_nom, self.u_cmd, self.x_pre_planned = plan.u_nom, plan.u_nom, plan.x_pre
        if commit.ready(t_in, self.push_seen, acting):
            push = None if self.push_seen or not commit.expects_push else "pending"
            if acting:  # the measured force over the robot's mass, until the push's end
                force = data.xfrc_applied[self.robot.torso_body, :2]
                push = (force / self.robot.mass, max(self.push_end() - data.time, 0.0))
            ev = commit.commit(
                len(self.events), data.time, com, com_vel, stance_xy, t_in, plan.u_nom, r_nom,
                self.yaw, self.swing, push,
            )  # fmt: skip
            self.commits.append(ev)
            self.u_cmd, self.frozen = ev.choice.u, True
            self.filter_active, self.filter_slack = ev.choice.active, ev.choice.slack
            self.clock.set_duration(t_in, t_in + ev.choice.r)
        self.target = np.array([stance_xy[0] + self.u_cmd[0], stance_xy[1] + self.u_cmd[1], 0.0])
