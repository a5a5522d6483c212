"""Orientation task (3 rows): a frame (the torso) turns toward a desired orientation.

The error is the vee of the skew part of ``R_des R^T`` (``sin(angle) * axis`` in the world frame);
the reference velocity and acceleration are zero.
"""

from __future__ import annotations

import mujoco
import numpy as np

from controllers.wbc._task_kernel import orientation_rows
from controllers.wbc.tasks.task import Task, site_jacobians


class OrientationTask:
    """Args:
    rows: the task's 3 rows.
    model: compiled model.
    site: id of the site whose frame is controlled.
    kp, kd: PD gains, 1/s^2 and 1/s.
    weight: weight of the rows.
    """

    size = 3

    def __init__(self, rows: Task, model: mujoco.MjModel, site: int, kp, kd, weight: float):
        self.rows, self.model, self.site = rows, model, site
        rows.kp[:], rows.kd[:], rows.weight[:] = kp, kd, weight
        self._jdot = np.zeros((3, model.nv))

    def update(self, data: mujoco.MjData, *, rot_des: np.ndarray) -> Task:
        """This tick's rows toward ``rot_des`` (3, 3)."""
        r, site = self.rows, self.site
        site_jacobians(self.model, data, site, None, r.jacobian, None, self._jdot)
        orientation_rows(
            qvel=data.qvel,
            rot=data.site_xmat[site].reshape(3, 3),
            rot_des=rot_des,
            jac=r.jacobian,
            jdot=self._jdot,
            error=r.error,
            velocity_error=r.velocity_error,
            bias=r.bias,
        )
        return r
