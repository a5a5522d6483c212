"""The DTCBF footstep filter as the walking controller calls it (controllers.footstep_qp behind the
controller's ``footstep_filter`` and ``timing_guard`` hooks)."""

from __future__ import annotations

import dataclasses

import numpy as np

from controllers import hlip
from controllers.footstep_qp import FootstepFilter, FootstepLimits


class ControllerFilter:
    """Adapter from the walking controller's ``footstep_filter`` to
    ``controllers.footstep_qp.FootstepFilter``.

    The controller passes the swing side ("l"/"r"); the DTCBF filter wants the stance side.
    """

    def __init__(self, obstacle, alpha: float, gait, robust_timing: bool = False):
        a_mat, b_mat, _ = hlip.planar_matrices(gait.hlip)
        limits = FootstepLimits(
            step_min=-gait.step_max,
            step_max=gait.step_max,
            width_min=gait.width_min,
            width_max=gait.width_max,
        )
        self.alpha = alpha
        models = ()
        if robust_timing:  # the durations timing adaptation chooses among: t_min to T_SSP
            durations = np.linspace(gait.t_min, gait.hlip.t_ssp, gait.timing_candidates)
            models = [
                hlip.planar_matrices(dataclasses.replace(gait.hlip, t_ssp=float(t)))[:2]
                for t in durations
            ]
        self.filter = FootstepFilter(obstacle, a_mat, b_mat, limits, step_models=models)

    def __call__(self, x_pre, u_nom, yaw, swing_side):
        stance = "right" if swing_side == "l" else "left"
        res = self.filter(x_pre, u_nom, self.alpha, heading=yaw, stance=stance)
        return res.u, res.active, res.slack

    def timing_guard(self, x_start, p_candidates):
        """Safety-aware timing adaptation: the candidate pre-impact COM positions with
        ``h(p) >= alpha h(x_start)``, the DTCBF condition of the step that began at ``x_start``."""
        h_start = float(self.filter.obstacle.signed_distance(np.asarray(x_start)[:2]))
        return self.filter.obstacle.signed_distance(p_candidates) >= self.alpha * h_start
