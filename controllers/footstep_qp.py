"""Footstep QP with limits: the DTCBF row of `controllers.dtcbf` plus footstep limits in the
heading frame, solved per footstep in closed form by `FootstepFilter`.

``min ||u - u_nom||^2  s.t.  a^T u >= b - slack`` and the sagittal and lateral step limits. The
slack is by how much the DTCBF condition had to be given up when the limits made it infeasible
(fixed first, exactly: a linear function on the footstep rectangle is maximal at a vertex).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from controllers.dtcbf import CircleObstacle, Halfspace
from controllers.hlip import P


@dataclasses.dataclass(frozen=True)
class FootstepLimits:
    """Footstep limits in the heading frame (sagittal along the heading, lateral to its left)."""

    step_min: float = -0.4  # shortest sagittal step (negative: backwards), m
    step_max: float = 0.4  # longest sagittal step, m
    width_min: float = 0.05  # smallest lateral distance between the feet, m
    width_max: float = 0.5  # largest lateral distance between the feet, m

    def __post_init__(self):
        vals = (self.step_min, self.step_max, self.width_min, self.width_max)
        if not all(np.isfinite(v) for v in vals):
            raise ValueError(f"footstep limits must be finite, got {vals}")
        if self.step_min > self.step_max:
            raise ValueError(f"need step_min <= step_max, got {self.step_min} > {self.step_max}")
        if not 0 <= self.width_min <= self.width_max:
            raise ValueError(
                f"need 0 <= width_min <= width_max, got {self.width_min}, {self.width_max}"
            )

    def lateral_range(self, stance: str) -> tuple[float, float]:
        """Allowed lateral step (heading frame, + = left) for a given stance foot.

        Standing on the left foot the right foot swings and must land to the right (negative lateral
        step); standing on the right foot it must land to the left, so the legs never cross.
        """
        if stance == "left":
            return -self.width_max, -self.width_min
        if stance == "right":
            return self.width_min, self.width_max
        raise ValueError(f"unknown stance {stance!r}; stances are 'left', 'right'")


class FootstepQP(NamedTuple):
    """``min ||u - u_nom||^2  s.t.  l <= A u <= u_up`` (OSQP form ``1/2 u^T P u + q^T u``, dense
    arrays).

    Rows: the DTCBF halfspace relaxed by ``slack`` (``a^T u >= b - slack``), then the sagittal and
    the lateral step in the heading frame.
    """

    P: np.ndarray  # (2, 2)
    q: np.ndarray  # (2,)
    A: np.ndarray  # (3, 2)
    l: np.ndarray  # (3,)  # noqa: E741  (OSQP's name for the lower bounds)
    u_up: np.ndarray  # (3,)
    slack: float  # smallest relaxation of the DTCBF row that the limits allow, m (0: feasible)


class FilterResult(NamedTuple):
    u: np.ndarray  # filtered footstep (2,), global frame, m
    slack: (
        float  # > 0: the DTCBF condition could not be met within the limits; shortfall of a^T u, m
    )
    active: bool  # the filter changed the nominal step (DTCBF row or a limit binding)


_TWO_EYE = 2.0 * np.eye(2)
_TWO_EYE.flags.writeable = False


def _heading_box(heading: float, stance: str, limits: FootstepLimits):
    c, s = math.cos(heading), math.sin(heading)
    lat_lo, lat_hi = limits.lateral_range(stance)
    return c, s, (limits.step_min, lat_lo), (limits.step_max, lat_hi)


def required_slack(
    halfspace: Halfspace, heading: float, stance: str, limits: FootstepLimits
) -> float:
    """``max(0, b - max_{u within limits} a^T u)``: how far the limits force the DTCBF row to give
    way (exact: a linear function on the footstep rectangle is maximal at a vertex)."""
    c, s, lo, hi = _heading_box(heading, stance, limits)
    return _slack(float(halfspace.a[0]), float(halfspace.a[1]), float(halfspace.b), c, s, lo, hi)


def _slack(a0: float, a1: float, b: float, c: float, s: float, lo, hi) -> float:
    """``max(0, b - max_{u within limits} a^T u)``: how far the limits force the DTCBF row
    ``a^T u >= b`` to give way (exact: a linear function on the footstep rectangle, heading cosine
    ``c`` and sine ``s``, heading-frame corners ``lo`` and ``hi``, is maximal at a vertex)."""
    aw = (c * a0 + s * a1, -s * a0 + c * a1)  # a in the heading frame
    best = sum(aw[i] * (hi[i] if aw[i] > 0 else lo[i]) for i in range(2))
    return max(0.0, b - best)


def footstep_qp(
    halfspace: Halfspace, u_nom, heading: float, stance: str, limits: FootstepLimits
) -> FootstepQP:
    """Build the footstep QP (no solver); the slack is fixed first (exactly, at a vertex of the
    footstep rectangle)."""
    a0, a1 = float(halfspace.a[0]), float(halfspace.a[1])
    c, s, lo, hi = _heading_box(heading, stance, limits)
    slack = _slack(a0, a1, float(halfspace.b), c, s, lo, hi)  # the box made once
    return FootstepQP(
        P=_TWO_EYE,
        q=-2.0 * np.asarray(u_nom, dtype=float),
        A=np.array([[a0, a1], [c, s], [-s, c]]),
        l=np.array([float(halfspace.b) - slack, lo[0], lo[1]]),
        u_up=np.array([np.inf, hi[0], hi[1]]),
        slack=slack,
    )


def solve_footstep_exact(qp: FootstepQP) -> np.ndarray:
    """Exact minimizer of a `FootstepQP` (2 variables, a halfspace and a rotated box).

    In the heading frame the box is axis-aligned; the optimum is ``clip(w_nom + mu a_w)`` for the
    least ``mu >= 0`` with ``a_w^T w >= b`` (the KKT conditions of projecting onto a box cut by a
    halfspace), and ``a_w^T clip(w_nom + mu a_w)`` is piecewise linear and nondecreasing in ``mu``.
    Scalar code: this runs once per footstep and numpy's per-call overhead dominates at this size.
    """
    (a0, a1), (c, s), _ = qp.A.tolist()  # rows: DTCBF, sagittal axis, lateral axis (-s, c)
    b, lo0, lo1 = qp.l.tolist()
    _, hi0, hi1 = qp.u_up.tolist()
    un0, un1 = (-0.5 * qp.q).tolist()  # u_nom exactly (q = -2 u_nom)
    return _exact_in_box(a0, a1, b, c, s, (lo0, lo1), (hi0, hi1), un0, un1)


def _exact_in_box(
    a0: float, a1: float, b: float, c: float, s: float, lo, hi, un0: float, un1: float
) -> np.ndarray:
    """The scalar core of `solve_footstep_exact`: the DTCBF row ``a^T u >= b`` (slack applied), the
    heading's cosine and sine, the heading-frame box ``lo``, ``hi`` and the nominal step."""
    ms, mc = -s, c
    (lo0, lo1), (hi0, hi1) = lo, hi
    aw0, aw1 = c * a0 + s * a1, ms * a0 + mc * a1  # a in the heading frame
    wn0, wn1 = c * un0 + s * un1, ms * un0 + mc * un1

    def w_of(mu):
        return min(max(wn0 + mu * aw0, lo0), hi0), min(max(wn1 + mu * aw1, lo1), hi1)

    def to_global(w):
        return np.array([c * w[0] + ms * w[1], s * w[0] + mc * w[1]])

    w = w_of(0.0)
    g_prev = aw0 * w[0] + aw1 * w[1]
    if g_prev >= b:
        return to_global(w)
    bps = sorted(
        mu
        for a_i, wn, lo, hi in ((aw0, wn0, lo0, hi0), (aw1, wn1, lo1, hi1))
        if a_i != 0.0
        for mu in ((lo - wn) / a_i, (hi - wn) / a_i)
        if mu > 0.0
    )
    mu_prev = 0.0
    for mu in bps:
        w = w_of(mu)
        g = aw0 * w[0] + aw1 * w[1]
        if g >= b:
            mu_star = mu_prev + (mu - mu_prev) * (b - g_prev) / (g - g_prev) if g > g_prev else mu
            return to_global(w_of(mu_star))
        mu_prev, g_prev = mu, g
    # b is the box's maximum of a^T u (slack > 0): the least mu reaching it is the last breakpoint.
    return to_global(w_of(mu_prev))


class FootstepFilter:
    """Footstep safety filter with heading-frame limits, set up once and called once per footstep.

    Per call it finds the smallest slack the limits force on the DTCBF row (exactly, at a vertex
    of the limits' rectangle), then solves ``min ||u - u_nom||^2  s.t.  a^T u >= b - slack`` and
    the footstep limits in closed form (`solve_footstep_exact` on scalars, about 70 us a call).

    Timing-robust variant (``step_models``): the DTCBF row must hold for the next step under each of
    the given planar models too (the HLIP map over each duration that timing adaptation may give
    that step). In this model ``B[P] = beta I`` for every duration, so every row is
    ``beta_j e^T u >= b_j`` with the same direction ``e``: their intersection is the one row of the
    tightest ``b_j / beta_j``, written with the nominal ``beta`` (the slack keeps its meaning) and
    solved as before.

    Args:
      obstacle: the disk to avoid.
      a_mat, b_mat: planar HLIP model (6, 6), (6, 2).
      limits: footstep limits in the heading frame.
      step_models: extra ``(A, B)`` planar models the next step must also satisfy the row under
        (default none: the nominal model only, the paper's filter).
    """

    def __init__(
        self,
        obstacle: CircleObstacle,
        a_mat,
        b_mat,
        limits: FootstepLimits = FootstepLimits(),
        step_models=(),
    ):
        self.obstacle = obstacle
        self.a_mat = np.asarray(a_mat, dtype=float)
        self.b_mat = np.asarray(b_mat, dtype=float)
        if self.a_mat.shape != (6, 6) or self.b_mat.shape != (6, 2):
            raise ValueError(
                f"need A (6, 6) and B (6, 2), got {self.a_mat.shape}, {self.b_mat.shape}"
            )
        self.limits = limits
        self._a_p = self.a_mat[P].copy()  # (2, 6)
        self._b_p = self.b_mat[P].copy()  # (2, 2)
        self._rho = obstacle.rho  # (2,), made once (the tuple would be converted at every call)
        self._robust = _step_model_rows(self._b_p, step_models) if step_models else None

    def halfspace(self, x, alpha: float) -> Halfspace:
        """The DTCBF row ``a^T u >= b`` at state ``x`` (6,)."""
        x = np.asarray(x, dtype=float)
        rho = self._rho
        dx, dy = x[0] - rho[0], x[1] - rho[1]
        n = math.hypot(dx, dy)
        e = np.array([dx / n, dy / n]) if n > 0 else np.array([1.0, 0.0])
        drift = self._a_p.dot(x) - rho  # ndarray.dot: the BLAS call of @ with less overhead
        b = alpha * (n - self.obstacle.radius) + self.obstacle.radius - float(e.dot(drift))
        if (
            self._robust is not None
        ):  # the tightest row over the step models, in the nominal row's scale
            a_ps, ratio = self._robust
            b_j = (
                alpha * (n - self.obstacle.radius)
                + self.obstacle.radius
                - (a_ps.dot(x) - rho).dot(e)
            )
            b = max(b, float((b_j * ratio).max()))
        return Halfspace(e.dot(self._b_p), b)

    def problem(
        self, x, u_nom, alpha: float, heading: float = 0.0, stance: str = "right"
    ) -> FootstepQP:
        """The QP a call with these arguments solves (for inspection and tests)."""
        return footstep_qp(self.halfspace(x, alpha), u_nom, heading, stance, self.limits)

    def __call__(
        self, x, u_nom, alpha: float, heading: float = 0.0, stance: str = "right"
    ) -> FilterResult:
        """Filter one nominal footstep.

        Args:
          x: planar state (6,); u_nom: nominal footstep (2,) in the global frame, m.
          alpha: DTCBF rate in (0, 1]; heading: robot heading, rad from the global x axis.
          stance: current stance foot, 'left' or 'right' (fixes the lateral step's sign).

        Returns:
          `FilterResult`.
        """
        u_nom = np.asarray(u_nom, dtype=float)
        u, slack = self._exact(self.halfspace(x, alpha), u_nom, heading, stance)
        return FilterResult(u, slack, _changed(u, u_nom))

    def _exact(self, halfspace: Halfspace, u_nom: np.ndarray, heading: float, stance: str):
        """(u, slack): the numbers of `footstep_qp` and `solve_footstep_exact` without building the
        QP's arrays."""
        c, s, lo, hi = _heading_box(heading, stance, self.limits)
        a0, a1 = halfspace.a.tolist()
        b = float(halfspace.b)
        slack = _slack(a0, a1, b, c, s, lo, hi)
        un0, un1 = u_nom.tolist()
        return _exact_in_box(a0, a1, b - slack, c, s, lo, hi, un0, un1), slack


def _step_model_rows(b_p: np.ndarray, step_models) -> tuple[np.ndarray, np.ndarray]:
    """``(A_j[P] (m, 2, 6), beta / beta_j (m,))`` of the step models, after checking that each
    ``B_j[P]`` is ``beta_j I`` with the sign of the nominal ``beta`` (so all rows share the
    direction ``e``)."""
    beta = float(b_p[0, 0])
    if not np.allclose(b_p, beta * np.eye(2)) or beta == 0.0:
        raise ValueError(
            "timing-robust rows need the nominal B[P] to be a nonzero multiple of the identity"
        )
    a_ps, ratios = [], []
    for a_mat, b_mat in step_models:
        a_mat, b_mat = np.asarray(a_mat, dtype=float), np.asarray(b_mat, dtype=float)
        if a_mat.shape != (6, 6) or b_mat.shape != (6, 2):
            raise ValueError(
                f"need step models A (6, 6) and B (6, 2), got {a_mat.shape}, {b_mat.shape}"
            )
        beta_j = float(b_mat[P][0, 0])
        if not np.allclose(b_mat[P], beta_j * np.eye(2)) or beta_j * beta <= 0.0:
            raise ValueError(
                "each step model's B[P] must be a multiple of the identity with the nominal sign"
            )
        a_ps.append(a_mat[P])
        ratios.append(beta / beta_j)
    return np.array(a_ps), np.array(ratios)


def _changed(u: np.ndarray, u_nom: np.ndarray) -> bool:
    """Whether a filtered step differs from the nominal one (as ``max |u - u_nom| > 1e-9``; False
    with a NaN, like the ufunc), on scalars."""
    (u0, u1), (n0, n1) = u.tolist(), u_nom.tolist()
    return abs(u0 - n0) > 1e-9 or abs(u1 - n1) > 1e-9
