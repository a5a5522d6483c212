"""Task-space inverse-dynamics QP for a floating-base robot, solved with OSQP.

Decision variables ``x = [qdd (nv), w_1, ..., w_nf]``: generalized accelerations and, for each foot in
contact, the ground wrench ``w = [F (3), M (3)]`` (world frame) acting at its sole centre. Torques are not
variables: they follow from the actuated rows of the equations of motion,
``tau = M_a qdd + h_a - J_a^T w``, so torque limits are linear inequalities on ``x``. The QP is

    min  sum_i w_i ||J_i qdd - a_i||^2 + w_qdd ||qdd||^2 + w_f ||w||^2
    s.t. M_u qdd + h_u = J_u^T w              floating-base rows (Newton-Euler of the whole robot)
         J_foot qdd = a_foot                  each stance foot does not accelerate (no slip)
         |F_x|, |F_y| <= mu F_z               linearized friction pyramid (unilateral: F_z >= 0)
         centre of pressure in the sole       -x_back F_z <= -M_y' <= x_front F_z, |M_x'| <= y_half F_z
                                              (M' = moment in the foot frame); ``hold_cop`` shrinks the
                                              rectangle to the sole centre: the HLIP's point foot
         |M_z| <= mu_torsion F_z              torsional friction
         tau_min <= M_a qdd + h_a - J_a^T w <= tau_max

``h = qfrc_bias - qfrc_passive`` (Coriolis, gravity, joint damping). For a given number of feet the
sparsity pattern is fixed, so the OSQP problem is set up once; each tick only updates ``Px``, ``q``,
``Ax``, ``l``, ``u`` and warm-starts from the previous solution. Building the problem (:func:`build_qp`)
is separate from solving it (:class:`WholeBodyQP`) so tests can inspect it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import osqp
from scipy import sparse

_INF = 1e20  # OSQP's infinity
ROWS_PER_FOOT = 6 + 4 + 4 + 2  # no-slip, friction, centre of pressure, torsion


class Task(NamedTuple):
    """A least-squares acceleration task ``weight ||J qdd - acc||^2``."""

    jac: np.ndarray  # (k, nv)
    acc: np.ndarray  # (k,) desired task acceleration minus Jdot qd
    weight: np.ndarray | float  # scalar or (k,)


class Contact(NamedTuple):
    """A foot in flat contact, described at its sole centre."""

    jac: np.ndarray  # (6, nv) [translational; rotational] Jacobian of the sole frame
    acc: np.ndarray  # (6,) required sole acceleration (-Jdot qd, plus drift damping)
    rot: np.ndarray  # (3, 3) sole frame orientation (columns: foot x, y, z in world)
    hold_cop: bool  # True: centre of pressure held at the sole centre
    x_front: float = 0.09  # sole extent ahead of the centre, m
    x_back: float = 0.09  # sole extent behind the centre, m
    y_half: float = 0.045  # half sole width, m


class QpProblem(NamedTuple):
    """Dense form of one tick's QP (only the upper triangle of ``P`` is used)."""

    P: np.ndarray  # (n, n)
    q: np.ndarray  # (n,)
    A: np.ndarray  # (m, n)
    l: np.ndarray  # (m,)
    u: np.ndarray  # (m,)


def build_qp(mass: np.ndarray, bias: np.ndarray, act_dofs: np.ndarray, tau_lo: np.ndarray,
             tau_hi: np.ndarray, tasks: list[Task], contacts: list[Contact], mu: float,
             mu_torsion: float = 0.02, w_qdd: float = 1e-4, w_force: float = 1e-6) -> QpProblem:
    """Assemble the dense QP of the module docstring.

    Args:
      mass: (nv, nv) joint-space inertia (armature included).
      bias: (nv,) ``qfrc_bias - qfrc_passive``.
      act_dofs: (nu,) dof driven by each actuator (gear-1 motors).
      tau_lo, tau_hi: (nu,) torque limits, N m.
      tasks: least-squares acceleration tasks.
      contacts: feet in contact.
      mu: friction pyramid coefficient (an inner approximation of the simulated cone).
      mu_torsion: torsional friction length, m.
      w_qdd, w_force: Tikhonov regularization weights.
    """
    nv, nf = mass.shape[0], len(contacts)
    n = nv + 6 * nf
    P = np.zeros((n, n))
    q = np.zeros(n)
    for task in tasks:
        w = np.broadcast_to(np.asarray(task.weight, dtype=float), task.acc.shape)
        wj = task.jac * w[:, None]
        P[:nv, :nv] += task.jac.T @ wj
        q[:nv] -= wj.T @ task.acc
    P[np.arange(nv), np.arange(nv)] += w_qdd
    P[np.arange(nv, n), np.arange(nv, n)] += w_force

    m = 6 + ROWS_PER_FOOT * nf + len(act_dofs)
    A, lo, hi = np.zeros((m, n)), np.zeros(m), np.zeros(m)
    jc = np.concatenate([c.jac for c in contacts], axis=0) if nf else np.zeros((0, nv))  # (6 nf, nv)
    # Floating-base Newton-Euler rows: M_u qdd - J_u^T w = -h_u.
    A[:6, :nv] = mass[:6]
    A[:6, nv:] = -jc[:, :6].T
    lo[:6] = hi[:6] = -bias[:6]
    row = 6
    for i, c in enumerate(contacts):
        f = nv + 6 * i  # first column of this foot's wrench
        # No slip: the sole frame does not accelerate.
        A[row:row + 6, :nv] = c.jac
        lo[row:row + 6] = hi[row:row + 6] = c.acc
        # Friction pyramid: mu F_z -+ F_x >= 0, mu F_z -+ F_y >= 0.
        for j, (axis, sign) in enumerate([(0, -1.0), (0, 1.0), (1, -1.0), (1, 1.0)]):
            A[row + 6 + j, f + axis] = sign
            A[row + 6 + j, f + 2] = mu
        lo[row + 6:row + 10], hi[row + 6:row + 10] = 0.0, _INF
        # Centre of pressure: foot-frame moments M' = R^T M bounded by the (shrunken) sole rectangle.
        xf, xb, yh = (0.0, 0.0, 0.0) if c.hold_cop else (c.x_front, c.x_back, c.y_half)
        mx, my = c.rot[:, 0], c.rot[:, 1]  # M'_x = mx . M, M'_y = my . M
        cop = row + 10
        A[cop, f + 3:f + 6], A[cop, f + 2] = -my, xf  # -M'_y <= x_front F_z
        A[cop + 1, f + 3:f + 6], A[cop + 1, f + 2] = my, xb  # M'_y <= x_back F_z
        A[cop + 2, f + 3:f + 6], A[cop + 2, f + 2] = -mx, yh  # M'_x <= y_half F_z
        A[cop + 3, f + 3:f + 6], A[cop + 3, f + 2] = mx, yh  # -M'_x <= y_half F_z
        lo[cop:cop + 4], hi[cop:cop + 4] = 0.0, _INF
        # Torsion: |M_z| <= mu_torsion F_z.
        A[cop + 4, f + 5], A[cop + 4, f + 2] = -1.0, mu_torsion
        A[cop + 5, f + 5], A[cop + 5, f + 2] = 1.0, mu_torsion
        lo[cop + 4:cop + 6], hi[cop + 4:cop + 6] = 0.0, _INF
        row += ROWS_PER_FOOT
    # Torque limits: tau = M_a qdd + h_a - J_a^T w.
    A[row:, :nv] = mass[act_dofs]
    A[row:, nv:] = -jc[:, act_dofs].T
    lo[row:], hi[row:] = tau_lo - bias[act_dofs], tau_hi - bias[act_dofs]
    return QpProblem(P, q, A, lo, hi)


def torques_from(x: np.ndarray, mass: np.ndarray, bias: np.ndarray, act_dofs: np.ndarray,
                 contacts: list[Contact]) -> np.ndarray:
    """Actuator torques ``M_a qdd + h_a - J_a^T w`` of a QP solution ``x``."""
    nv = mass.shape[0]
    tau = mass[act_dofs] @ x[:nv] + bias[act_dofs]
    if contacts:
        jc = np.concatenate([c.jac for c in contacts], axis=0)
        tau -= jc[:, act_dofs].T @ x[nv:]
    return tau


def sparsity(nv: int, n_feet: int, nu: int) -> tuple[np.ndarray, np.ndarray]:
    """Boolean masks of every entry of ``P`` (upper triangle) and ``A`` that can be nonzero."""
    n = nv + 6 * n_feet
    p_mask = np.zeros((n, n), dtype=bool)
    p_mask[:nv, :nv] = np.triu(np.ones((nv, nv), dtype=bool))
    p_mask[np.arange(nv, n), np.arange(nv, n)] = True
    a_mask = np.zeros((6 + ROWS_PER_FOOT * n_feet + nu, n), dtype=bool)
    a_mask[:6] = True
    row = 6
    for i in range(n_feet):
        f = nv + 6 * i
        a_mask[row:row + 6, :nv] = True
        a_mask[row + 6:row + 10, f:f + 3] = True
        a_mask[row + 10:row + 14, f + 2:f + 6] = True
        a_mask[row + 14:row + 16, f + 2] = True
        a_mask[row + 14:row + 16, f + 5] = True
        row += ROWS_PER_FOOT
    a_mask[row:] = True
    return p_mask, a_mask


class WholeBodyQP:
    """OSQP solver for :func:`build_qp` problems with a fixed number of feet in contact.

    The pattern stores every entry that can be nonzero (explicit zeros included), so it never changes:
    OSQP is set up on the first call, afterwards only updated and warm-started.
    """

    def __init__(self, nv: int, n_feet: int, nu: int, eps: float = 1e-4, max_iter: int = 400):
        self.n = nv + 6 * n_feet
        p_mask, a_mask = sparsity(nv, n_feet, nu)
        self._p_mask, self._a_mask = p_mask, a_mask
        self._p_idx = _csc_order(p_mask)
        self._a_idx = _csc_order(a_mask)
        self._settings = dict(verbose=False, eps_abs=eps, eps_rel=eps, max_iter=max_iter,
                              polishing=False, warm_starting=True, adaptive_rho=True)
        self._solver = None

    def solve(self, problem: QpProblem) -> tuple[np.ndarray, str, int]:
        """Solve one tick; returns ``(x, status, iterations)``; ``x`` is zeros if OSQP returned none."""
        if self._solver is None:
            self._solver = osqp.OSQP()
            self._solver.setup(P=_csc(problem.P, self._p_mask, self._p_idx), q=problem.q,
                               A=_csc(problem.A, self._a_mask, self._a_idx), l=problem.l, u=problem.u,
                               **self._settings)
        else:
            self._solver.update(q=problem.q, l=problem.l, u=problem.u, Px=problem.P[self._p_idx],
                                Ax=problem.A[self._a_idx])
        result = self._solver.solve()
        x = result.x
        if x is None or not np.all(np.isfinite(x)):
            x = np.zeros(self.n)
        return x, result.info.status, int(result.info.iter)


def _csc_order(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the mask's entries in CSC data order (column by column)."""
    cols, rows = np.nonzero(mask.T)
    return rows, cols


def _csc(dense: np.ndarray, mask: np.ndarray, idx) -> sparse.csc_matrix:
    rows, cols = idx
    indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=mask.shape[1]))])
    return sparse.csc_matrix((dense[rows, cols], rows, indptr), shape=mask.shape)
