"""Compiled (numba) assembly of the reduced single-support QP of :mod:`controllers.wbc.reduced`.

Assembling the problem takes a few dozen products of matrices no larger than 24 x 18; from numpy
each costs microseconds of call overhead, which made the assembly the most expensive part of a
control tick. This kernel does the same arithmetic in one compiled call (cached on disk after the
first compile). The math is documented in :mod:`controllers.wbc.reduced`; tests check the result
against the full QP.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def assemble(
    *,
    jac,
    foot_acc,
    rot,
    hold_cop,
    sole,
    mass,
    bias,
    act,
    task_jac,
    task_acc,
    task_w,
    w_qdd,
    w_force,
    wrench_rows,
    tau_lo,
    tau_hi,
    inf,
    x_map,
    t0b,
    G,
    g0,
    E,
    e0,
    P,
    q,
    A,
    lo,
    hi,
):
    """Fill the reduced QP (P, q, A, lo, hi) and the maps qdd = T z + t0, w = G z + g0, tau = E z +
    e0.

    ``wrench_rows`` (10, 6) holds the constant friction and torsion rows (rows 0-3 and 8-9); rows
    4-7 (centre of pressure) are written here. ``A``'s rows 10.. are torques then joint
    accelerations; the joint-acceleration rows and their bounds are left to the caller.
    """
    nv = mass.shape[0]
    nz = nv - 6
    nu = act.shape[0]
    k = task_jac.shape[0]
    # Inverse of the free-joint block [[I, B], [0, R]]: [[I, -B R^T], [0, R^T]].
    inv = np.zeros((6, 6))
    for i in range(3):
        inv[i, i] = 1.0
        for j in range(3):
            inv[3 + i, 3 + j] = jac[3 + j, 3 + i]
    for i in range(3):
        for j in range(3):
            s = 0.0
            for p in range(3):
                s += jac[i, 3 + p] * jac[3 + j, 3 + p]
            inv[i, 3 + j] = -s
    # x_map = -inv @ J_j, t0b = inv @ a_f.
    for i in range(6):
        s = 0.0
        for p in range(6):
            s += inv[i, p] * foot_acc[p]
        t0b[i] = s
        for j in range(nz):
            s = 0.0
            for p in range(6):
                s += inv[i, p] * jac[p, 6 + j]
            x_map[i, j] = -s
    # G = inv^T (M_bb x_map + M_bj), g0 = inv^T (M_bb t0b + h_b).
    mu_t = np.zeros((6, nz))
    mu_0 = np.zeros(6)
    for i in range(6):
        s0 = bias[i]
        for p in range(6):
            s0 += mass[i, p] * t0b[p]
        mu_0[i] = s0
        for j in range(nz):
            s = mass[i, 6 + j]
            for p in range(6):
                s += mass[i, p] * x_map[p, j]
            mu_t[i, j] = s
    for i in range(6):
        s0 = 0.0
        for p in range(6):
            s0 += inv[p, i] * mu_0[p]
        g0[i] = s0
        for j in range(nz):
            s = 0.0
            for p in range(6):
                s += inv[p, i] * mu_t[p, j]
            G[i, j] = s
    # E = M_a T - J_a^T G, e0 = M_a t0 + h_a - J_a^T g0 (actuator order).
    for r in range(nu):
        d = act[r]
        s0 = bias[d]
        for p in range(6):
            s0 += mass[d, p] * t0b[p] - jac[p, d] * g0[p]
        e0[r] = s0
        for j in range(nz):
            s = mass[d, 6 + j]
            for p in range(6):
                s += mass[d, p] * x_map[p, j] - jac[p, d] * G[p, j]
            E[r, j] = s
    # Objective.
    jt = np.empty((k, nz))
    rt = np.empty(k)
    for r in range(k):
        s0 = -task_acc[r]
        for p in range(6):
            s0 += task_jac[r, p] * t0b[p]
        rt[r] = s0
        for j in range(nz):
            s = task_jac[r, 6 + j]
            for p in range(6):
                s += task_jac[r, p] * x_map[p, j]
            jt[r, j] = s
    for i in range(nz):
        s0 = 0.0
        for r in range(k):
            s0 += jt[r, i] * task_w[r] * rt[r]
        for p in range(6):
            s0 += w_qdd * x_map[p, i] * t0b[p] + w_force * G[p, i] * g0[p]
        q[i] = s0
        for j in range(i, nz):
            s = 0.0
            for r in range(k):
                s += jt[r, i] * task_w[r] * jt[r, j]
            for p in range(6):
                s += w_qdd * x_map[p, i] * x_map[p, j] + w_force * G[p, i] * G[p, j]
            if i == j:
                s += w_qdd
            P[i, j] = s
            P[j, i] = s
    # Wrench rows C w >= 0 with the centre-of-pressure rows for this foot's orientation.
    if hold_cop:
        xf, xb, yh = 0.0, 0.0, 0.0
    else:
        xf, xb, yh = sole[0], sole[1], sole[2]
    for a in range(3):
        wrench_rows[4, 3 + a] = -rot[a, 1]
        wrench_rows[5, 3 + a] = rot[a, 1]
        wrench_rows[6, 3 + a] = -rot[a, 0]
        wrench_rows[7, 3 + a] = rot[a, 0]
    wrench_rows[4, 2], wrench_rows[5, 2], wrench_rows[6, 2], wrench_rows[7, 2] = xf, xb, yh, yh
    for r in range(10):
        s0 = 0.0
        for p in range(6):
            s0 += wrench_rows[r, p] * g0[p]
        lo[r] = -s0
        hi[r] = inf
        for j in range(nz):
            s = 0.0
            for p in range(6):
                s += wrench_rows[r, p] * G[p, j]
            A[r, j] = s
    if hold_cop:  # the paired centre-of-pressure rows are equalities: state them as such
        hi[4] = lo[4]
        lo[5], hi[5] = -inf, inf
        hi[6] = lo[6]
        lo[7], hi[7] = -inf, inf
    for r in range(nu):
        for j in range(nz):
            A[10 + r, j] = E[r, j]
        lo[10 + r] = tau_lo[r] - e0[r]
        hi[10 + r] = tau_hi[r] - e0[r]
