"""When the swing foot will touch down: the touchdown-time model of the step model
(docs/timing-aware.md, "Landing when the foot lands").

A decision ``(u, r)`` plans the touchdown ``r`` seconds ahead, but in the steps the rescue timing
shortens the foot lands ~20 ms early (`results/timing_aware/touchdown_timing/`). There the
whole-body QP weights the COM height above the swing task (`controllers.wbc.WbcGains`: the
height keeps the stance knee bent), so the foot rises less than its reference and stays below it,
and at the planned touchdown speed (0.15 m/s) each millimetre below is ~7 ms early. The PD error
dynamics (`controllers.timing.placement`) do not describe that trade: the vertical error decays
far slower than ``wn = 25 rad/s`` would have it.

The model: from the decision on, the clock runs to the touchdown ``r`` later (`SwingClock`: the
phase ``s`` continues at the rate ``(1 - s) / r``), so the height reference is
:func:`controllers.swing.swing_rows`' at that rate, then descends at ``late_speed`` past ``r``.
The foot's error below it, ``e0 = reference - foot`` measured against that re-timed reference,
decays as ``e0 exp(-decay tau)``, at ``decay_above`` instead when the foot is above its
reference (``e0 < 0``: lowering the foot is not what the QP trades away). The foot touches down
at the first control tick at or after the time ``tau`` where the reference minus the error
reaches the target's height (found on a 2 ms grid, then by `scipy.optimize.brentq`); `contact`
returns that time from the decision.

``DECAY = 0`` (below, the error persists) and ``DECAY_ABOVE = 8`` 1/s are what the calibration
found (``experiments.touchdown_timing --decays --decays-above``, on trials the validation does not
use): below, 0 has the smallest rms error on the short steps, the ones the model is for (on all
steps the rates 0-8 are within 0.1 ms rms of each other); above, 8 has the smallest rms on the
steps with the foot above its reference. The model's error on held-out trials is in that
study's report. A tilted foot's lowest corner was tried as the height that touches, and made the
prediction worse: the foot is levelled again by the touchdown.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.optimize import brentq

from controllers.swing import swing_heights

DECAY = 0.0  # 1/s: the vertical error's decay below the reference (calibrated, module doc)
DECAY_ABOVE = 8.0  # 1/s: its decay above the reference (calibrated, module doc)
BRACKET = 2e-3  # s: the grid that brackets the first crossing before it is refined


class SwingDescent(NamedTuple):
    """The swing's vertical state at a decision (module doc); heights in m, world frame.

    Attributes:
      phase: the swing phase ``s`` now.
      foot_z: the swing sole's height now.
      start_z: the sole's height at lift-off.
      target_z: the footstep's height (the ground).
      late_z: with ``phase >= 1`` (past the planned touchdown), the reference's height now.
      height: the swing's apex clearance.
      touchdown_speed: the planned downward speed at the touchdown, m/s.
      late_speed: the descent speed past the planned touchdown, m/s.
      tick: the control period, s (the touchdown is detected at a tick).
      decay: the error's decay rate with the foot below its reference (``e0 > 0``), 1/s.
      decay_above: the error's decay rate with the foot above its reference, 1/s.
    """

    phase: float
    foot_z: float
    start_z: float
    target_z: float
    late_z: float
    height: float
    touchdown_speed: float
    late_speed: float
    tick: float
    decay: float = DECAY
    decay_above: float = DECAY_ABOVE

    def reference(self, r: float, tau):
        """The height reference ``tau`` s after a decision that plans the touchdown ``r`` s ahead:
        an array for an array ``tau`` (T,), a float for a float (the root finder's calls)."""
        if not isinstance(tau, float):
            tau = np.asarray(tau, dtype=float)
        if self.phase >= 1.0 or r <= 0.0:  # past the planned touchdown: the late descent
            start = self.late_z if self.phase >= 1.0 else self.target_z
            return start - self.late_speed * tau
        swing = r / (1.0 - self.phase)  # the swing time at the re-timed phase rate
        path = swing_heights(self.phase + np.minimum(tau, r) / swing, self.start_z, self.target_z,
                             swing, self.height, self.touchdown_speed)  # fmt: skip
        return path - self.late_speed * np.maximum(tau - r, 0.0)

    def error(self, r: float) -> float:
        """``e0``: the re-timed reference minus the foot's height at the decision, m (> 0: the
        foot below its reference)."""
        return float(self.reference(r, 0.0)) - self.foot_z

    def gap(self, r: float, tau):
        """The predicted sole height above the target ``tau`` s after the decision (an array for
        an array, a float for a float)."""
        return self._gap(r, tau, self.error(r))

    def _gap(self, r: float, tau, e0: float):
        rate = self.decay if e0 >= 0 else self.decay_above
        return self.reference(r, tau) - e0 * np.exp(-rate * tau) - self.target_z

    def crossing(self, r: float) -> float:
        """The time after the decision at which the predicted sole reaches the target height, s
        (0 if it is there already)."""
        r = float(r)
        if not (math.isfinite(r) and r >= 0):
            raise ValueError(f"the remaining time must be finite and >= 0 (s), got {r}")
        if self.foot_z <= self.target_z:  # the sole is at the target already
            return 0.0
        # past r the reference falls at late_speed, and the error is at most |e0|: the crossing
        # comes by this bound
        e0 = self.error(r)
        horizon = r + abs(e0) / self.late_speed + 2 * BRACKET
        grid = np.arange(0.0, horizon + BRACKET, BRACKET)
        below = np.flatnonzero(self._gap(r, grid, e0) <= 0)
        if not below.size:
            raise ValueError(f"no touchdown within {horizon:.3f} s of the decision")
        i = below[0]
        return float(brentq(lambda t: float(self._gap(r, t, e0)), grid[i - 1], grid[i], xtol=1e-12))

    def contact(self, r: float) -> float:
        """The predicted time from the decision to the touchdown, s: the first control tick at
        or after the crossing (`crossing`), at least one tick."""
        ticks = math.ceil(self.crossing(r) / self.tick - 1e-9)
        return max(ticks, 1) * self.tick
