"""Random planar pushes on the torso, and their exact image in the HLIP step-to-step model.

One push per step: a horizontal force on the torso's COM, constant for ``duration`` seconds,
starting at a uniformly random time of the single-support phase (it always ends before the planned
impact), sized so that the robot's COM velocity changes by ``dv``, a vector uniform in the disk of
radius ``dmax`` (m/s): ``F = m_robot dv / duration``.

HLIP image: in the LIP a constant force adds ``a = F / m`` to ``c''`` over ``[t0, t1]``; propagated
to the planned impact ``T`` it changes the pre-impact state by

    dc = a (cosh(lam (T - t0)) - cosh(lam (T - t1))) / lam^2
    dv = a (sinh(lam (T - t0)) - sinh(lam (T - t1))) / lam

and the global COM position by the same ``dc`` (the stance foot does not move). That is the paper's
disturbance ``d = [d_p, d_v]`` with ``d_p = dc``, so the reduced-order model can be disturbed by the
very same pushes as the full body.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from controllers.hlip import HlipConfig
from controllers.timing.step_map import window_differences
from testbed.stats.delta_sigma import triangle_delta_sigma

PUSH_DURATION = 0.05  # s, how long each push's force acts


@dataclasses.dataclass(frozen=True)
class PushConfig:
    dmax: float  # radius of the COM velocity change, m/s
    duration: float = PUSH_DURATION  # s
    t_ssp: float = HlipConfig.t_ssp  # planned single-support duration, s


class Push(NamedTuple):
    start: float  # time after the step's start, s
    duration: float  # s
    dv: np.ndarray  # (2,) COM velocity change, m/s


def sample_push(rng: np.random.Generator, config: PushConfig, earliest: float = 0.0) -> Push:
    """One push: ``dv`` uniform in the disk of radius ``dmax``, start uniform in
    ``[earliest, T - duration]``.

    ``earliest = 0`` is the scenario's push; ``earliest > 0`` (s into the step) draws its law given
    that it has not started by then: the start is uniform, so given ``start >= earliest`` it is
    uniform on the rest of the window, and ``dv`` is independent of it (the assumption audit's fresh
    push at a commit that came before it, testbed.study.commit_audit).
    """
    last = config.t_ssp - config.duration
    if not 0.0 <= earliest <= last + 1e-9:  # the plant's tolerance on times
        raise ValueError(f"earliest must be in [0, {last:g}] s (the latest start), got {earliest}")
    radius = config.dmax * np.sqrt(rng.uniform())
    angle = rng.uniform(0.0, 2.0 * np.pi)
    start = rng.uniform(min(earliest, last), last)
    return Push(start, config.duration, radius * np.array([np.cos(angle), np.sin(angle)]))


def push_force(push: Push, robot_mass: float) -> np.ndarray:
    """World-frame force (3,) that changes the COM velocity by ``push.dv``, N."""
    return np.append(robot_mass * push.dv / push.duration, 0.0)


def hlip_image(push: Push, lam: float, t_ssp: float) -> np.ndarray:
    """The push's disturbance ``d = [d_p (2), d_v (2)]`` on the next pre-impact HLIP state.

    Not `image_gains` times ``dv``: that rounds differently from ``(dv / duration) (...) / lam^2``,
    the order the stored trial records were computed in.
    """
    t0, t1 = push.start, push.start + push.duration
    a = push.dv / push.duration
    cosh_part, sinh_part = window_differences(lam, t0, t1, t_ssp)
    return np.concatenate([a * cosh_part / lam**2, a * sinh_part / lam])


def position_gain_range(lam: float, config: PushConfig) -> tuple[float, float]:
    """Range over push start times of ``|d_p| / |dv|`` (how much of a push reaches the COM
    position)."""
    starts = np.array([0.0, config.t_ssp - config.duration])
    gains = [
        np.linalg.norm(
            hlip_image(Push(s, config.duration, np.array([1.0, 0.0])), lam, config.t_ssp)[:2]
        )
        for s in starts
    ]
    return min(gains), max(gains)


def image_gains(lam: float, t_ssp: float, t0, duration: float = PUSH_DURATION):
    """Per unit ``dv``, the position and velocity parts of a push's HLIP image for start times
    ``t0``: ``(cosh(lam (T - t0)) - cosh(lam (T - t1))) / (lam^2 duration)`` and the same with sinh
    over ``lam duration`` (the module doc's formula, vectorized; `hlip_image` is the per-push
    form)."""
    cosh_part, sinh_part = window_differences(lam, t0, t0 + duration, t_ssp)
    return cosh_part / (lam**2 * duration), sinh_part / (lam * duration)


def push_gain_moments(lam: float, t_ssp: float, duration: float = PUSH_DURATION, n: int = 64):
    """``E[g]``, ``E[g^2]`` and ``max g`` of the position gain ``g(t0) = |d_p| / |dv|`` of a push.

    ``t0`` is uniform on ``[0, T - duration]``; Gauss-Legendre quadrature with ``n`` nodes (g is
    smooth).
    """
    x, w = np.polynomial.legendre.leggauss(n)
    t0 = 0.5 * (x + 1.0) * (t_ssp - duration)
    g, _ = image_gains(lam, t_ssp, t0, duration)
    _, g_max = position_gain_range(lam, PushConfig(1.0, duration, t_ssp))
    return float(w @ g / 2.0), float(w @ g**2 / 2.0), float(g_max)


class AnalyticDeltaSigma(NamedTuple):
    """The appendix's delta and sigma of the push's position image, with the moments they come
    from."""

    delta: float  # m
    sigma: float  # m
    mean_norm: float  # E||d_p||, m
    max_norm: float  # max ||d_p||, m
    mean_sq_norm: float  # E||d_p||^2, m^2
    gain_mean: float  # E[g(t0)], s
    gain_sq_mean: float  # E[g(t0)^2], s^2
    gain_max: float  # max g(t0), s

    def to_dict(self) -> dict:
        """JSON-able, as ``results.json`` stores it under ``analytic``."""
        return dict(zip(self._fields, self))


def analytic_delta_sigma(
    dmax: float, lam: float, t_ssp: float, duration: float = PUSH_DURATION
) -> AnalyticDeltaSigma:
    """Appendix (triangle inequality) delta and sigma for the push's position image
    ``d_p = g(t0) dv``.

    ``dv`` uniform in the disk of radius dmax: ``E||dv|| = 2/3 dmax``, ``E||dv||^2 = dmax^2 / 2``;
    with ``t0`` independent, ``E||d_p|| = E[g] 2/3 dmax``, ``max||d_p|| = max g dmax``,
    ``E||d_p||^2 = E[g^2] dmax^2 / 2``, and ``testbed.stats.delta_sigma.triangle_delta_sigma`` gives
    (delta, sigma).
    """
    eg, eg2, gmax = push_gain_moments(lam, t_ssp, duration)
    mean_norm, max_norm, mean_sq = eg * 2.0 / 3.0 * dmax, gmax * dmax, eg2 * dmax**2 / 2.0
    delta, sigma = triangle_delta_sigma(mean_norm, max_norm, mean_sq)
    return AnalyticDeltaSigma(
        delta=float(delta),
        sigma=float(sigma),
        mean_norm=mean_norm,
        max_norm=max_norm,
        mean_sq_norm=mean_sq,
        gain_mean=eg,
        gain_sq_mean=eg2,
        gain_max=gmax,
    )


def sample_push_images(
    rng: np.random.Generator,
    dmax: float,
    shape: tuple,
    lam: float,
    t_ssp: float,
    duration: float = PUSH_DURATION,
) -> np.ndarray:
    """Vectorized draws of the push's HLIP image ``[d_p, d_v]`` (shape + (4,)), as `sample_push` +
    `hlip_image`."""
    radius = dmax * np.sqrt(rng.uniform(size=shape))
    angle = rng.uniform(0.0, 2.0 * np.pi, size=shape)
    t0 = rng.uniform(0.0, t_ssp - duration, size=shape)
    gp, gv = image_gains(lam, t_ssp, t0, duration)
    dv = radius[..., None] * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
    return np.concatenate([gp[..., None] * dv, gv[..., None] * dv], axis=-1)
