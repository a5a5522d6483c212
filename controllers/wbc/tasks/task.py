"""A task: an error and a Jacobian, turned into rows of the whole-body QP's least-squares objective.

A task of ``m`` rows asks for the acceleration ``J qdd`` of some quantity of the robot (the COM, a
frame, the joint positions) to follow a critically damped PD on its error plus the reference's
feed-forward:

    min_qdd  sum_r  weight_r (J_r qdd - acc_r)^2,
    acc = feedforward + kp error + kd velocity_error - bias,       bias = Jdot qd.

Each task class (:mod:`.com`, :mod:`.orientation`, :mod:`.foot`, :mod:`.posture`) writes its
rows' numbers into a :class:`Task` every tick; :class:`TaskStack` holds the rows of all tasks one
below the other, and :meth:`TaskStack.objective` turns them into the stacked objective that the QP
builders take.
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from controllers.wbc._task_kernel import task_accelerations


class Task(NamedTuple):
    """One task's ``m`` rows (views into a :class:`TaskStack`'s arrays)."""

    error: np.ndarray  # (m,) reference minus measured quantity (m, rad)
    jacobian: np.ndarray  # (m, nv) d(quantity)/d(qvel)
    velocity_error: np.ndarray  # (m,) reference velocity minus J qd
    feedforward: np.ndarray  # (m,) reference acceleration
    bias: np.ndarray  # (m,) Jdot qd
    kp: np.ndarray  # (m,) stiffness, 1/s^2
    kd: np.ndarray  # (m,) damping, 1/s
    weight: np.ndarray  # (m,)


class Objective(NamedTuple):
    """The stacked least-squares objective ``sum_r weight_r (jacobian_r qdd - acc_r)^2``."""

    jacobian: np.ndarray  # (k, nv)
    acc: np.ndarray  # (k,) desired accelerations minus Jdot qd
    weight: np.ndarray  # (k,)


class TaskStack:
    """The rows of named tasks stacked in one objective, each task's rows after the previous one's.

    Args:
      nv: number of dofs.
      sizes: ``(name, m)`` of each task in row order.
    """

    def __init__(self, nv: int, sizes: list[tuple[str, int]]):
        k = sum(m for _, m in sizes)
        self._stacked = Task(
            *(np.zeros((k, nv)) if f == "jacobian" else np.zeros(k) for f in Task._fields)
        )
        self._acc = np.zeros(k)
        self.tasks: dict[str, Task] = {}
        row = 0
        for name, m in sizes:
            self.tasks[name] = Task(*(a[row : row + m] for a in self._stacked))
            row += m

    def __getitem__(self, name: str) -> Task:
        return self.tasks[name]

    def objective(self) -> Objective:
        """Every task's desired accelerations from its current rows, as the stacked objective (the
        stack's own arrays: valid until the next call)."""
        s = self._stacked
        task_accelerations(
            error=s.error,
            velocity_error=s.velocity_error,
            feedforward=s.feedforward,
            bias=s.bias,
            kp=s.kp,
            kd=s.kd,
            acc=self._acc,
        )
        return Objective(s.jacobian, self._acc, s.weight)


def site_jacobians(model, data, site: int, jacp, jacr, jdotp, jdotr) -> None:
    """A site's translational and rotational Jacobians (3, nv) and their time derivatives into the
    given buffers (None: that part is not computed)."""
    mujoco.mj_jacSite(model, data, jacp, jacr, site)
    mujoco.mj_jacDot(model, data, jdotp, jdotr, data.site_xpos[site], model.site_bodyid[site])
