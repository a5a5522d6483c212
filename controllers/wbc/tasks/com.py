"""COM task (3 rows): the whole-robot centre of mass follows a reference.

The height is held at ``z0``; horizontally the walking controller passes either the LIP's own
acceleration ``lam^2 (com - foot)`` with the measured state (single support: no horizontal tracking,
the pendulum is passive and footsteps steer it) or a reference path (the initial double support).
"""

from __future__ import annotations

import numpy as np

from controllers.wbc._task_kernel import com_rows
from controllers.wbc.tasks.task import Task


class ComTask:
    """Args:
    rows: the task's 3 rows.
    kp, kd: PD gains, 1/s^2 and 1/s.
    """

    size = 3

    def __init__(self, rows: Task, kp: float, kd: float):
        self.rows = rows
        rows.kp[:], rows.kd[:] = kp, kd

    def update(
        self,
        *,
        jacobian: np.ndarray,
        bias: np.ndarray,
        com: np.ndarray,
        com_vel: np.ndarray,
        reference: np.ndarray,
        w_xy: float,
        w_z: float,
    ) -> Task:
        """This tick's rows.

        Args:
          jacobian: (3, nv) COM Jacobian.
          bias: (3,) ``Jdot qd`` of the COM, m/s^2.
          com, com_vel: (3,) COM position (m) and velocity (m/s).
          reference: (3, 3) rows [pos; vel; acc] of the COM reference.
          w_xy, w_z: weights of the horizontal rows and of the height row.
        """
        r = self.rows
        com_rows(
            jac=jacobian,
            com_bias=bias,
            com=com,
            com_vel=com_vel,
            ref=reference,
            w_xy=w_xy,
            w_z=w_z,
            task_jac=r.jacobian,
            error=r.error,
            velocity_error=r.velocity_error,
            feedforward=r.feedforward,
            bias=r.bias,
            weight=r.weight,
        )
        return r
