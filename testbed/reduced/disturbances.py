"""Disturbance distributions for the HLIP step map: ``d = [d_p (2), d_v (2)]``.

``d_p`` adds to the global and the relative COM position, ``d_v`` to the COM velocity (the paper's D
matrix). Each distribution knows its analytic ``(delta, sigma)`` for ``h = ||p - rho|| - r``, which
only sees the position part ``b = d_p`` (see testbed/delta_sigma.py for the derivations):

- ``box``: each of the four components uniform on ``[-dmax, dmax]`` (the paper's code);
  ``(2 dmax, dmax / sqrt 3)``, the code's first-order values.
- ``ball``: ``d_p`` uniform on the disk of radius ``dmax`` and, independently, ``d_v`` too (the
  paper's text); ``(5/3 dmax, dmax / sqrt 2)`` from the appendix.
- ``truncnorm``: each part isotropic Gaussian, std ``dmax / 2`` per component, truncated to the disk
  of radius ``dmax``; the appendix's triangle-inequality values ``(E||b|| + dmax, sqrt(E||b||^2))``
  with the truncated-Rayleigh moments in closed form.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from testbed.stats import delta_sigma

DISTRIBUTIONS = ("box", "ball", "truncnorm")


def _check_dmax(dmax) -> float:
    dmax = float(dmax)
    if not (math.isfinite(dmax) and dmax >= 0):
        raise ValueError(f"dmax must be finite and >= 0 (m or m/s), got {dmax}")
    return dmax


@dataclasses.dataclass(frozen=True)
class BoxDisturbance:
    """Each component uniform on ``[-dmax, dmax]``."""

    dmax: float  # half-width, m (position part) and m/s (velocity part)
    name = "box"

    def __post_init__(self):
        _check_dmax(self.dmax)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws (n, 4), stored component-major (the transpose is C-contiguous)."""
        out = rng.random((4, n))
        out *= 2.0 * self.dmax
        out -= self.dmax
        return out.T

    def delta_sigma(self) -> tuple[float, float]:
        return delta_sigma.box_uniform_delta_sigma(self.dmax)

    def position_moments(self) -> tuple[float, float, float]:
        """``(E||b||, max||b||, E||b||^2)`` of the position part: ||b|| reaches sqrt(2) dmax."""
        # E||b|| for b uniform on [-1, 1]^2: (sqrt 2 + asinh 1) / 3.
        return (
            self.dmax * (math.sqrt(2.0) + math.asinh(1.0)) / 3.0,
            math.sqrt(2.0) * self.dmax,
            2.0 * self.dmax**2 / 3.0,
        )


def _disk(rng: np.random.Generator, n: int, radius_unit: np.ndarray, scale: float, out: np.ndarray):
    """Writes points with radii ``scale * radius_unit`` and uniform angles into ``out`` (2, n)."""
    angle = rng.random(n)
    angle *= 2.0 * math.pi
    radius_unit *= scale
    np.multiply(radius_unit, np.cos(angle), out=out[0])
    np.multiply(radius_unit, np.sin(angle), out=out[1])


@dataclasses.dataclass(frozen=True)
class BallDisturbance:
    """``d_p`` and ``d_v`` independently uniform on the disk of radius ``dmax``."""

    dmax: float  # disk radius, m (position part) and m/s (velocity part)
    name = "ball"

    def __post_init__(self):
        _check_dmax(self.dmax)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        out = np.empty((4, n))  # component-major, returned transposed
        for part in (slice(0, 2), slice(2, 4)):
            _disk(rng, n, np.sqrt(rng.random(n)), self.dmax, out[part])
        return out.T

    def delta_sigma(self) -> tuple[float, float]:
        return delta_sigma.ball_uniform_delta_sigma(self.dmax)

    def position_moments(self) -> tuple[float, float, float]:
        return 2.0 * self.dmax / 3.0, self.dmax, self.dmax**2 / 2.0


# Truncated isotropic Gaussian on the disk: std s = dmax / 2 per component, so the truncation radius
# is R = 2 s and t = R^2 / (2 s^2) = 2. The radius has density r e^{-r^2 / (2 s^2)} / (s^2 (1 -
# e^{-t})).
_TN_STD = 0.5  # per-component std, in units of dmax
_TN_T = 1.0 / (2.0 * _TN_STD**2)  # R^2 / (2 s^2)


def truncated_rayleigh_moments(std: float, radius: float) -> tuple[float, float]:
    """``(E r, E r^2)`` of a 2-D isotropic Gaussian (per-component ``std``) truncated to
    ``r <= radius``.

    Closed form: with ``t = R^2 / (2 s^2)`` and ``Z = 1 - e^{-t}``,
    ``E r = (s sqrt(pi / 2) erf(R / (s sqrt 2)) - R e^{-t}) / Z`` and
    ``E r^2 = 2 s^2 (1 - (1 + t) e^{-t}) / Z``.
    """
    if radius == 0.0:
        return 0.0, 0.0
    t = radius**2 / (2.0 * std**2)
    z = -math.expm1(-t)
    mean = (
        std * math.sqrt(math.pi / 2.0) * math.erf(radius / (std * math.sqrt(2.0)))
        - radius * math.exp(-t)
    ) / z
    mean_sq = 2.0 * std**2 * (1.0 - (1.0 + t) * math.exp(-t)) / z
    return mean, mean_sq


@dataclasses.dataclass(frozen=True)
class TruncNormDisturbance:
    """Each 2-D part isotropic Gaussian (std ``dmax / 2`` per component) truncated to radius
    ``dmax``."""

    dmax: float  # truncation radius, m (position part) and m/s (velocity part)
    name = "truncnorm"

    def __post_init__(self):
        _check_dmax(self.dmax)

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """Radial inverse CDF: ``r = s sqrt(-2 log(1 - U (1 - e^{-t})))``, uniform angle."""
        out = np.empty((4, n))  # component-major, returned transposed
        z = -math.expm1(-_TN_T)
        for part in (slice(0, 2), slice(2, 4)):
            u = rng.random(n)
            u *= -z
            radius = np.sqrt(-2.0 * np.log1p(u))  # in units of s
            _disk(rng, n, radius, _TN_STD * self.dmax, out[part])
        return out.T

    def position_moments(self) -> tuple[float, float, float]:
        mean, mean_sq = truncated_rayleigh_moments(_TN_STD * self.dmax, self.dmax)
        return mean, self.dmax, mean_sq

    def delta_sigma(self) -> tuple[float, float]:
        return delta_sigma.triangle_delta_sigma(*self.position_moments())


Disturbance = BoxDisturbance | BallDisturbance | TruncNormDisturbance
_CLASSES = {"box": BoxDisturbance, "ball": BallDisturbance, "truncnorm": TruncNormDisturbance}


def make_disturbance(name: str, dmax: float) -> Disturbance:
    """The distribution called ``name`` ('box', 'ball' or 'truncnorm') with size ``dmax`` (finite,
    >= 0)."""
    if name not in _CLASSES:
        raise ValueError(f"unknown disturbance {name!r}; choices are {', '.join(DISTRIBUTIONS)}")
    return _CLASSES[name](_check_dmax(dmax))
