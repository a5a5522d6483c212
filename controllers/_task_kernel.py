"""Compiled (numba) arithmetic of one control tick's tasks, for :mod:`controllers.wbc`.

Each task's desired acceleration is a critically damped PD on its error plus the reference's
feed-forward, minus ``Jdot qd``; from numpy every such line costs several microseconds of call
overhead on 3-vectors, so the arithmetic lives here (cached on disk after the first compile). The
layout of the stacked task rows is documented in :mod:`controllers.wbc`.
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
def _orientation_error(rot, rot_des, out):
    # vee of the skew part of E = rot_des rot^T (sin(angle) * axis, world frame)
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
def fill_tasks(
    qvel,
    com_jac,
    com,
    com_vel,
    ref_com,
    com_bias,
    com_gains,
    torso_jac,
    torso_jdot,
    torso_rot,
    rot_des,
    torso_gains,
    has_swing,
    swing_jac,
    swing_jdot,
    swing_pos,
    swing_rot,
    ref_swing,
    swing_gains,
    q_joint,
    qd_joint,
    q_nominal,
    posture_gains,
    jac,
    acc,
    w,
):
    """Write the stacked task rows: COM (0-2), torso (3-5), swing foot (6-11), posture (12-).

    ``ref_com``/``ref_swing`` are (3, 3) [pos; vel; acc]. Gains are [kp, kd, weight] (COM:
    [kp, kd, w_xy, w_z]). The posture rows of ``jac`` are constant and set by the caller.
    """
    nv = qvel.shape[0]
    kp, kd = com_gains[0], com_gains[1]
    for a in range(3):
        for j in range(nv):
            jac[a, j] = com_jac[a, j]
        acc[a] = (
            ref_com[2, a]
            + kp * (ref_com[0, a] - com[a])
            + kd * (ref_com[1, a] - com_vel[a])
            - com_bias[a]
        )
    w[0], w[1], w[2] = com_gains[2], com_gains[2], com_gains[3]
    err = np.empty(3)
    _orientation_error(torso_rot, rot_des, err)
    kp, kd = torso_gains[0], torso_gains[1]
    for a in range(3):
        for j in range(nv):
            jac[3 + a, j] = torso_jac[3 + a, j]
        acc[3 + a] = (
            kp * err[a] - kd * _dot_row(torso_jac, 3 + a, qvel) - _dot_row(torso_jdot, 3 + a, qvel)
        )
        w[3 + a] = torso_gains[2]
    if has_swing:
        _orientation_error(swing_rot, rot_des, err)
        kp, kd = swing_gains[0], swing_gains[1]
        for a in range(6):
            for j in range(nv):
                jac[6 + a, j] = swing_jac[a, j]
            vel = _dot_row(swing_jac, a, qvel)
            if a < 3:
                target = (
                    ref_swing[2, a]
                    + kp * (ref_swing[0, a] - swing_pos[a])
                    + kd * (ref_swing[1, a] - vel)
                )
            else:
                target = kp * err[a - 3] - kd * vel
            acc[6 + a] = target - _dot_row(swing_jdot, a, qvel)
            w[6 + a] = swing_gains[2]
    else:
        for a in range(6):
            for j in range(nv):
                jac[6 + a, j] = 0.0
            acc[6 + a] = 0.0
            w[6 + a] = 0.0
    kp, kd = posture_gains[0], posture_gains[1]
    for i in range(q_joint.shape[0]):
        acc[12 + i] = kp * (q_nominal[i] - q_joint[i]) - kd * qd_joint[i]
        w[12 + i] = posture_gains[2]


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
