"""Hybrid linear inverted pendulum (HLIP): exact step-to-step maps, stepping gains and orbits.

Per horizontal axis the HLIP state is ``[c, v]`` just before impact: ``c`` is the COM position
relative to the stance foot (m) and ``v`` the COM velocity (m/s). In single support (SSP) the COM
follows the linear inverted pendulum ``c'' = lam^2 c`` with ``lam = sqrt(g / z0)``; in double
support (DSP) the COM velocity is constant. At impact the new stance foot is placed ``u`` (m) ahead
of the old one, so ``c+ = c - u``. The pre-impact to pre-impact map is

    x_{k+1} = A x_k + B u_k,   A = E(T_SSP) [[1, T_DSP], [0, 1]],   B = E(T_SSP) [-1, 0]^T,

with ``E(t) = exp([[0, 1], [lam^2, 0]] t) = [[cosh, sinh / lam], [lam sinh, cosh]]`` (Xiong and
Ames, 2022).

The planar model of the paper stacks two axes with the global COM position ``p``:
``x = [p_x, p_y, c_x, c_y, v_x, v_y]`` (the paper's ordering) and
``p_{k+1} = p_k - c_k + u_k + c_{k+1}`` (the COM moves with the foot plus the change of its offset
from the foot).

The paper's public code (rkcosner/freedman, ``generate_figure1.py``) has a misplaced parenthesis and
``lam * cosh`` where ``lam * sinh`` belongs in its closed form of ``E(T_SSP)``, and integrates the
global position as ``p_{k+1} = p_k + c_{k+1}``. Both are kept only behind the explicitly named
``paper_code_*`` functions so its published Figure 1 can be reproduced and contrasted; nothing else
uses them.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

# Index slices of the planar state x = [p_x, p_y, c_x, c_y, v_x, v_y].
P = slice(0, 2)
C = slice(2, 4)
V = slice(4, 6)


@dataclasses.dataclass(frozen=True)
class HlipConfig:
    """Gait and pendulum parameters (defaults: the paper's HLIP scenario)."""

    z0: float = 0.62  # COM height, m
    t_ssp: float = 0.33  # single-support duration, s
    t_dsp: float = 0.0  # double-support duration, s
    g: float = 9.81  # gravity, m/s^2

    @property
    def lam(self) -> float:
        """Pendulum constant sqrt(g / z0), 1/s."""
        return float(np.sqrt(self.g / self.z0))


def _check(z0: float, t_ssp: float, t_dsp: float, g: float) -> None:
    if not (np.isfinite(z0) and z0 > 0):
        raise ValueError(f"z0 must be a positive finite height in m, got {z0}")
    if not (np.isfinite(t_ssp) and t_ssp > 0):
        raise ValueError(f"t_ssp must be a positive finite duration in s, got {t_ssp}")
    if not (np.isfinite(t_dsp) and t_dsp >= 0):
        raise ValueError(f"t_dsp must be a non-negative finite duration in s, got {t_dsp}")
    if not (np.isfinite(g) and g > 0):
        raise ValueError(f"g must be positive, got {g}")


def lip_flow(lam: float, t):
    """Exact LIP transition ``E(t) = exp([[0, 1], [lam^2, 0]] t)`` for state ``[c, v]``.

    Args:
      lam: pendulum constant, 1/s.
      t: time or array of times, s.

    Returns:
      Array of shape ``t.shape + (2, 2)``.
    """
    t = np.asarray(t, dtype=float)
    ch, sh = np.cosh(lam * t), np.sinh(lam * t)
    out = np.empty(t.shape + (2, 2))
    out[..., 0, 0] = ch
    out[..., 0, 1] = sh / lam
    out[..., 1, 0] = lam * sh
    out[..., 1, 1] = ch
    return out


def step_matrices(config: HlipConfig):
    """Exact per-axis pre-impact step-to-step map ``x_{k+1} = A x_k + B u_k``, state ``[c, v]``.

    Returns:
      ``(A, B)`` with shapes (2, 2) and (2, 1), read-only (cached: the planner's desired orbits call
      this at every change of the velocity command).
    """
    return _step_matrices(
        float(config.z0), float(config.t_ssp), float(config.t_dsp), float(config.g)
    )


@functools.lru_cache(maxsize=64)
def _step_matrices(z0: float, t_ssp: float, t_dsp: float, g: float):
    _check(z0, t_ssp, t_dsp, g)
    e_ssp = lip_flow(np.sqrt(g / z0), t_ssp)
    dsp = np.array([[1.0, t_dsp], [0.0, 1.0]])
    a, b = e_ssp @ dsp, e_ssp @ np.array([[-1.0], [0.0]])
    a.setflags(write=False)
    b.setflags(write=False)
    return a, b


def paper_code_step_matrices(config: HlipConfig):
    """LEGACY, non-physical: the step matrices exactly as the paper's public code computes them.

    Reproduces the code's closed form of ``exp(A_SSP T_SSP)``, which has a misplaced parenthesis in
    the (0, 1) entry and ``lam * cosh`` in place of ``lam * sinh`` in the (1, 0) entry (det(A) =
    -0.875 at the paper's constants instead of 1). Use only to reproduce the published Figure 1.
    """
    z0, t_ssp, t_dsp, g = config.z0, config.t_ssp, config.t_dsp, config.g
    _check(z0, t_ssp, t_dsp, g)
    lam = np.sqrt(g / z0)
    ep, em = np.exp(lam * t_ssp), np.exp(-lam * t_ssp)
    e_ssp = np.array(
        [
            [-lam * (ep + em), -np.exp(lam * t_ssp + em)],
            [-(lam**2) * (ep + em), -lam * (ep + em)],
        ]
    ) / (-2.0 * lam)
    dsp = np.array([[1.0, t_dsp], [0.0, 1.0]])
    return e_ssp @ dsp, e_ssp @ np.array([[-1.0], [0.0]])


def deadbeat_gain(config: HlipConfig) -> np.ndarray:
    """Deadbeat stepping gain ``K`` with ``u = u_des + K (x - x_des)``: ``A + B K`` is nilpotent.

    Returns:
      Array (2,) ``[1, T_DSP + coth(lam T_SSP) / lam]``.
    """
    z0, t_ssp, t_dsp, g = config.z0, config.t_ssp, config.t_dsp, config.g
    _check(z0, t_ssp, t_dsp, g)
    lam = np.sqrt(g / z0)
    return np.array([1.0, t_dsp + 1.0 / (lam * np.tanh(lam * t_ssp))])


def stepping_gain(config: HlipConfig, pole: float = 0.0):
    """Stepping gain ``K`` placing both eigenvalues of ``A + B K`` at ``pole`` (0: deadbeat).

    With ``u = u_des + K (x - x_des)`` an orbit deviation decays as ``(A + B K)^k``; a pole in (0,
    1) trades the two-step deadbeat recovery for smaller footstep corrections (gentler on a
    full-body robot). From ``tr(A + B K) = 2 pole`` and ``det(A + B K) = pole^2`` (both linear in K
    since det A = 1).

    Returns:
      Array (2,).
    """
    if not (np.isfinite(pole) and 0.0 <= pole < 1.0):
        raise ValueError(f"pole must be in [0, 1), got {pole}")
    a, b = step_matrices(config)
    b1, b2 = b[:, 0]
    lhs = np.array([[b1, b2], [b1 * a[1, 1] - b2 * a[0, 1], b2 * a[0, 0] - b1 * a[1, 0]]])
    rhs = np.array([2.0 * pole - np.trace(a), pole**2 - np.linalg.det(a)])
    return np.linalg.solve(lhs, rhs)


def orbit_constants(config: HlipConfig) -> tuple[float, float]:
    """Slopes ``v = sigma c`` of the period-1 and period-2 orbits without double support:
    ``(lam coth(lam T/2), lam tanh(lam T/2))`` with ``T = T_SSP`` (``config.t_dsp`` is not used)."""
    z0, t_ssp, g = config.z0, config.t_ssp, config.g
    _check(z0, t_ssp, 0.0, g)
    lam = np.sqrt(g / z0)
    half = lam * t_ssp / 2.0
    return lam / np.tanh(half), lam * np.tanh(half)


def period1_orbit(velocity: float, config: HlipConfig):
    """Period-1 orbit walking at mean velocity ``velocity`` (m/s).

    Returns:
      ``(x_star, u_star)``: the pre-impact fixed point ``[c, v]`` (2,) and the step length (m).
    """
    a, b = step_matrices(config)
    u_star = velocity * (config.t_ssp + config.t_dsp)
    x_star = np.linalg.solve(np.eye(2) - a, b[:, 0] * u_star)
    return x_star, u_star


def period2_orbit(velocity: float, width: float, config: HlipConfig):
    """Period-2 orbit: alternating steps ``u1, u2`` with mean velocity ``velocity`` and
    ``u1 - u2 = 2 width``.

    Lateral walking uses it: in place (``velocity = 0``) the steps alternate ``u1 = +width`` and
    ``u2 = -width`` (m), so the feet stay ``width`` apart.

    Args:
      velocity: mean walking velocity along the axis, m/s.
      width: half the difference of the two steps, m.
      config: gait and pendulum parameters (as `period1_orbit`).

    Returns:
      ``(x1, x2, u1, u2)``: ``x1`` is the pre-impact state before step ``u1`` and ``x2`` before
        ``u2``.
    """
    a, b = step_matrices(config)
    mean = velocity * (config.t_ssp + config.t_dsp)
    u1, u2 = mean + width, mean - width
    # x1 = A (A x1 + B u1) + B u2
    x1 = np.linalg.solve(np.eye(2) - a @ a, (a @ b[:, 0]) * u1 + b[:, 0] * u2)
    x2 = a @ x1 + b[:, 0] * u1
    return x1, x2, u1, u2


def planar_matrices(config: HlipConfig = HlipConfig()):
    """Exact 6-D model ``x_{k+1} = A x_k + B u_k + D d_k`` with ``x = [p, c, v]`` (each planar).

    The disturbance ``d = [d_p (2), d_v (2)]`` adds ``d_p`` to the global and relative COM position
    and ``d_v`` to the COM velocity (the paper's D matrix).

    Returns:
      ``(A (6, 6), B (6, 2), D (6, 4))``.
    """
    a, b = step_matrices(config)
    return _stack_planar(a, b, legacy=False)


def paper_code_planar_matrices(config: HlipConfig = HlipConfig()):
    """LEGACY, non-physical: the paper code's 6-D model (buggy E(T_SSP) and
    ``p_{k+1} = p_k + c_{k+1}``)."""
    a, b = paper_code_step_matrices(config)
    return _stack_planar(a, b, legacy=True)


def _stack_planar(a: np.ndarray, b: np.ndarray, legacy: bool):
    eye2 = np.eye(2)
    big_a = np.zeros((6, 6))
    big_b = np.zeros((6, 2))
    # c and v rows: the per-axis map, applied to both axes.
    big_a[C, C], big_a[C, V] = a[0, 0] * eye2, a[0, 1] * eye2
    big_a[V, C], big_a[V, V] = a[1, 0] * eye2, a[1, 1] * eye2
    big_b[C], big_b[V] = b[0, 0] * eye2, b[1, 0] * eye2
    # p row: p' = p + c' (legacy) or p' = p - c + u + c' (exact).
    big_a[P, P] = eye2
    big_a[P] += big_a[C]
    big_b[P] = big_b[C]
    if not legacy:
        big_a[P, C] -= eye2
        big_b[P] += eye2
    big_d = np.zeros((6, 4))
    big_d[P, 0:2] = eye2
    big_d[C, 0:2] = eye2
    big_d[V, 2:4] = eye2
    return big_a, big_b, big_d


def velocity_tracking_step(
    x: np.ndarray, v_des: np.ndarray, a: np.ndarray, b: np.ndarray
) -> np.ndarray:
    """Per-axis footstep that makes the next pre-impact velocity equal ``v_des`` (the paper's
    nominal).

    Args:
      x: planar states (..., 6).
      v_des: desired velocity (2,) or (..., 2), m/s.
      a, b: per-axis step matrices.

    Returns:
      Footsteps (..., 2), m.
    """
    x = np.asarray(x)
    return (np.asarray(v_des) - a[1, 0] * x[..., C] - a[1, 1] * x[..., V]) / b[1, 0]
