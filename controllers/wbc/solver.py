"""OSQP solver of the whole-body QP (:mod:`controllers.wbc.qp`): one problem of fixed sparsity,
set up once, then updated and warm-started every tick."""

from __future__ import annotations

import math

import numpy as np
import osqp
from scipy import sparse

from controllers.wbc.qp import QpBuilder, QpProblem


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
