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
arrays (the problem stays inspectable by tests); the solver (:mod:`controllers.wbc.solver`) sets
OSQP up once, then only updates the numbers.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from controllers.wbc.tasks import Objective

INF = 1e20  # OSQP's infinity
# Each foot's block of constraint rows: no slip (6), friction pyramid (4), centre of pressure (4),
# torsion (2), at these offsets from the block's first row.
FRICTION_ROWS = 6
COP_ROWS = FRICTION_ROWS + 4
TORSION_ROWS = COP_ROWS + 4
ROWS_PER_FOOT = TORSION_ROWS + 2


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
                self.A[row + FRICTION_ROWS + j, f + axis] = sign
                self.A[row + FRICTION_ROWS + j, f + 2] = mu
            self.A[row + TORSION_ROWS, f + 5], self.A[row + TORSION_ROWS, f + 2] = -1.0, mu_torsion
            self.A[row + TORSION_ROWS + 1, f + 5], self.A[row + TORSION_ROWS + 1, f + 2] = (
                1.0,
                mu_torsion,
            )
            friction = slice(row + FRICTION_ROWS, row + ROWS_PER_FOOT)  # and the torsion rows
            self.l[friction], self.u[friction] = 0.0, INF

    @staticmethod
    def _foot_row(i: int) -> int:
        return 6 + ROWS_PER_FOOT * i

    def build(
        self,
        *,
        mass: np.ndarray,
        bias: np.ndarray,
        objective: Objective,
        contacts: list[Contact],
    ) -> QpProblem:
        """One tick's problem.

        Args:
          mass: (nv, nv) joint-space inertia (armature included).
          bias: (nv,) ``qfrc_bias - qfrc_passive``.
          objective: the stacked tasks (k rows).
          contacts: the ``n_feet`` feet in contact.
        """
        task_jac, task_acc, task_weight = objective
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
            A[row : row + FRICTION_ROWS, :nv] = c.jac  # no slip: the sole frame does not accelerate
            lo[row : row + FRICTION_ROWS] = hi[row : row + FRICTION_ROWS] = c.acc
            # Centre of pressure: foot-frame moments M' = R^T M within the (shrunken) sole
            # rectangle.
            xf, xb, yh = (0.0, 0.0, 0.0) if c.hold_cop else (c.x_front, c.x_back, c.y_half)
            mx, my = c.rot[:, 0], c.rot[:, 1]  # M'_x = mx . M, M'_y = my . M
            cop = row + COP_ROWS
            A[cop, f + 3 : f + 6], A[cop, f + 2] = -my, xf  # -M'_y <= x_front F_z
            A[cop + 1, f + 3 : f + 6], A[cop + 1, f + 2] = my, xb  # M'_y <= x_back F_z
            A[cop + 2, f + 3 : f + 6], A[cop + 2, f + 2] = -mx, yh  # M'_x <= y_half F_z
            A[cop + 3, f + 3 : f + 6], A[cop + 3, f + 2] = mx, yh  # -M'_x <= y_half F_z
            lo[cop : cop + 4], hi[cop : cop + 4] = 0.0, INF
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
            a_mask[row : row + FRICTION_ROWS, :nv] = True
            a_mask[row + FRICTION_ROWS : row + COP_ROWS, f : f + 3] = True
            a_mask[row + COP_ROWS : row + TORSION_ROWS, f + 2 : f + 6] = True
            a_mask[row + TORSION_ROWS : row + ROWS_PER_FOOT, [f + 2, f + 5]] = True
        a_mask[self._foot_row(self.n_feet) :] = True
        return p_mask, a_mask
