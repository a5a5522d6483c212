"""Foot task (6 rows): a sole frame's position (rows 0-2) follows a path and its orientation (rows
3-5) the desired heading, the swing foot's task in single support.

Position: PD on the path's position and velocity plus its acceleration; orientation as in
:mod:`.orientation`. Without a swing foot (double support) the rows are zero.
"""

from __future__ import annotations

import mujoco
import numpy as np

from controllers.wbc._task_kernel import foot_rows
from controllers.wbc.tasks.task import Task, site_jacobians


class FootTask:
    """Args:
    rows: the task's 6 rows.
    model: compiled model.
    kp, kd: PD gains, 1/s^2 and 1/s.
    weight: weight of the rows.
    """

    size = 6

    def __init__(self, rows: Task, model: mujoco.MjModel, kp, kd, weight: float):
        self.rows, self.model, self._weight = rows, model, weight
        rows.kp[:], rows.kd[:] = kp, kd
        self._jdot = np.zeros((6, model.nv))
        jac, jdot = rows.jacobian, self._jdot
        self._parts = (jac[:3], jac[3:], jdot[:3], jdot[3:])  # translational, rotational
        self.active = False

    def update(
        self, data: mujoco.MjData, *, site: int, reference: np.ndarray, rot_des: np.ndarray
    ) -> Task:
        """This tick's rows for the sole ``site`` along ``reference`` (3, 3) [pos; vel; acc],
        turning toward ``rot_des`` (3, 3)."""
        r = self.rows
        site_jacobians(self.model, data, site, *self._parts)
        foot_rows(
            qvel=data.qvel,
            pos=data.site_xpos[site],
            rot=data.site_xmat[site].reshape(3, 3),
            ref=reference,
            rot_des=rot_des,
            jac=r.jacobian,
            jdot=self._jdot,
            error=r.error,
            velocity_error=r.velocity_error,
            feedforward=r.feedforward,
            bias=r.bias,
        )
        if not self.active:
            r.weight[:] = self._weight
            self.active = True
        return r

    def clear(self) -> Task:
        """No foot to move: zero rows."""
        if self.active:
            for a in self.rows:
                if a is not self.rows.kp and a is not self.rows.kd:
                    a[:] = 0.0
            self.active = False
        return self.rows
