"""Exact timed HLIP step map: from the footstep decision to the next sampling instant.

The time origin is the sampling instant, when the controller commits to the decision ``(u, r)``:
``u`` (m, 2) the step from the stance foot ``f`` to the new foot in global axes, ``r`` (s) the
remaining single-support time. After it, per horizontal axis (``c`` the COM relative to the foot in
contact, ``v`` the COM velocity, ``lam = sqrt(g / z0)``):

1. single support about ``f`` for ``r``: ``[c1, v1] = E(r) [c0, v0]``, ``c0 = p - f``;
2. impact: the new foot lands at ``f + u + e`` (``e`` the placement error), ``c1+ = c1 - u - e``;
3. double support of ``T_DSP`` at constant velocity (as `controllers.hlip.step_matrices`):
   ``c2 = c1+ + T_DSP v1``, ``v2 = v1``;
4. single support about the new foot for ``s``, the next sampling instant's time after the next
   step's single-support start: ``[c3, v3] = E(s) [c2, v2]``; ``p3 = f + u + e + c3``.

So ``p3 = f + cosh(lam s) (c1 + T_DSP v1) + sinh(lam s) v1 / lam + (1 - cosh(lam s)) (u + e)``:
affine in ``u``, with a gain that does not depend on ``r``. In the exponential time
``tau = exp(lam r)``, ``c1 = (xi0 tau + eta0 / tau) / 2`` and
``v1 = lam (xi0 tau - eta0 / tau) / 2`` with the DCM ``xi0 = c0 + v0 / lam`` and the converging
mode ``eta0 = c0 - v0 / lam``: the state at the next sample
is linear in ``(tau, 1 / tau)`` (`tau_form`).

A push is a constant acceleration ``a`` (m/s^2, the force over the robot's mass) over a window of
absolute time; its effect on the state at the next sample is linear in ``a`` and the same on ``p``
as on ``c`` (the feet do not move while it acts). `push_image` composes it over the three phases.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from controllers.hlip import lip_flow


class NextState(NamedTuple):
    """The state ``[p (2), c (2), v (2)]`` at the next sample as ``const + gain @ (u + e)``.

    ``p`` is the global COM position (m), ``c`` the COM relative to the new foot (m), ``v`` the COM
    velocity (m/s).
    """

    const: np.ndarray  # (..., 6)
    gain: np.ndarray  # (..., 6, 2)


def lip_flow_tau(lam: float, tau):
    """``E(t)`` of `controllers.hlip.lip_flow` written in ``tau = exp(lam t)``:
    ``(tau / 2) [[1, 1/lam], [lam, 1]] + (1 / (2 tau)) [[1, -1/lam], [-lam, 1]]``.

    Args:
      lam: pendulum constant, 1/s.
      tau: ``exp(lam t)`` (> 0), scalar or array.

    Returns:
      Array of shape ``tau.shape + (2, 2)``.
    """
    tau = np.asarray(tau, dtype=float)[..., None, None]
    plus = np.array([[1.0, 1.0 / lam], [lam, 1.0]])
    minus = np.array([[1.0, -1.0 / lam], [-lam, 1.0]])
    return 0.5 * tau * plus + 0.5 / tau * minus


def _check_times(**times) -> None:
    for name, t in times.items():
        t = np.asarray(t, dtype=float)
        if not np.all(np.isfinite(t)) or np.any(t < 0):
            raise ValueError(f"{name} must be finite and non-negative (s), got {t}")


def next_state(com, com_vel, stance, r, s, lam: float, t_dsp: float = 0.0) -> NextState:
    """The state at the next sample, affine in the footstep: ``x3 = const + gain @ (u + e)``.

    Args:
      com, com_vel: COM position and velocity at the sampling instant (2,), global, m and m/s.
      stance: stance foot (HLIP pivot) position (2,), global, m.
      r: remaining single-support time(s), s (any shape).
      s: time(s) of the next sample after the next single-support start, s (broadcast with r).
      lam: pendulum constant, 1/s.
      t_dsp: double-support duration, s.

    Returns:
      `NextState` with leading shape ``broadcast(r, s)``.
    """
    _check_times(r=r, s=s, t_dsp=t_dsp)
    f = np.asarray(stance, dtype=float)
    c0, v0 = np.asarray(com, dtype=float) - f, np.asarray(com_vel, dtype=float)
    r, s = np.asarray(r, dtype=float)[..., None], np.asarray(s, dtype=float)[..., None]
    c1, v1 = _flow(lam, r, c0, v0)
    c2 = c1 + t_dsp * v1
    c3, v3 = _flow(lam, s, c2, v1)
    ch_s, sh_s = np.cosh(lam * s), np.sinh(lam * s)
    c3, v3 = np.broadcast_arrays(c3, v3)
    const = np.concatenate([f + c3, c3, v3], axis=-1)
    k = np.concatenate([1.0 - ch_s, -ch_s, -lam * sh_s], axis=-1)  # (..., 3): p, c, v rows
    gain = (k[..., :, None, None] * np.eye(2)).reshape(k.shape[:-1] + (6, 2))
    gain = np.broadcast_to(gain, const.shape[:-1] + (6, 2))
    return NextState(const, gain)


def tau_form(com, com_vel, stance, s, lam: float, t_dsp: float = 0.0):
    """``NextState.const`` as ``k0 + k_tau tau + k_inv / tau`` with ``tau = exp(lam r)``.

    Args:
      com, com_vel, stance, s, lam, t_dsp: as in `next_state`.

    Returns:
      ``(k0, k_tau, k_inv)``, each ``s.shape + (6,)``: ``k0 = [f, 0, 0]``; ``k_tau`` carries the
      DCM ``xi0 = c0 + v0 / lam`` and ``k_inv`` the converging mode ``eta0 = c0 - v0 / lam``.
    """
    _check_times(s=s, t_dsp=t_dsp)
    f = np.asarray(stance, dtype=float)
    c0, v0 = np.asarray(com, dtype=float) - f, np.asarray(com_vel, dtype=float)
    xi0, eta0 = c0 + v0 / lam, c0 - v0 / lam
    s = np.asarray(s, dtype=float)[..., None]
    ch, sh = np.cosh(lam * s), np.sinh(lam * s)
    # c3 = ch c1 + (ch T_DSP + sh / lam) v1, v3 = lam sh c1 + (lam sh T_DSP + ch) v1.
    kc, kv = ch * t_dsp + sh / lam, lam * sh * t_dsp + ch
    c_tau, c_inv = 0.5 * xi0 * (ch + lam * kc), 0.5 * eta0 * (ch - lam * kc)
    v_tau, v_inv = 0.5 * xi0 * (lam * sh + lam * kv), 0.5 * eta0 * (lam * sh - lam * kv)
    k_tau = np.concatenate([c_tau, c_tau, v_tau], axis=-1)
    k_inv = np.concatenate([c_inv, c_inv, v_inv], axis=-1)
    k0 = np.concatenate(
        [np.broadcast_to(f, c_tau.shape), np.zeros_like(c_tau), np.zeros_like(c_tau)], axis=-1
    )
    return k0, k_tau, k_inv


def flow_window_image(lam: float, t0, t1, horizon):
    """State change ``[dc, dv]`` at time ``horizon`` of a LIP flow from a unit acceleration acting
    over ``[t0, t1]`` (``0 <= t0 <= t1 <= horizon``, s; arrays broadcast):
    ``int_t0^t1 E(H - t) [0, 1]^T dt``, ``H = horizon``, which is
    ``dc = (cosh(lam (H - t0)) - cosh(lam (H - t1))) / lam^2`` and
    ``dv = (sinh(lam (H - t0)) - sinh(lam (H - t1))) / lam``.

    `testbed.sim.pushes.hlip_image` is ``a`` times this with the window ``[start, start + 0.05]``
    and the horizon ``T_SSP``.

    Returns:
      Array ``broadcast(t0, t1, horizon).shape + (2,)``, per unit acceleration (s^2 and s).
    """
    t0, t1, horizon = np.broadcast_arrays(*(np.asarray(t, dtype=float) for t in (t0, t1, horizon)))
    if np.any(t0 > t1) or np.any(t1 > horizon) or np.any(t0 < 0):
        raise ValueError("need 0 <= t0 <= t1 <= horizon for a push window")
    return _flow_window(lam, t0, t1, horizon)


def window_differences(lam: float, t0, t1, horizon):
    """``cosh(lam (H - t0)) - cosh(lam (H - t1))`` and the same with sinh (``H = horizon``): the
    time part of a constant acceleration's image over ``[t0, t1]``, without its factors
    ``1 / lam^2`` and ``1 / lam`` (`testbed.sim.pushes` scales it in its own order)."""
    a, b = lam * (horizon - t0), lam * (horizon - t1)
    return np.cosh(a) - np.cosh(b), np.sinh(a) - np.sinh(b)


def _flow_window(lam: float, t0, t1, horizon):
    cosh_part, sinh_part = window_differences(lam, t0, t1, horizon)
    return np.stack([cosh_part / lam**2, sinh_part / lam], axis=-1)


def _flow(lam: float, t, c, v):
    """``[c, v]`` after ``t`` s of the LIP flow: ``E(t) [c, v]`` written out (broadcasts)."""
    ch, sh = np.cosh(lam * t), np.sinh(lam * t)
    return ch * c + sh / lam * v, lam * sh * c + ch * v


def dsp_window_image(t0, t1, horizon):
    """``[dc, dv]`` at ``horizon`` of the double-support model (``c'' = a``) from a unit
    acceleration over ``[t0, t1]``: ``[((H - t0)^2 - (H - t1)^2) / 2, t1 - t0]``."""
    t0, t1, horizon = np.broadcast_arrays(*(np.asarray(t, dtype=float) for t in (t0, t1, horizon)))
    return np.stack([0.5 * ((horizon - t0) ** 2 - (horizon - t1) ** 2), t1 - t0], axis=-1)


def push_image(lam: float, t_dsp: float, r, s, t0, t1):
    """Per unit acceleration, the change ``[dp, dv]`` (per axis) at the next sample of a push acting
    over the absolute window ``[t0, t1]`` (s after the sampling instant; arrays broadcast).

    The window is cut to the three phases (single support ``[0, r]``, double support
    ``[r, r + T_DSP]``, single support ``[r + T_DSP, r + T_DSP + s]``); what falls after the next
    sample does not act before it. ``dc = dp`` at the next sample.

    Returns:
      Array ``broadcast(r, s, t0, t1).shape + (2,)`` (s^2, s).
    """
    r, s, t0, t1 = np.broadcast_arrays(*(np.asarray(t, dtype=float) for t in (r, s, t0, t1)))
    _check_times(r=r, s=s, t_dsp=t_dsp, t0=t0)
    if np.any(t1 < t0):
        raise ValueError("need t0 <= t1 for a push window")
    t_next = r + t_dsp  # next single-support start
    a1, b1 = np.clip(t0, 0.0, r), np.clip(t1, 0.0, r)
    g = _flow_window(lam, a1, b1, r)
    g = np.stack([g[..., 0] + t_dsp * g[..., 1], g[..., 1]], axis=-1)  # through the DSP
    a2, b2 = np.clip(t0, r, t_next), np.clip(t1, r, t_next)
    g = g + dsp_window_image(a2 - r, b2 - r, t_dsp)
    g = np.stack(_flow(lam, s, g[..., 0], g[..., 1]), -1)
    a3, b3 = np.clip(t0, t_next, t_next + s), np.clip(t1, t_next, t_next + s)
    return g + _flow_window(lam, a3 - t_next, b3 - t_next, s)


def carried_state(sample, tau: float, lam: float, windows=()):
    """The COM position and velocity (2,) of ``sample`` (a `SampleState`: ``com``, ``com_vel``,
    ``stance``) carried ``tau`` s by the LIP about its stance foot, under constant accelerations
    ``windows``: ``(accel (2,) m/s^2, t0, t1)`` acting from ``t0`` to ``t1`` s after it."""
    flow = lip_flow(lam, tau)  # (2, 2): [c, v] per axis
    stance = np.asarray(sample.stance, dtype=float)
    c0, v0 = np.asarray(sample.com, dtype=float) - stance, np.asarray(sample.com_vel, dtype=float)
    c, v = flow[0, 0] * c0 + flow[0, 1] * v0, flow[1, 0] * c0 + flow[1, 1] * v0
    for accel, t0, t1 in windows:
        g = push_image(lam, 0.0, tau, 0.0, t0, t1)  # [dc, dv] per unit acceleration
        c = c + g[0] * np.asarray(accel, dtype=float)
        v = v + g[1] * np.asarray(accel, dtype=float)
    return stance + c, v
