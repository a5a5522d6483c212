"""Posture task (one row per actuated joint): a weak pull of the joints toward a nominal pose,
which only resolves the QP's redundancy."""

from __future__ import annotations

import numpy as np

from controllers.wbc._task_kernel import posture_rows
from controllers.wbc.tasks.task import Task


class PostureTask:
    """Args:
    rows: the task's rows, one per entry of ``dofs``.
    dofs: (nu,) dof of each row's joint.
    kp, kd: PD gains, 1/s^2 and 1/s.
    weight: weight of the rows.
    """

    def __init__(self, rows: Task, dofs: np.ndarray, kp, kd, weight: float):
        self.rows = rows
        self.size = len(dofs)
        rows.jacobian[np.arange(self.size), dofs] = 1.0  # each row selects its joint's dof
        rows.kp[:], rows.kd[:], rows.weight[:] = kp, kd, weight

    def update(self, *, q: np.ndarray, qd: np.ndarray, q_nominal: np.ndarray) -> Task:
        """This tick's rows from joint positions ``q`` (rad) and velocities ``qd`` (rad/s), (nu,)
        each, toward ``q_nominal``."""
        r = self.rows
        posture_rows(
            q=q, qd=qd, q_nominal=q_nominal, error=r.error, velocity_error=r.velocity_error
        )
        return r
