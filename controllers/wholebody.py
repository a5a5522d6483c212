"""Task-space inverse-dynamics QP for a floating-base robot, solved with OSQP.

Decision variables ``x = [qdd (nv), w_1, ..., w_nf]``: generalized accelerations and, for each foot
in contact, the ground wrench ``w = [F (3), M (3)]`` (world frame) acting at its sole centre.
Torques are not variables: they follow from the actuated rows of the equations of motion,
``tau = M_a qdd + h_a - J_a^T w``, so torque limits are linear inequalities on ``x``. The QP is

    min  ||W^(1/2) (J qdd - a)||^2 + w_qdd ||qdd||^2 + w_f ||w||^2      (stacked tasks J, a, W)
    s.t. M_u qdd + h_u = J_u^T w              floating-base rows (Newton-Euler of the whole robot)
         J_foot qdd = a_foot                  each stance foot does not accelerate (no slip)
         |F_x|, |F_y| <= mu F_z               linearized friction pyramid (unilateral: F_z >= 0)
         centre of pressure in the sole       -x_back F_z <= -M_y' <= x_front F_z,
                                              |M_x'| <= y_half F_z (M' = moment in the foot
                                              frame); ``hold_cop`` shrinks the rectangle to
                                              the sole centre: the HLIP's point foot
         |M_z| <= mu_torsion F_z              torsional friction
         tau_min <= M_a qdd + h_a - J_a^T w <= tau_max

``h = qfrc_bias - qfrc_passive`` (Coriolis, gravity, joint damping). For a given number of feet the
sparsity pattern is fixed: :class:`QpBuilder` writes each tick's numbers into preallocated dense
arrays (the problem stays inspectable by tests), and :class:`WholeBodyQP` sets OSQP up once, then
only updates ``Px``, ``q``, ``Ax``, ``l``, ``u`` and warm-starts from the previous solution.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import osqp
from scipy import sparse

_INF = 1e20  # OSQP's infinity
ROWS_PER_FOOT = 6 + 4 + 4 + 2  # no-slip, friction, centre of pressure, torsion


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
    l: np.ndarray  # (m,)  # noqa: E741  (OSQP's name for the lower bounds)
    u: np.ndarray  # (m,)


class QpBuilder:
    """Assembles the QP of the module docstring into preallocated arrays.

    Args:
      nv: number of dofs (the first 6 are the floating base).
      n_feet: feet in contact.
      act_dofs: (nu,) dof driven by each actuator (gear-1 motors).
      tau_lo, tau_hi: (nu,) torque limits, N m.
      mu: friction pyramid coefficient (an inner approximation of the simulated cone).
      mu_torsion: torsional friction length, m.
      w_qdd, w_force: Tikhonov regularization weights.
    """

    def __init__(
        self,
        nv: int,
        n_feet: int,
        act_dofs: np.ndarray,
        tau_lo: np.ndarray,
        tau_hi: np.ndarray,
        mu: float,
        mu_torsion: float = 0.02,
        w_qdd: float = 1e-4,
        w_force: float = 1e-6,
    ):
        self.nv, self.n_feet = nv, n_feet
        self.act_dofs = np.asarray(act_dofs)
        self.tau_lo, self.tau_hi = np.asarray(tau_lo, float), np.asarray(tau_hi, float)
        self.mu, self.mu_torsion = mu, mu_torsion
        self.n = nv + 6 * n_feet
        self.m = 6 + ROWS_PER_FOOT * n_feet + len(act_dofs)
        self._reg = np.concatenate([np.full(nv, w_qdd), np.full(6 * n_feet, w_force)])
        self.P = np.zeros((self.n, self.n))
        self.q = np.zeros(self.n)
        self.A = np.zeros((self.m, self.n))
        self.l = np.zeros(self.m)
        self.u = np.zeros(self.m)
        self._jc = np.zeros((6 * n_feet, nv))
        for i in range(n_feet):  # constant rows: friction pyramid and torsion
            row, f = self._foot_row(i), nv + 6 * i
            for j, (axis, sign) in enumerate([(0, -1.0), (0, 1.0), (1, -1.0), (1, 1.0)]):
                self.A[row + 6 + j, f + axis] = sign
                self.A[row + 6 + j, f + 2] = mu
            self.A[row + 14, f + 5], self.A[row + 14, f + 2] = -1.0, mu_torsion
            self.A[row + 15, f + 5], self.A[row + 15, f + 2] = 1.0, mu_torsion
            self.l[row + 6 : row + 16], self.u[row + 6 : row + 16] = 0.0, _INF

    @staticmethod
    def _foot_row(i: int) -> int:
        return 6 + ROWS_PER_FOOT * i

    def build(
        self,
        mass: np.ndarray,
        bias: np.ndarray,
        task_jac: np.ndarray,
        task_acc: np.ndarray,
        task_weight: np.ndarray,
        contacts: list[Contact],
    ) -> QpProblem:
        """One tick's problem.

        Args:
          mass: (nv, nv) joint-space inertia (armature included).
          bias: (nv,) ``qfrc_bias - qfrc_passive``.
          task_jac: (k, nv) stacked task Jacobians.
          task_acc: (k,) desired task accelerations minus ``Jdot qd``.
          task_weight: (k,) weights.
          contacts: the ``n_feet`` feet in contact.
        """
        nv, act = self.nv, self.act_dofs
        if len(contacts) != self.n_feet:
            raise ValueError(f"builder is for {self.n_feet} feet, got {len(contacts)}")
        wj = task_jac * task_weight[:, None]
        self.P[:nv, :nv] = task_jac.T @ wj
        self.P[np.diag_indices(self.n)] += self._reg
        self.q[:nv] = -(wj.T @ task_acc)
        A, lo, hi, jc = self.A, self.l, self.u, self._jc
        for i, c in enumerate(contacts):
            jc[6 * i : 6 * i + 6] = c.jac
        # Floating-base Newton-Euler rows: M_u qdd - J_u^T w = -h_u.
        A[:6, :nv] = mass[:6]
        A[:6, nv:] = -jc[:, :6].T
        lo[:6] = hi[:6] = -bias[:6]
        for i, c in enumerate(contacts):
            row, f = self._foot_row(i), nv + 6 * i
            A[row : row + 6, :nv] = c.jac  # no slip: the sole frame does not accelerate
            lo[row : row + 6] = hi[row : row + 6] = c.acc
            # Centre of pressure: foot-frame moments M' = R^T M within the (shrunken) sole
            # rectangle.
            xf, xb, yh = (0.0, 0.0, 0.0) if c.hold_cop else (c.x_front, c.x_back, c.y_half)
            mx, my = c.rot[:, 0], c.rot[:, 1]  # M'_x = mx . M, M'_y = my . M
            cop = row + 10
            A[cop, f + 3 : f + 6], A[cop, f + 2] = -my, xf  # -M'_y <= x_front F_z
            A[cop + 1, f + 3 : f + 6], A[cop + 1, f + 2] = my, xb  # M'_y <= x_back F_z
            A[cop + 2, f + 3 : f + 6], A[cop + 2, f + 2] = -mx, yh  # M'_x <= y_half F_z
            A[cop + 3, f + 3 : f + 6], A[cop + 3, f + 2] = mx, yh  # -M'_x <= y_half F_z
            lo[cop : cop + 4], hi[cop : cop + 4] = 0.0, _INF
        # Torque limits: tau = M_a qdd + h_a - J_a^T w.
        row = self._foot_row(self.n_feet)
        A[row:, :nv] = mass[act]
        A[row:, nv:] = -jc[:, act].T
        lo[row:], hi[row:] = self.tau_lo - bias[act], self.tau_hi - bias[act]
        return QpProblem(self.P, self.q, A, lo, hi)

    def torques(self, x: np.ndarray, mass: np.ndarray, bias: np.ndarray) -> np.ndarray:
        """Actuator torques ``M_a qdd + h_a - J_a^T w`` of a solution ``x`` (uses the last build's
        J)."""
        act = self.act_dofs
        return mass[act] @ x[: self.nv] + bias[act] - self._jc[:, act].T @ x[self.nv :]

    def sparsity(self) -> tuple[np.ndarray, np.ndarray]:
        """Boolean masks of every entry of ``P`` (upper triangle) and ``A`` that can be nonzero."""
        nv, n = self.nv, self.n
        p_mask = np.zeros((n, n), dtype=bool)
        p_mask[:nv, :nv] = np.triu(np.ones((nv, nv), dtype=bool))
        p_mask[np.diag_indices(n)] = True
        a_mask = np.zeros((self.m, n), dtype=bool)
        a_mask[:6] = True
        for i in range(self.n_feet):
            row, f = self._foot_row(i), nv + 6 * i
            a_mask[row : row + 6, :nv] = True
            a_mask[row + 6 : row + 10, f : f + 3] = True
            a_mask[row + 10 : row + 14, f + 2 : f + 6] = True
            a_mask[row + 14 : row + 16, [f + 2, f + 5]] = True
        a_mask[self._foot_row(self.n_feet) :] = True
        return p_mask, a_mask


class WholeBodyQP:
    """OSQP solver for one :class:`QpBuilder`'s problems (fixed sparsity pattern).

    Every entry that can be nonzero is stored (explicit zeros included), so the pattern never
    changes: OSQP is set up on the first call, afterwards only updated and warm-started.
    """

    def __init__(self, builder: QpBuilder, eps: float = 1e-4, max_iter: int = 400):
        p_mask, a_mask = builder.sparsity()
        self._p_shape, self._a_shape = p_mask.shape, a_mask.shape
        self._p_idx = _csc_order(p_mask)
        self._a_idx = _csc_order(a_mask)
        self._p_flat = np.ravel_multi_index(self._p_idx, p_mask.shape)
        self._a_flat = np.ravel_multi_index(self._a_idx, a_mask.shape)
        # One Ruiz scaling pass instead of OSQP's default ten: each matrix update re-scales, and one
        # pass suffices for these small problems (~25% faster ticks). Unscaled (scaling=0) would
        # make a restored snapshot repeat bit for bit (scaling depends on the update history) but
        # fails to converge within max_iter on several ticks per step, so restored branches agree to
        # ~1e-10.
        self._settings = dict(
            verbose=False,
            eps_abs=eps,
            eps_rel=eps,
            max_iter=max_iter,
            polishing=False,
            warm_starting=True,
            adaptive_rho=True,
            scaling=1,
        )
        self._solver = None
        self._last = None  # (x, y) of the last solve: the next warm start
        self.n = builder.n

    def warm_state(self):
        """The solver state a branch needs: last primal/dual solution and OSQP's adapted rho."""
        if self._last is None:
            return None
        return self._last[0].copy(), self._last[1].copy(), self._solver._solver.get_settings().rho

    def set_warm_state(self, warm) -> None:
        """Return to a :meth:`warm_state` copy (the next solve starts where that one would have)."""
        if warm is not None and self._solver is not None:
            x, y, rho = warm
            self._solver._solver.update_rho(rho)
            self._last = (x.copy(), y.copy())

    def solve(self, problem: QpProblem) -> tuple[np.ndarray, str, int]:
        """Solve one tick; returns ``(x, status, iterations)``; ``x`` is zeros if OSQP returned
        none."""
        px = problem.P.take(self._p_flat)
        ax = problem.A.take(self._a_flat)
        if self._solver is None:
            self._solver = osqp.OSQP()
            self._solver.setup(
                P=_csc(px, self._p_idx, self._p_shape),
                q=problem.q,
                A=_csc(ax, self._a_idx, self._a_shape),
                l=problem.l,
                u=problem.u,
                **self._settings,
            )
        else:  # the extension's own update: the wrapper's bookkeeping costs more than the update
            self._solver._solver.update_data_vec(q=problem.q, l=problem.l, u=problem.u)
            self._solver._solver.update_data_mat(P_x=px, P_i=None, A_x=ax, A_i=None)
        # The extension's solve: the wrapper's result object and deprecation warning cost ~30 us a
        # call.
        ext = self._solver._solver
        if (
            self._last is not None
        ):  # explicit warm start: the iterate is a function of (x, y) alone,
            ext.warm_start(x=self._last[0], y=self._last[1])  # so a restored branch repeats exactly
        ext.solve()
        solution, info = ext.solution, ext.info
        x, y = (
            solution.x,
            solution.y,
        )  # fresh arrays on every access (the extension copies them out)
        self._last = (x.copy(), y)  # x is also returned: the warm start keeps its own copy
        if not math.isfinite(x.dot(x)):  # a NaN anywhere makes it NaN; far cheaper than isfinite
            x = np.zeros(self.n)
        return x, info.status, int(info.iter)


def _csc_order(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rows, cols) of the mask's entries in CSC data order (column by column)."""
    cols, rows = np.nonzero(mask.T)
    return rows, cols


def _csc(data: np.ndarray, idx, shape) -> sparse.csc_matrix:
    rows, cols = idx
    indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=shape[1]))])
    return sparse.csc_matrix((data, rows, indptr), shape=shape)
