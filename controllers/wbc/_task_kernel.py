"""Compiled (numba) arithmetic of one control tick's tasks, for :mod:`controllers.wbc.tasks`.

Each task's desired acceleration is a critically damped PD on its error plus the reference's
feed-forward, minus ``Jdot qd``; from numpy every such line costs several microseconds of call
overhead on 3-vectors, so the arithmetic lives here (cached on disk after the first compile). The
tasks themselves (what their rows mean) are documented in :mod:`controllers.wbc.tasks`.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def _dot_row(mat, r, vec):
    s = 0.0
    for j in range(vec.shape[0]):
        s += mat[r, j] * vec[j]
    return s


@njit(cache=True)
def orientation_error(rot, rot_des, out):
    """Vee of the skew part of ``E = rot_des rot^T`` (sin(angle) * axis, world frame) into (3,)."""
    e = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            s = 0.0
            for p in range(3):
                s += rot_des[i, p] * rot[j, p]
            e[i, j] = s
    out[0] = 0.5 * (e[2, 1] - e[1, 2])
    out[1] = 0.5 * (e[0, 2] - e[2, 0])
    out[2] = 0.5 * (e[1, 0] - e[0, 1])


@njit(cache=True)
def task_accelerations(*, error, velocity_error, feedforward, bias, kp, kd, acc):
    """Desired accelerations ``feedforward + kp error + kd velocity_error - bias`` row by row."""
    for r in range(acc.shape[0]):
        acc[r] = feedforward[r] + kp[r] * error[r] + kd[r] * velocity_error[r] - bias[r]


@njit(cache=True)
def com_rows(
    *,
    jac,
    com_bias,
    com,
    com_vel,
    ref,
    w_xy,
    w_z,
    task_jac,
    error,
    velocity_error,
    feedforward,
    bias,
    weight,
):
    """The COM task's rows from its Jacobian (3, nv), ``Jdot qd`` (3,), state and (3, 3) reference
    [pos; vel; acc]."""
    for a in range(3):
        for j in range(jac.shape[1]):
            task_jac[a, j] = jac[a, j]
        error[a] = ref[0, a] - com[a]
        velocity_error[a] = ref[1, a] - com_vel[a]
        feedforward[a] = ref[2, a]
        bias[a] = com_bias[a]
    weight[0], weight[1], weight[2] = w_xy, w_xy, w_z


@njit(cache=True)
def orientation_rows(*, qvel, rot, rot_des, jac, jdot, error, velocity_error, bias):
    """An orientation task's rows from its rotational Jacobian ``jac`` and ``jdot`` (3, nv)."""
    orientation_error(rot, rot_des, error)
    for a in range(3):
        velocity_error[a] = -_dot_row(jac, a, qvel)
        bias[a] = _dot_row(jdot, a, qvel)


@njit(cache=True)
def foot_rows(*, qvel, pos, rot, ref, rot_des, jac, jdot, error, velocity_error, feedforward, bias):
    """A foot task's rows (position 0-2, orientation 3-5) from its Jacobian ``jac`` and ``jdot``
    (6, nv) and its (3, 3) position reference [pos; vel; acc]."""
    err = np.empty(3)
    orientation_error(rot, rot_des, err)
    for a in range(6):
        vel = _dot_row(jac, a, qvel)
        if a < 3:
            error[a] = ref[0, a] - pos[a]
            velocity_error[a] = ref[1, a] - vel
            feedforward[a] = ref[2, a]
        else:
            error[a] = err[a - 3]
            velocity_error[a] = -vel
        bias[a] = _dot_row(jdot, a, qvel)


@njit(cache=True)
def posture_rows(*, q, qd, q_nominal, error, velocity_error):
    """The posture task's rows: joint positions toward ``q_nominal``, joint velocities toward 0."""
    for i in range(q.shape[0]):
        error[i] = q_nominal[i] - q[i]
        velocity_error[i] = -qd[i]


@njit(cache=True)
def foot_acceleration(qvel, foot_jac, foot_jdot, damping, out):
    """Required sole acceleration ``-Jdot qd - damping J qd`` (6,) of a stance foot."""
    for a in range(6):
        out[a] = -_dot_row(foot_jdot, a, qvel) - damping * _dot_row(foot_jac, a, qvel)


@njit(cache=True)
def joint_acc_bounds(q, qd, q_lo, q_hi, horizon, lo, hi):
    """Accelerations keeping ``q + qd T + a T^2 / 2`` inside ``[q_lo, q_hi]`` (loose far from
    limits)."""
    scale = 2.0 / (horizon * horizon)
    for i in range(q.shape[0]):
        a_lo = scale * (q_lo[i] - q[i] - qd[i] * horizon)
        a_hi = scale * (q_hi[i] - q[i] - qd[i] * horizon)
        if a_lo > a_hi:  # both limits in reach: take the middle
            a_lo = a_hi = 0.5 * (a_lo + a_hi)
        lo[i], hi[i] = a_lo, a_hi
