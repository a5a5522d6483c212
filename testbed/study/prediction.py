"""The HLIP model's prediction of ``h``: ``h_hat_{k+1} = E h(A x_k + B u_k + D d)`` over the push
distribution's exact position image ``d_p = g(t0) dv`` (testbed.sim.pushes), by a fixed product
quadrature (Gauss-Legendre in the push start and in the radius, equally spaced angles; error < 1e-9
m at the scenario's distances, where h is smooth)."""

from __future__ import annotations

import functools

import numpy as np

from controllers.hlip import HlipConfig
from testbed.sim.pushes import PUSH_DURATION, Push, hlip_image

_QUAD_T, _QUAD_R, _QUAD_A = 8, 6, 16  # quadrature nodes: push start, radius, angle


@functools.cache
def push_quadrature(
    config: HlipConfig, duration: float = PUSH_DURATION
) -> tuple[np.ndarray, np.ndarray]:
    """Nodes ``d_p`` (n, 2) for ``dmax = 1`` and weights (n,) of the push distribution's position
    image.

    ``d_p = g(t0) dv``, ``t0`` uniform on ``[0, T - duration]``, ``dv`` uniform in the unit disk:
    Gauss- Legendre in ``t0`` and in the radius ``rho`` (density ``2 rho``), equally spaced angles
    (exact for trigonometric polynomials of degree < 16).

    Args:
      config: the scenario's HLIP constants (``lam`` and the step duration ``T = t_ssp``).
      duration: push duration, s.
    """

    lam, t_ssp = config.lam, config.t_ssp
    xt, wt = np.polynomial.legendre.leggauss(_QUAD_T)
    t0 = 0.5 * (xt + 1.0) * (t_ssp - duration)
    gain = np.array(
        [hlip_image(Push(t, duration, np.array([1.0, 0.0])), lam, t_ssp)[0] for t in t0]
    )
    xs, ws = np.polynomial.legendre.leggauss(_QUAD_R)
    radius = 0.5 * (xs + 1.0)
    ws = ws * 2.0 * radius  # density 2 rho of the radius of a disk-uniform point
    ang = 2.0 * np.pi * (np.arange(_QUAD_A) + 0.5) / _QUAD_A
    g, rr, aa = np.meshgrid(gain, radius, ang, indexing="ij")
    w = (wt[:, None, None] * ws[None, :, None] * np.ones(_QUAD_A)) / (4.0 * _QUAD_A)
    nodes = np.stack([g * rr * np.cos(aa), g * rr * np.sin(aa)], axis=-1)
    return nodes.reshape(-1, 2), w.ravel()


def expected_h(p_mean: np.ndarray, obstacle, dmax: float, config: HlipConfig) -> np.ndarray:
    """``E h(p_mean + d_p)`` (...,) over the push image for mean positions ``p_mean`` (..., 2), m.

    Args:
      p_mean: mean next COM positions (..., 2), m.
      obstacle: the disk of h (`controllers.dtcbf.CircleObstacle`).
      dmax: push size, m/s.
      config: the scenario's HLIP constants.
    """
    nodes, w = push_quadrature(config)
    p = np.asarray(p_mean, dtype=float)[..., None, :] + dmax * nodes
    return obstacle.signed_distance(p) @ w
