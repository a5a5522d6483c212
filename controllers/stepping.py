"""HLIP stepping: predict the pre-impact state from the measured COM and choose the next footstep.

Each control tick of a step the planner
  1. predicts the pre-impact COM state with the exact LIP solution
     ``[c, v](T) = E(T - t) [c, v](t)`` (``c`` relative to the stance foot's sole centre, the HLIP
     pivot), per horizontal axis;
  2. rotates it into the heading frame and applies ``u = u_des + K (x - x_des)`` per axis: the
     period-1 orbit in the sagittal axis, the period-2 orbit in the lateral axis (steps alternate
     left/right);
  3. clips the step to the footstep limits (step length box; lateral step width between
     ``width_min`` and ``width_max`` on the swing foot's side, so the legs never cross);
  4. returns the footstep in the global frame, with the predicted 6-D HLIP state ``[p, c, v]`` that
     the DTCBF filter needs.

Step-timing adaptation (``adapt_timing``): the step time is the one lever the fixed-timing HLIP
lacks. A lateral push toward the stance foot needs a cross-over step, which the width limit forbids;
with the timing fixed the next steps saturate and the COM runs away (the reduced LIP with these
limits, re-planned like the controller, runs away in 12% of 30 s walks at dmax = 0.2, the full body
fell in 40%; with the adaptation the LIP in ~0.1% at dmax 0.25, the full body 0/100 at 0.2). So
while the footstep for the planned duration is clipped by the limits,
:meth:`StepPlanner.adapt_duration` shortens the remaining step time (down to ``t_min``): for each
candidate it predicts the clipped footstep, the next (nominal-time, clipped) step, and scores the
pre-impact state two steps ahead against the orbit (``c`` and ``v / lam``, in the heading frame).
Unsaturated steps keep the nominal ``T_SSP``, so the undisturbed gait and small pushes are the
paper's fixed-timing HLIP; only the rescue steps leave it (their step-to-step residual shows it).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from controllers import hlip


@dataclasses.dataclass(frozen=True)
class GaitConfig:
    """Stepping parameters (defaults: the paper's 3 steps/s gait)."""

    hlip: hlip.HlipConfig = hlip.HlipConfig()
    width: float = 0.25  # nominal lateral foot spacing of the period-2 orbit, m
    width_min: float = 0.10  # smallest lateral step toward the swing side, m
    width_max: float = 0.50  # largest lateral step, m
    step_max: float = 0.35  # largest sagittal step (either direction), m
    pole_sagittal: float = 0.3  # closed-loop eigenvalue of the sagittal stepping law (0: deadbeat)
    pole_lateral: float = 0.0  # closed-loop eigenvalue of the lateral stepping law
    adapt_timing: bool = (
        True  # re-choose the step time while the footstep saturates (see module doc)
    )
    t_min: float = 0.20  # shortest adapted single-support duration, s
    min_remaining: float = 0.10  # an adapted step leaves the swing foot at least this long, s
    timing_candidates: int = 9  # candidate durations per adaptation


_COST_TIE = 1e-8  # m^2: lookahead costs this close count as equal (0.1 mm in c or in v / lam)


def _pairs(*vectors) -> list[tuple[float, float]]:
    """First two entries of each vector as Python floats (scalar math beats numpy on 2-vectors)."""
    return [(float(v[0]), float(v[1])) for v in vectors]


def _to_heading(cos: float, sin: float, x: float, y: float) -> tuple[float, float]:
    """Global-frame 2-vector in the heading frame (``heading_rotation(yaw).T @ [x, y]``)."""
    return cos * x + sin * y, -sin * x + cos * y


def heading_rotation(yaw: float) -> np.ndarray:
    """2-D rotation from the heading frame to the global frame."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s], [s, c]])


class StepPlan(NamedTuple):
    x_pre: np.ndarray  # (6,) predicted pre-impact HLIP state [p, c, v] (global frame)
    u_nom: np.ndarray  # (2,) nominal footstep, global frame, relative to the stance foot, m
    u_heading: np.ndarray  # (2,) the same in the heading frame, after the limits
    time_to_impact: float  # s


class StepPlanner:
    """HLIP footstep planner; a pure function of the measured state (no memory)."""

    def __init__(self, config: GaitConfig = GaitConfig()):
        self.config = config
        h = config.hlip
        self.A, self.B = hlip.step_matrices(h)
        self.gains = np.stack(
            [hlip.stepping_gain(h, p) for p in (config.pole_sagittal, config.pole_lateral)]
        )  # (axis, 2)
        self._cache: dict = {}  # desired orbit per (v_heading, swing side)

    def predict(self, com_xy, com_vel_xy, stance_xy, time_to_impact: float) -> np.ndarray:
        """Predicted pre-impact 6-D state ``[p, c, v]`` (global frame) by the exact LIP flow."""
        (px, py), (cx, cy), (vx, vy) = _pairs(stance_xy, com_xy, com_vel_xy)
        (cx, vx), (cy, vy) = self._flow(cx - px, vx, cy - py, vy, time_to_impact)
        return np.array([px + cx, py + cy, cx, cy, vx, vy])

    def _flow(self, cx: float, vx: float, cy: float, vy: float, t: float):
        """Both axes' ``[c, v]`` after ``t`` s of the LIP flow (scalar math: runs every re-plan)."""
        lam = self.config.hlip.lam
        t = max(float(t), 0.0)
        ch, sh = math.cosh(lam * t), math.sinh(lam * t)
        f01, f10 = sh / lam, lam * sh
        return (ch * cx + f01 * vx, f10 * cx + ch * vx), (ch * cy + f01 * vy, f10 * cy + ch * vy)

    def desired(self, v_heading: np.ndarray, swing_side: str):
        """Desired pre-impact ``[c, v]`` per heading axis (2, 2) and desired steps (2,)."""
        key = (float(v_heading[0]), float(v_heading[1]))
        out = self._cache.get(key)
        if out is None:
            if (
                len(self._cache) >= 32
            ):  # the command changes (ramps, integral action): keep it bounded
                self._cache.clear()
            out = self._cache[key] = self._desired(v_heading)
        return out[swing_side]

    def _desired(self, v_heading) -> dict:
        """:meth:`desired` for both swing sides (one period-1 and one period-2 orbit serve both)."""
        h, cfg = self.config.hlip, self.config
        x_sag, u_sag = hlip.period1_orbit(v_heading[0], h)
        x1, x2, u1, u2 = hlip.period2_orbit(v_heading[1], cfg.width, h)
        # u1 = mean + width moves the swing foot to the left: the left foot's step.
        return {
            side: (np.stack([x_sag, x_lat]), np.array([u_sag, u_lat]))
            for side, x_lat, u_lat in (("l", x1, u1), ("r", x2, u2))
        }

    def clip(self, u_heading: np.ndarray, swing_side: str) -> np.ndarray:
        """Footstep limits in the heading frame."""
        return np.array(self._clip_xy(float(u_heading[0]), float(u_heading[1]), swing_side))

    def _clip_xy(self, ux: float, uy: float, swing_side: str) -> tuple[float, float]:
        cfg = self.config
        lo, hi = (
            (cfg.width_min, cfg.width_max)
            if swing_side == "l"
            else (-cfg.width_max, -cfg.width_min)
        )
        return min(max(ux, -cfg.step_max), cfg.step_max), min(max(uy, lo), hi)

    def _law_xy(self, c_h, v_h, swing_side: str, v_heading):
        """Stepping law per heading axis for one pre-impact state: (raw, clipped) footsteps."""
        x_des, u_des = self.desired(v_heading, swing_side)
        (xs, vs), (xl, vl) = x_des.tolist()
        (gs_c, gs_v), (gl_c, gl_v) = self.gains.tolist()
        us, ul = u_des.tolist()
        raw = (
            us + (c_h[0] - xs) * gs_c + (v_h[0] - vs) * gs_v,
            ul + (c_h[1] - xl) * gl_c + (v_h[1] - vl) * gl_v,
        )
        return raw, self._clip_xy(raw[0], raw[1], swing_side)

    def _clip_rows(self, u: np.ndarray, swing_side: str) -> np.ndarray:
        """:meth:`clip` for an (n, 2) array of heading-frame steps."""
        cfg = self.config
        u = u.copy()
        np.clip(u[:, 0], -cfg.step_max, cfg.step_max, out=u[:, 0])
        lo, hi = (
            (cfg.width_min, cfg.width_max)
            if swing_side == "l"
            else (-cfg.width_max, -cfg.width_min)
        )
        np.clip(u[:, 1], lo, hi, out=u[:, 1])
        return u

    def _policy_rows(
        self, c: np.ndarray, v: np.ndarray, x_des: np.ndarray, u_des: np.ndarray, swing_side: str
    ) -> np.ndarray:
        """Clipped stepping law for (n, 2) heading-frame pre-impact states."""
        u = u_des + (c - x_des[:, 0]) * self.gains[:, 0] + (v - x_des[:, 1]) * self.gains[:, 1]
        return self._clip_rows(u, swing_side)

    def adapt_duration(
        self,
        com_xy,
        com_vel_xy,
        stance_xy,
        t_in: float,
        duration: float,
        swing_side: str,
        v_des_global,
        yaw: float = 0.0,
        allowed=None,
    ) -> float:
        """Planned single-support duration after timing adaptation (``duration`` if the step is not
        clipped).

        Args:
          com_xy, com_vel_xy, stance_xy: as in :meth:`plan` (global frame).
          t_in: time since lift-off, s.
          duration: currently planned duration of this step, s.
          swing_side: the foot that will land.
          v_des_global: desired velocity (2,), m/s.
          yaw: heading, rad.
          allowed: optional ``allowed(p (n, 2)) -> (n,) bool`` on the candidates' predicted
            pre-impact COM positions (global): if some but not all are allowed, the choice is made
            among the allowed ones (a safety-aware adaptation; None: every candidate, the default
            behaviour).
        """
        cfg, lam = self.config, self.config.hlip.lam
        lo = max(cfg.t_min - t_in, cfg.min_remaining)
        rem = max(duration - t_in, 0.0)
        if rem <= lo:  # too late to adapt
            return duration
        cos, sin = math.cos(yaw), math.sin(yaw)
        (px, py), (cx, cy), (vx, vy), (dx, dy) = _pairs(stance_xy, com_xy, com_vel_xy, v_des_global)
        c0, v0 = _to_heading(cos, sin, cx - px, cy - py), _to_heading(cos, sin, vx, vy)
        v_h = _to_heading(cos, sin, dx, dy)
        (c_sag, v_sag), (c_lat, v_lat) = self._flow(c0[0], v0[0], c0[1], v0[1], rem)
        raw, clipped = self._law_xy((c_sag, c_lat), (v_sag, v_lat), swing_side, v_h)
        if raw == clipped:
            return duration  # the current plan is not clipped: keep it
        c0, v0, v_h = np.array(c0), np.array(v0), np.array(v_h)
        x_des, u_des = self.desired(v_h, swing_side)
        other = "r" if swing_side == "l" else "l"
        x_des2, u_des2 = self.desired(v_h, other)
        # Only shorter: a step is never lengthened, so the planned duration only falls within a step
        # (the reduced LIP gains nothing from longer steps: 0.1% vs 0.1% runaways at dmax 0.25 with
        # or without).
        remaining = np.append(rem, np.linspace(lo, rem, cfg.timing_candidates, endpoint=False))
        ch, sh = np.cosh(lam * remaining)[:, None], np.sinh(lam * remaining)[:, None]
        c1, v1 = ch * c0 + sh / lam * v0, lam * sh * c0 + ch * v0  # pre-impact, per candidate
        u1 = self._policy_rows(c1, v1, x_des, u_des, swing_side)
        a, b = self.A, self.B[:, 0]  # one nominal-time step: x+ = A x + B u (includes the DSP)
        c2, v2 = a[0, 0] * c1 + a[0, 1] * v1 + b[0] * u1, a[1, 0] * c1 + a[1, 1] * v1 + b[1] * u1
        u2 = self._policy_rows(c2, v2, x_des2, u_des2, other)
        c3, v3 = a[0, 0] * c2 + a[0, 1] * v2 + b[0] * u2, a[1, 0] * c2 + a[1, 1] * v2 + b[1] * u2
        cost = ((c3 - x_des[:, 0]) ** 2 + ((v3 - x_des[:, 1]) / lam) ** 2).sum(axis=1)
        if allowed is not None:
            p1 = np.column_stack(
                [px + cos * c1[:, 0] - sin * c1[:, 1], py + sin * c1[:, 0] + cos * c1[:, 1]]
            )
            ok = np.asarray(allowed(p1), dtype=bool)
            if ok.any() and not ok.all():
                cost = np.where(ok, cost, np.inf)
        # Several durations often recover exactly (cost ~1e-32): take the longest of the near-best
        # ones (closest to T_SSP, gentlest swing), not whichever rounding favours.
        near = np.flatnonzero(cost <= cost.min() + _COST_TIE)
        best = int(near[np.argmax(remaining[near])])
        return float(t_in + remaining[best])

    def plan(
        self,
        com_xy,
        com_vel_xy,
        stance_xy,
        time_to_impact: float,
        swing_side: str,
        v_des_global,
        yaw: float = 0.0,
    ) -> StepPlan:
        """Nominal next footstep from the measured COM state.

        Args:
          com_xy, com_vel_xy: measured COM position and velocity (2,), global frame.
          stance_xy: stance sole centre (2,), global.
          time_to_impact: remaining planned single-support time, s.
          swing_side: "l" or "r", the foot that will land.
          v_des_global: desired walking velocity (2,), m/s, global frame.
          yaw: heading, rad.
        """
        x_pre = self.predict(com_xy, com_vel_xy, stance_xy, time_to_impact)
        _, _, cx, cy, vx, vy = x_pre.tolist()
        cos, sin = math.cos(yaw), math.sin(yaw)
        _, (ux, uy) = self._law_xy(
            _to_heading(cos, sin, cx, cy),
            _to_heading(cos, sin, vx, vy),
            swing_side,
            _to_heading(cos, sin, float(v_des_global[0]), float(v_des_global[1])),
        )
        u_global = np.array([cos * ux - sin * uy, sin * ux + cos * uy])
        return StepPlan(x_pre, u_global, np.array([ux, uy]), time_to_impact)
