"""The initial double support's COM path: a cubic Hermite path from the stand pose to the feet's
midpoint at height ``z0``, arriving with the HLIP period-2 orbit's post-impact lateral velocity
toward the first stance foot."""

from __future__ import annotations

import numpy as np

from controllers import hlip
from controllers.stepping import GaitConfig, heading_rotation


def hermite_coef(p0, v0, p1, v1, T) -> np.ndarray:
    """(4, 3) coefficients of the cubic Hermite path from (p0, v0) to (p1, v1) in time ``T``."""
    return np.stack([p0, v0 * T, p1, v1 * T])


def hermite(coef, t, T):
    """Position, velocity and acceleration at time ``t`` of the path with :func:`hermite_coef`
    ``coef``."""
    s = np.clip(t / T, 0.0, 1.0)
    h = np.array([2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2])
    dh = np.array([6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s]) / T
    ddh = np.array([12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2]) / T**2
    return h @ coef, dh @ coef, ddh @ coef


def startup_com_path(
    com_start: np.ndarray,
    feet_start: dict[str, np.ndarray],
    gait: GaitConfig,
    duration: float,
    first_stance: str,
    yaw: float,
) -> np.ndarray:
    """Hermite coefficients (4, 3) of the start-up COM path (evaluate with :func:`hermite`).

    Args:
      com_start: (3,) COM position at the start, m.
      feet_start: (3,) sole centre of each side ``"l"``, ``"r"`` at the start, m.
      gait: the gait (HLIP height and step time, step width).
      duration: length of the initial double support, s.
      first_stance: the foot that carries the first single-support step.
      yaw: heading, rad.
    """
    z0 = gait.hlip.z0
    mid = 0.5 * (feet_start["l"] + feet_start["r"])
    _, x2, _, _ = hlip.period2_orbit(0.0, gait.width, gait.hlip)
    v_lat = x2[1] if first_stance == "r" else -x2[1]
    v_end = np.append(heading_rotation(yaw) @ np.array([0.0, v_lat]), 0.0)
    p1 = np.array([mid[0], mid[1], z0])
    return hermite_coef(com_start, np.zeros(3), p1, v_end, duration)
