"""Swing-foot reference: a smooth path from lift-off to the planned footstep.

Horizontal motion follows the quintic ``b(s) = 10 s^3 - 15 s^4 + 6 s^5`` (zero velocity and
acceleration at both ends); the height adds a bump ``height * 64 s^3 (1 - s)^3`` that peaks at
mid-swing, so the foot lifts off and touches down with zero velocity and acceleration. ``s = t / T``
is the swing phase. With ``touchdown_speed > 0`` a term
``touchdown_speed * T * s^3 (1 - s)(4 - 3 s)`` makes the foot meet the target with that downward
speed (and zero acceleration): touchdown timing is then insensitive to millimetre errors in height,
which a zero-speed landing is not (the foot would hover above the ground).

:class:`SwingClock` runs the path in a step whose planned duration may change mid-swing (timing
adaptation) and keeps the foot descending when it is late. By default a new target moves the whole
path at once, so the reference jumps by ``(new - old) * b(s)`` and the foot, tracking it with a
critically damped PD of natural frequency ``wn``, closes only part of a late jump before it lands.
With ``replan=True`` the horizontal path is instead re-planned at each change of target or duration:
the quintic in time from the reference's current position, velocity and acceleration to the target
at rest at the planned touchdown (:func:`quintic_segment`), so the reference stays continuous to its
acceleration and the move is in its feed-forward. A segment lasts at least ``min_segment``
(``2 / wn``, the PD's own time to close an error), so a move late in the step is finished after the
planned touchdown rather than demanded as an acceleration ``~ move / r^2`` that the whole-body QP
would buy from the stance leg. A step without changes follows the same path either way (the
quintic from rest to rest is ``b``).
"""

from __future__ import annotations

import dataclasses

import numpy as np


def _quintic(s: float) -> tuple[float, float, float]:
    s2 = s * s
    return (
        s2 * s * (10.0 - 15.0 * s + 6.0 * s2),
        30.0 * s2 * (1.0 - 2.0 * s + s2),
        60.0 * s * (1.0 - 3.0 * s + 2.0 * s2),
    )


def _bump(s: float) -> tuple[float, float, float]:
    # 64 s^3 (1-s)^3 and its derivatives in s.
    a, b = s, 1.0 - s
    return (
        64.0 * a**3 * b**3,
        192.0 * a * a * b * b * (b - a),
        64.0 * (6.0 * a * b**3 - 18.0 * a * a * b * b + 6.0 * a**3 * b),
    )


def _landing(s: float) -> tuple[float, float, float]:
    # g(s) = s^3 (1 - s)(4 - 3 s): g = g' = g'' = 0 at s = 0; g(1) = 0, g'(1) = -1, g''(1) = 0.
    g = s**3 * (1.0 - s) * (4.0 - 3.0 * s)
    dg = 12.0 * s**2 - 28.0 * s**3 + 15.0 * s**4
    ddg = 24.0 * s - 84.0 * s**2 + 60.0 * s**3
    return g, dg, ddg


def swing_rows(
    start: np.ndarray,
    target: np.ndarray,
    t: float,
    duration: float,
    height: float,
    touchdown_speed: float = 0.0,
) -> np.ndarray:
    """Swing-foot position, velocity and acceleration at time ``t`` after lift-off, as one (3, 3)
    array with rows [pos (m); vel (m/s); acc (m/s^2)] (what the whole-body controller takes).

    Args:
      start: (3,) sole position at lift-off, m.
      target: (3,) planned touchdown position, m.
      t: time since lift-off, s (clipped to [0, duration]).
      duration: planned swing duration, s.
      height: apex clearance above the straight line, m.
      touchdown_speed: downward foot speed at the target, m/s.
    """
    s = min(max(t / duration, 0.0), 1.0)
    b, db, ddb = _quintic(s)
    bump, dbump, ddbump = _bump(s)
    g, dg, ddg = _landing(s)
    (sx, sy, sz), (tx, ty, tz) = (
        np.asarray(start, dtype=float).tolist(),
        np.asarray(target, dtype=float).tolist(),
    )
    dx, dy, dz = tx - sx, ty - sy, tz - sz
    drop = touchdown_speed * duration  # m per unit phase
    rate, rate2 = db / duration, ddb / duration**2
    # Scalar math on the three axes (numpy's per-call cost dominates on 3-vectors).
    out = np.array(
        [
            [sx + dx * b, sy + dy * b, sz + dz * b + (height * bump + drop * g)],
            [dx * rate, dy * rate, dz * rate + (height * dbump + drop * dg) / duration],
            [dx * rate2, dy * rate2, dz * rate2 + (height * ddbump + drop * ddg) / duration**2],
        ]
    )
    return out


def swing_heights(s, start_z: float, target_z: float, duration: float, height: float,
                  touchdown_speed: float = 0.0) -> np.ndarray:  # fmt: skip
    """The height of :func:`swing_rows`' path at the phases ``s`` (array, in [0, 1]) of a swing
    lasting ``duration`` seconds, m: its position row's last column, for many phases at once (a
    float for a float ``s``)."""
    s = min(max(s, 0.0), 1.0) if isinstance(s, float) else np.clip(np.asarray(s, float), 0.0, 1.0)
    return (
        start_z
        + (target_z - start_z) * _quintic(s)[0]
        + height * _bump(s)[0]
        + touchdown_speed * duration * _landing(s)[0]
    )


def quintic_segment(p0, v0, a0, p1, duration: float) -> np.ndarray:
    """Coefficients ``c`` (rows: power 0..5; columns: axes) of the quintic in time from position
    ``p0``, velocity ``v0`` and acceleration ``a0`` to ``p1`` at rest (zero velocity and
    acceleration) after ``duration`` seconds."""
    p0, v0, a0, p1 = (np.asarray(x, dtype=float) for x in (p0, v0, a0, p1))
    r = float(duration)
    d = p1 - p0
    return np.array(
        [
            p0,
            v0,
            0.5 * a0,
            (20.0 * d - 12.0 * v0 * r - 3.0 * a0 * r * r) / (2.0 * r**3),
            (-30.0 * d + 16.0 * v0 * r + 3.0 * a0 * r * r) / (2.0 * r**4),
            (12.0 * d - 6.0 * v0 * r - a0 * r * r) / (2.0 * r**5),
        ]
    )


def segment_rows(coef: np.ndarray, tau: float) -> np.ndarray:
    """Position, velocity and acceleration (rows) of :func:`quintic_segment`'s ``coef`` at
    ``tau`` seconds into the segment."""
    rows = []
    # Scalar math per axis (numpy's per-call cost dominates on 2-vectors).
    for c0, c1, c2, c3, c4, c5 in np.asarray(coef, dtype=float).T.tolist():
        rows.append(
            (
                c0 + tau * (c1 + tau * (c2 + tau * (c3 + tau * (c4 + tau * c5)))),
                c1 + tau * (2.0 * c2 + tau * (3.0 * c3 + tau * (4.0 * c4 + tau * 5.0 * c5))),
                2.0 * c2 + tau * (6.0 * c3 + tau * (12.0 * c4 + tau * 20.0 * c5)),
            )
        )
    return np.array(rows).T


@dataclasses.dataclass
class SwingClock:
    """Swing phase ``s`` of one step (0 at lift-off, 1 at the planned touchdown; above 1 when late).

    Piecewise linear in time: a change of the planned duration keeps ``s`` continuous (the swing
    path does not jump) and makes it reach 1 at the new touchdown time. A change after the planned
    touchdown (``s >= 1``) keeps ``s = 1`` (the path's end) until the new touchdown time, after
    which the foot descends as when late.

    Attributes:
      duration: planned single-support time, s.
      anchor: (time in step (s), phase) where the duration last changed.
      replan: re-plan the horizontal path at each change of target or duration (module note).
      min_segment: with ``replan``, the shortest re-planned segment, s (``2 / wn`` of the swing
        task: 0.08 s at the default gains).
      segment: with ``replan``, the horizontal path in force: (start time in step (s), end time
        (s), target (2,), :func:`quintic_segment` coefficients (6, 2)); None before the first tick.
    """

    duration: float
    anchor: tuple[float, float] = (0.0, 0.0)
    replan: bool = False
    min_segment: float = 0.08
    segment: tuple | None = None

    def phase(self, t_in: float) -> float:
        """Swing phase at ``t_in`` seconds into the step."""
        t_a, s_a = self.anchor
        if s_a >= 1.0:
            return s_a
        return s_a + (1.0 - s_a) * (t_in - t_a) / (self.duration - t_a)

    def set_duration(self, t_in: float, duration: float) -> None:
        """Plan the touchdown at ``duration`` seconds into the step, changed at ``t_in``."""
        if duration != self.duration:
            self.anchor = (t_in, min(self.phase(t_in), 1.0))
            self.duration = duration

    def reference(
        self,
        start: np.ndarray,
        target: np.ndarray,
        t_in: float,
        height: float,
        touchdown_speed: float,
        late_speed: float,
    ) -> np.ndarray:
        """The swing foot's reference at ``t_in`` seconds into the step: (3, 3) rows [pos; vel; acc]
        of the path of :func:`swing_rows` from ``start`` to ``target`` at this clock's phase; after
        the planned touchdown the foot keeps descending at ``late_speed`` (m/s) until contact."""
        t_a, s_a = self.anchor
        # swing time at the current phase rate (any positive time once the path has ended)
        virtual = (self.duration - t_a) / (1.0 - s_a) if s_a < 1.0 else self.duration
        ref = swing_rows(
            start, target, self.phase(t_in) * virtual, virtual, height, touchdown_speed
        )
        if self.replan:
            ref[:, :2] = self._horizontal(start, target, t_in)
        if t_in <= self.duration:
            return ref
        # late: the foot descends at late_speed (horizontally the path's end, or with replan the
        # segment still running)
        ref[0, 2] -= late_speed * (t_in - self.duration)
        ref[1, 2], ref[2, 2] = -late_speed, 0.0
        return ref

    def _horizontal(self, start, target, t_in: float) -> np.ndarray:
        """With ``replan``: the horizontal rows [pos; vel; acc] (3, 2) at ``t_in``, re-planning the
        segment from its current state when the target or the planned touchdown changed."""
        goal = np.asarray(target, dtype=float)[:2]
        if self.segment is None:
            rest = np.array([np.asarray(start, dtype=float)[:2], np.zeros(2), np.zeros(2)])
            self.segment = self._plan(rest, goal, 0.0)
        t0, duration, old, coef = self.segment
        if duration != self.duration or old[0] != goal[0] or old[1] != goal[1]:
            self.segment = self._plan(segment_rows(coef, self._tau(t_in)), goal, t_in)
        return segment_rows(self.segment[3], self._tau(t_in))

    def _plan(self, state: np.ndarray, goal: np.ndarray, t_in: float) -> tuple:
        """The segment from ``state`` (3, 2) at ``t_in`` to ``goal`` at rest at the planned
        touchdown (at least ``min_segment`` later)."""
        length = max(self.duration - t_in, self.min_segment)
        coef = quintic_segment(state[0], state[1], state[2], goal, length)
        return (t_in, self.duration, goal.copy(), coef)

    def _tau(self, t_in: float) -> float:
        """Time into the segment in force at ``t_in``, held at its end once it is over."""
        t0, duration = self.segment[0], self.segment[1]
        return min(t_in - t0, max(duration - t0, self.min_segment))
