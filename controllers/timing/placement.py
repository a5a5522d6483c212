"""Where the swing foot will land: the tracking lag of the moved swing path, as part of the step
model (docs/timing-aware.md, "The placement model").

With the swing path moved at once (`controllers.swing.SwingClock`, ``replan=False``), the reference
is ``start + (target - start) b(s)`` with the quintic ``b`` and the phase ``s``, which runs at
``(1 - s) / r`` to reach 1 at the planned touchdown ``r`` seconds later. The whole-body controller
tracks it with a critically damped PD of natural frequency ``wn`` and the reference's acceleration
as feed-forward, so the error ``e = reference - foot`` obeys ``e'' + 2 wn e' + wn^2 e = 0`` whatever
the reference does, and at the touchdown

    e(r) = (e0 + (e0' + wn e0) r) exp(-wn r).

A decision ``(u, r)`` made when the error is ``e`` and the foot's velocity ``v`` moves the target by
``d = u - u_f`` from the one in force ``u_f``: the reference jumps by ``d b(s)`` and its velocity
becomes ``(target - start + d) b'(s) (1 - s) / r``. The foot then lands at

    placed(u, r) = u_f + (1 - kappa(r)) (u - u_f) - eps(r),
    kappa(r) = (b(s) (1 + wn r) + b'(s) (1 - s)) exp(-wn r),
    eps(r) = (e + (e'(r) + wn e) r) exp(-wn r),   e'(r) = (target - start) b'(s) (1 - s) / r - v,

all in the horizontal plane, from the stance foot. The DTCBF row ``a^T placed >= b`` is then the
row ``(1 - kappa) a^T u >= b - a^T (kappa u_f - eps)`` on the commanded footstep, affine as before
(`SwingLag.rows`). The model assumes that the foot lands at the planned touchdown and that the
PD's error dynamics are the whole-body controller's (the swing task is one weighted task of its
QP); `tests/test_placement_model.py` checks the formula against an integration of the PD, and
`experiments.swing_lag` how well it predicts where the robot's feet land.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from controllers.dtcbf import Halfspace
from controllers.timing.touchdown import SwingDescent


def _quintic(s: float) -> tuple[float, float]:
    """``b(s) = 10 s^3 - 15 s^4 + 6 s^5`` and ``b'(s)`` (``controllers.swing``'s path); the path's
    end for ``s >= 1``."""
    if s >= 1.0:
        return 1.0, 0.0
    s = max(s, 0.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s), 30.0 * s * s * (1.0 - s) ** 2


class SwingLag(NamedTuple):
    """The swing's tracking state at a decision (module doc); vectors horizontal, m and m/s.

    Attributes:
      wn: the swing task's natural frequency, rad/s.
      phase: the swing phase ``s`` now.
      error: reference minus foot position now (the reference heading for ``u_force``).
      foot_vel: the swing foot's velocity now.
      path: the target in force minus the foot's lift-off position.
      u_force: the footstep in force, global axes from the stance foot.
      descent: with the touchdown-time model, the swing's vertical state
        (`controllers.timing.touchdown.SwingDescent`); None: the foot lands at ``r``.
    """

    wn: float
    phase: float
    error: np.ndarray
    foot_vel: np.ndarray
    path: np.ndarray
    u_force: np.ndarray
    descent: SwingDescent | None = None

    def gains(self, r, tau=None) -> tuple[np.ndarray, np.ndarray]:
        """``kappa`` (R,) and ``eps`` (R, 2) for remaining times ``r`` (R,) >= 0, s, with the foot
        landing ``tau`` (R,) s after the decision (None: at ``r``, the planned touchdown). At
        ``r = 0`` (a touchdown due now, after the planned one: phase 1) the foot lands where it
        is: ``kappa = 1``, ``eps = e``. A landing before the planned one (``tau < r``, the
        touchdown-time model, `controllers.timing.touchdown`) finds the reference short of its
        target, at ``b(s_tau)``, ``s_tau = s + (1 - s) tau / r``, and the error not yet decayed to
        ``e(r)``: then ``1 - kappa = b(s_tau) - (b(s) (1 + wn tau) + b'(s) (1 - s) tau / r)
        exp(-wn tau)`` and ``eps = e(tau) + (1 - b(s_tau)) path``."""
        r = np.atleast_1d(np.asarray(r, dtype=float))
        planned = tau is None
        tau = r if planned else np.broadcast_to(np.asarray(tau, dtype=float), r.shape)
        if np.any(r < 0) or not np.all(np.isfinite(r)):
            raise ValueError(f"remaining times must be finite and >= 0 (s), got {r}")
        if np.any(tau < 0) or not np.all(np.isfinite(tau)):
            raise ValueError(f"landing times must be finite and >= 0 (s), got {tau}")
        b, db = _quintic(self.phase)
        rest = max(1.0 - self.phase, 0.0)
        decay = np.exp(-self.wn * tau)
        safe = np.where(r > 0, r, 1.0)  # e' r -> 0 at r = 0 (phase 1: b' = 0)
        if planned:  # the path's end (exactly: the landing at r as before)
            b_tau = np.ones_like(r)
        else:
            b_tau = np.array([_quintic(self.phase + rest * t / q)[0] for t, q in zip(tau, safe)])
            b_tau = np.where(r > 0, b_tau, 1.0)
        kappa = 1.0 - b_tau + (b * (1.0 + self.wn * tau) + db * rest * (tau / safe)) * decay
        e = np.asarray(self.error, dtype=float)
        path = np.asarray(self.path, dtype=float)
        e_dot = path * (db * rest) / safe[:, None] - self.foot_vel
        eps = (e + (e_dot + self.wn * e) * tau[:, None]) * decay[:, None]
        return kappa, eps + (1.0 - b_tau)[:, None] * path

    def rows(self, rows: Halfspace, r) -> Halfspace:
        """The rows ``a_j^T placed(u, r_j) >= b_j`` written on the commanded footstep ``u``."""
        kappa, eps = self.gains(r)
        a = np.asarray(rows.a, dtype=float)
        shift = kappa[:, None] * np.asarray(self.u_force, dtype=float) - eps
        return Halfspace((1.0 - kappa)[:, None] * a, rows.b - np.einsum("ij,ij->i", a, shift))

    def placed(self, u, r: float, tau: float | None = None) -> np.ndarray:
        """Where the foot lands (2,), m, from the stance foot, for the decision ``(u, r)``,
        landing ``tau`` s after it (None: at ``r``)."""
        kappa, eps = self.gains([r], None if tau is None else [tau])
        u_f = np.asarray(self.u_force, dtype=float)
        return u_f + (1.0 - kappa[0]) * (np.asarray(u, dtype=float) - u_f) - eps[0]
