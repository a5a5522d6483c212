"""The single-support whole-body QP with its equality constraints eliminated exactly.

With one foot in contact the QP of :mod:`controllers.wbc.qp` has 18 + 6 variables and 12 equality
rows (6 no-slip, 6 floating-base). Both sets can be solved for in closed form, which leaves a QP in
the 12 joint accelerations ``z = qdd_j`` alone:

* no slip, ``J_b qdd_b + J_j z = a_f`` with ``J_b`` the (invertible) floating-base block of the
  stance sole's Jacobian, gives ``qdd = T z + t0``, ``T = [-J_b^-1 J_j; I]``,
  ``t0 = [J_b^-1 a_f; 0]``;
* the floating-base rows ``M_u qdd + h_u = J_b^T w`` give the sole wrench ``w = G z + g0`` with
  ``G = J_b^-T M_u T`` and ``g0 = J_b^-T (M_u t0 + h_u)``;
* the torques are ``tau = M_a qdd + h_a - J_j^T w = E z + e0``.

The objective is the full QP's objective (tasks, and the same regularization of ``qdd`` and ``w``)
expressed in ``z``; friction, centre-of-pressure, torsion and torque limits are rows on ``z``. So
the solution is the full QP's solution, with a 12-variable, 22-row problem that OSQP factors and
solves several times faster (tests compare the two).
"""

from __future__ import annotations

import numpy as np

from controllers.wbc._reduced_kernel import assemble
from controllers.wbc.qp import INF, Contact, QpProblem
from controllers.wbc.tasks import Objective

_FOOT_ROWS = 10  # friction 4, centre of pressure 4, torsion 2


class ReducedQpBuilder:
    """Assembles the reduced single-support QP into preallocated arrays.

    Args: as :class:`controllers.wbc.qp.QpBuilder` with one foot; ``act_dofs`` must be dofs
    6..nv-1 in some order (every joint actuated).
    """

    n_feet = 1

    def __init__(
        self,
        nv: int,
        act_dofs: np.ndarray,
        tau_lo: np.ndarray,
        tau_hi: np.ndarray,
        mu: float,
        mu_torsion: float = 0.02,
        w_qdd: float = 1e-4,
        w_force: float = 1e-6,
    ):
        self.nv = nv
        self.act_dofs = np.asarray(act_dofs)
        if sorted(self.act_dofs.tolist()) != list(range(6, nv)):
            raise ValueError("the reduced QP needs every non-floating-base dof actuated")
        self.nz = nv - 6
        self.n = self.nz
        self._acc_rows = slice(_FOOT_ROWS + len(act_dofs), _FOOT_ROWS + len(act_dofs) + self.nz)
        self.m = self._acc_rows.stop
        self.tau_lo, self.tau_hi = np.asarray(tau_lo, float), np.asarray(tau_hi, float)
        self.w_qdd, self.w_force = w_qdd, w_force
        # Wrench rows C w >= 0 (friction pyramid, torsion); centre-of-pressure rows filled per tick.
        self._c = np.zeros((_FOOT_ROWS, 6))
        for j, (axis, sign) in enumerate([(0, -1.0), (0, 1.0), (1, -1.0), (1, 1.0)]):
            self._c[j, axis], self._c[j, 2] = sign, mu
        self._c[8, 5], self._c[8, 2] = -1.0, mu_torsion
        self._c[9, 5], self._c[9, 2] = 1.0, mu_torsion
        self.P = np.zeros((self.n, self.n))
        self.q = np.zeros(self.n)
        self.A = np.zeros((self.m, self.n))
        self.l = np.zeros(self.m)
        self.u = np.zeros(self.m)
        self.A[self._acc_rows] = np.eye(
            self.nz
        )  # joint acceleration bounds (joint-limit avoidance)
        self.l[self._acc_rows], self.u[self._acc_rows] = -INF, INF
        # Map of the last build, to recover qdd, w and tau from z.
        self.T = np.zeros((nv, self.nz))
        self.T[6:, :] = np.eye(self.nz)  # z is qdd[6:] in dof order
        self.t0 = np.zeros(nv)
        self.G = np.zeros((6, self.nz))
        self.g0 = np.zeros(6)
        self.E = np.zeros((len(act_dofs), self.nz))
        self.e0 = np.zeros(len(act_dofs))
        self._t_base, self._t0_base = (
            self.T[:6],
            self.t0[:6],
        )  # base rows of the map: the kernel writes them
        self._sole_key, self._sole = None, np.zeros(3)
        self.act_dofs = self.act_dofs.astype(np.int64)

    def build(
        self,
        *,
        mass: np.ndarray,
        bias: np.ndarray,
        objective: Objective,
        contacts: list[Contact],
        joint_acc_bounds=None,
    ) -> QpProblem:
        """One tick's reduced problem (same arguments as ``QpBuilder.build``, one contact).

        ``joint_acc_bounds``: optional ``(lo, hi)`` (nz,) on ``qdd[6:]`` in dof order (joint
        limits).
        """
        (c,) = contacts
        sole = (c.x_front, c.x_back, c.y_half)
        if sole != self._sole_key:
            self._sole_key, self._sole = sole, np.array(sole)
        assemble(
            jac=c.jac,
            foot_acc=c.acc,
            rot=c.rot,
            hold_cop=c.hold_cop,
            sole=self._sole,
            mass=mass,
            bias=bias,
            act=self.act_dofs,
            task_jac=objective.jacobian,
            task_acc=objective.acc,
            task_w=objective.weight,
            w_qdd=self.w_qdd,
            w_force=self.w_force,
            wrench_rows=self._c,
            tau_lo=self.tau_lo,
            tau_hi=self.tau_hi,
            inf=INF,
            x_map=self._t_base,
            t0b=self._t0_base,
            G=self.G,
            g0=self.g0,
            E=self.E,
            e0=self.e0,
            P=self.P,
            q=self.q,
            A=self.A,
            lo=self.l,
            hi=self.u,
        )
        A, lo, hi = self.A, self.l, self.u
        if joint_acc_bounds is not None:
            lo[self._acc_rows], hi[self._acc_rows] = joint_acc_bounds
        return QpProblem(self.P, self.q, A, lo, hi)

    def torques(self, z: np.ndarray, mass=None, bias=None) -> np.ndarray:
        """Actuator torques of a solution ``z`` of the last build."""
        return self.E.dot(z) + self.e0  # ndarray.dot: the BLAS call of @ with less overhead

    def qdd(self, z: np.ndarray) -> np.ndarray:
        return self.T.dot(z) + self.t0

    def wrench(self, z: np.ndarray) -> np.ndarray:
        return self.G.dot(z) + self.g0

    def sparsity(self) -> tuple[np.ndarray, np.ndarray]:
        """Dense masks: every entry of ``P``'s upper triangle and of ``A`` may be nonzero."""
        a_mask = np.ones((self.m, self.n), dtype=bool)
        a_mask[self._acc_rows] = np.eye(self.nz, dtype=bool)
        return np.triu(np.ones((self.n, self.n), dtype=bool)), a_mask
