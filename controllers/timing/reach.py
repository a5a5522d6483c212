"""The swing's reach: which footsteps a decision made during the swing may still choose.

With the re-planned swing path (`controllers.swing.SwingClock`, ``replan=True``) a new target ``g``
re-plans the horizontal path as the quintic in time from the reference's current state to ``g`` at
rest after ``L = max(r, min_segment)`` seconds (`controllers.swing.quintic_segment`), ``r`` the
remaining single-support time. That segment is affine in ``g``: moving the target by ``d`` from
the one in force adds ``d a(s) / L^2`` to the reference's acceleration,
``a(s) = 60 s (1 - 3 s + 2 s^2)`` (``s = tau / L``), whose largest magnitude is ``10 / sqrt(3)``
at ``s = (3 -+ sqrt(3)) / 6``. So a decision whose footstep differs from the one in force by at most

    w(r) = a_max L^2 / (10 / sqrt(3))      per axis of the heading frame

adds at most ``a_max`` (m/s^2) to the swing's acceleration along that axis, against the path
re-planned to the footstep in force over the same ``L``: that is the path in force itself when
``r >= min_segment``; with less time left, any re-plan also stretches the rest of the path to
``min_segment`` (the touchdown waits for it). `SwingReach` turns that
into a box around the footstep in force, intersected with the footstep limits, so the filter's
exact box solver (`controllers.footstep_qp`) still applies; where the DTCBF row cannot be met in
the smaller box, the filter's slack says by how much (docs/timing-aware.md, "The swing's reach").
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from controllers.footstep_qp import FootstepLimits

PEAK = 10.0 / math.sqrt(3.0)  # max |a(s)| of a rest-to-rest quintic, per unit move and L^2


@dataclasses.dataclass(frozen=True)
class SwingReach:
    """The box of footsteps a decision ``r`` seconds before touchdown may choose.

    Attributes:
      accel: the largest acceleration a change of target may add to the swing reference, per
        heading-frame axis, m/s^2.
      min_segment: the re-planned swing's shortest segment, s (`controllers.swing.SwingClock`).
    """

    accel: float
    min_segment: float = 0.08

    def __post_init__(self):
        if not (np.isfinite(self.accel) and self.accel > 0):
            raise ValueError(f"accel must be finite and > 0 (m/s^2), got {self.accel}")
        if not (np.isfinite(self.min_segment) and self.min_segment > 0):
            raise ValueError(f"min_segment must be finite and > 0 (s), got {self.min_segment}")

    def half_width(self, r: float) -> float:
        """How far (m, per heading-frame axis) the footstep may move ``r`` s before touchdown."""
        length = max(float(r), self.min_segment)
        return self.accel * length * length / PEAK

    def limits(
        self, limits: FootstepLimits, u_ref, heading: float, stance: str, r: float
    ) -> FootstepLimits:
        """``limits`` intersected with the box of half-width `half_width` ``(r)`` around ``u_ref``
        (the footstep in force, global axes from the stance foot, m), in the heading frame. A
        ``u_ref`` outside ``limits`` (the heading turned since it was chosen) is first moved to
        the nearest footstep inside them, so the box is never empty."""
        c, s = math.cos(heading), math.sin(heading)
        u = np.asarray(u_ref, dtype=float)
        w0, w1 = c * u[0] + s * u[1], -s * u[0] + c * u[1]  # heading frame
        lat_lo, lat_hi = limits.lateral_range(stance)
        w0 = min(max(w0, limits.step_min), limits.step_max)
        w1 = min(max(w1, lat_lo), lat_hi)
        half = self.half_width(r)
        lo0, hi0 = max(limits.step_min, w0 - half), min(limits.step_max, w0 + half)
        lo1, hi1 = max(lat_lo, w1 - half), min(lat_hi, w1 + half)
        if stance == "right":  # the lateral range is (width_min, width_max)
            return FootstepLimits(lo0, hi0, lo1, hi1)
        return FootstepLimits(lo0, hi0, -hi1, -lo1)  # left: (-width_max, -width_min)
