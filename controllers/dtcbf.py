"""Discrete-time CBF footstep filter for a circular obstacle (pure functions, no simulation).

Safety is the signed distance of the global COM position ``p`` to a disk,
``h(x) = ||p - rho|| - r``. Since ``h`` is not concave, the filter constrains its halfspace
convexification about the current position (Cosner, Culbertson, Ames, Sec. "Case Study"):

    h_bar(x_{k+1}) = e^T (p_{k+1} - rho) - r <= h(x_{k+1}),     e = (p_k - rho) / ||p_k - rho||,

and ``h_bar(x_k) = h(x_k)`` because ``e`` is evaluated at ``p_k``, so the paper's condition
``E[h_bar(x_{k+1}) | F_k] >= alpha h_bar(x_k)`` is ``E[h_bar(x_{k+1}) | F_k] >= alpha h(x_k)``. With
the linear model ``p_{k+1} = (A x + B u)[P] + d_p`` and zero-mean ``d_p`` it is affine in the
footstep:

    a^T u >= b,   a = B[P]^T e,   b = alpha h(x_k) + r - e^T ((A x)[P] - rho).

It implies the DTCBF condition on ``h`` itself, ``E[h(x_{k+1}) | F_k] >= alpha h(x_k)``, which is
what the Freedman bound needs.

`project_footstep` is the closed-form minimum-norm correction (no input limits), vectorized over
trials; `controllers.footstep_qp.FootstepFilter` solves the QP with footstep limits in the heading
frame and reports a slack.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from controllers.hlip import P


@dataclasses.dataclass(frozen=True)
class CircleObstacle:
    """A disk obstacle in the ground plane."""

    center: tuple[float, float]  # (x, y) of the centre rho, m
    radius: float  # r, m

    def __post_init__(self):
        c = np.asarray(self.center, dtype=float)
        if c.shape != (2,) or not np.all(np.isfinite(c)):
            raise ValueError(f"center must be a finite (x, y) pair, got {self.center!r}")
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"radius must be positive and finite (m), got {self.radius!r}")

    @property
    def rho(self) -> np.ndarray:
        """Centre as an array (2,), m."""
        return np.asarray(self.center, dtype=float)

    def signed_distance(self, p) -> np.ndarray:
        """``h = ||p - rho|| - r`` for positions ``p`` (..., 2); negative inside the disk."""
        d = np.asarray(p, dtype=float) - self.rho
        return np.hypot(d[..., 0], d[..., 1]) - self.radius

    def normal(self, p) -> np.ndarray:
        """Unit outward direction ``e = (p - rho) / ||p - rho||`` (..., 2); ``(1, 0)`` at the
        centre."""
        d = np.asarray(p, dtype=float) - self.rho
        n = np.hypot(d[..., 0], d[..., 1])[..., None]
        safe = n > 0
        return np.where(safe, d / np.where(safe, n, 1.0), np.array([1.0, 0.0]))


class Halfspace(NamedTuple):
    """The DTCBF condition as ``a^T u >= b``."""

    a: np.ndarray  # (..., 2)
    b: np.ndarray  # (...,), m


class Projection(NamedTuple):
    u: np.ndarray  # filtered footsteps (..., 2), m
    active: np.ndarray  # (...,) bool: the nominal step violated the condition and was corrected


def dtcbf_halfspace(x, obstacle: CircleObstacle, alpha: float, a_mat, b_mat) -> Halfspace:
    """Affine form ``a^T u >= b`` of ``E[h_bar(x_{k+1}) | F_k] >= alpha h(x_k)``.

    Args:
      x: planar HLIP states (..., 6), ``[p, c, v]``.
      obstacle: the disk.
      alpha: DTCBF rate in (0, 1].
      a_mat, b_mat: planar model ``A`` (6, 6) and ``B`` (6, 2); only their ``P`` rows are used.

    Returns:
      `Halfspace` with ``a`` (..., 2) and ``b`` (...,).
    """
    x = np.asarray(x, dtype=float)
    p = x[..., P]
    e = obstacle.normal(p)
    h = obstacle.signed_distance(p)
    a = e @ np.asarray(b_mat)[P]  # B[P]^T e
    drift = x @ np.asarray(a_mat)[P].T - obstacle.rho  # (A x)[P] - rho
    b = alpha * h + obstacle.radius - np.einsum("...i,...i->...", e, drift)
    return Halfspace(a, b)


def project_footstep(x, u_nom, obstacle: CircleObstacle, alpha: float, a_mat, b_mat) -> Projection:
    """Closed-form minimum-norm footstep satisfying the halfspace DTCBF condition (no input limits).

    ``u = u_nom`` where ``a^T u_nom >= b``, else ``u_nom + a (b - a^T u_nom) / ||a||^2``, the
    Euclidean projection of ``u_nom`` onto the halfspace. Vectorized over leading dimensions.

    Args:
      x: states (..., 6); u_nom: nominal footsteps (..., 2), m; the rest as in `dtcbf_halfspace`.

    Returns:
      `Projection` (u (..., 2), active (...,)).
    """
    a, b = dtcbf_halfspace(x, obstacle, alpha, a_mat, b_mat)
    u_nom = np.asarray(u_nom, dtype=float)
    gap = b - np.einsum("...i,...i->...", a, u_nom)
    active = gap > 0
    scale = np.where(active, gap, 0.0) / np.einsum("...i,...i->...", a, a)
    return Projection(u_nom + a * scale[..., None], active)
