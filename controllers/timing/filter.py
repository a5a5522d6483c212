"""Joint footstep and step-time DTCBF filter at the sampling instant (the footstep decision).

The decision is the footstep ``u`` (m, global axes, from the stance foot) and the remaining
single-support time ``r`` (s). `choose_step` solves

    min  ||u - u_nom||^2 + w_t (lam (r - r_nom))^2
    s.t. e^T (E[p_next | F_k] - rho) - r_obs >= alpha h(p_now)     (the halfspace DTCBF row)
         u within the footstep limits (heading frame),  r in [r_min, r_max],

with ``e`` the obstacle's unit normal at the current COM position ``p_now`` (or, with ``reference``,
at that point, and ``h(reference)`` in place of ``h(p_now)``: the predicted-end sample of
`controllers.timing.commit`). ``w_t`` (m^2) prices
the step time in the dimensionless ``lam (r - r_nom)`` (``1 / lam`` = 0.25 s at ``z0`` = 0.62 m):
``w_t = 0.01`` makes a change of ``1 / lam`` cost as much as moving the footstep 10 cm.

Because ``h_bar(p) = e^T (p - rho) - r_obs <= h(p)``, the row implies the DTCBF condition
``E[h(p_next) | F_k] >= alpha h(p_now)``. For a fixed ``r`` the row is affine in ``u``
(`controllers.timing.expectation.expected_next_state`), so each candidate ``r`` is the footstep
QP of `controllers.dtcbf` with its exact box solver: the least slack the limits force on the row
(`dtcbf.required_slack`), then the exact minimizer with the row relaxed by it. The candidates are
``n_candidates`` equally spaced durations on ``[r_min, r_max]`` and ``r_nom`` (clipped to the
range), so the answer is the exact optimum over that set, and the nominal decision comes back
unchanged when it is feasible. With ``reach`` each candidate's footstep box is also cut to the
footsteps the swing can still reach in that time (`controllers.timing.reach`); with ``lag`` each
row is imposed on where the foot is predicted to land (`controllers.timing.placement`).

Choice among candidates: those whose required slack is within ``1e-12`` m of the least (all that
need none, when some do), then the least cost among them; a cost within ``1e-12`` m^2 of another
counts as equal, and among equal ones the candidate closest to ``r_nom`` wins, then the longer one.
Candidates are visited in that order and the visit stops once ``w_t (lam (r - r_nom))^2`` alone
exceeds the best cost (no later candidate can beat it); a feasible nominal is checked first.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from controllers.dtcbf import CircleObstacle, Halfspace
from controllers.footstep_qp import (
    FootstepLimits,
    footstep_qp,
    required_slack,
    solve_footstep_exact,
)
from controllers.timing.expectation import SampleState, TimedStepModel, expected_next_state
from controllers.timing.placement import SwingLag
from controllers.timing.reach import SwingReach

_TIE = 1e-12  # m^2 (costs) and m (slacks) this close count as equal


class StepChoice(NamedTuple):
    u: np.ndarray  # (2,) footstep, global axes from the stance foot, m
    r: float  # remaining single-support time, s
    slack: float  # shortfall of the row that the limits forced, m (0: the row holds)
    active: bool  # the decision differs from (u_nom, r_nom)
    cost: float  # ||u - u_nom||^2 + w_t (lam (r - r_nom))^2, m^2
    row: Halfspace  # the DTCBF row a^T u >= b at the chosen r (a (2,), b m)
    placed: np.ndarray | None = None  # with a lag model: where the foot is predicted to land (2,)
    contact: float | None = None  # with the touchdown-time model: when it lands, s from now

    @property
    def landing(self) -> np.ndarray:
        """The footstep the step model takes: the predicted landing, else the decision's ``u``."""
        return self.u if self.placed is None else self.placed

    @property
    def lands(self) -> float:
        """The time to the touchdown the step model takes, s: the predicted one, else ``r``."""
        return self.r if self.contact is None else self.contact


def timed_rows(
    state: SampleState, r, obstacle: CircleObstacle, alpha: float, model: TimedStepModel,
    reference=None, shift: float = 0.0,
) -> Halfspace:  # fmt: skip
    """The halfspace DTCBF rows ``a_j^T u >= b_j`` for remaining times ``r`` (R,); ``reference``
    (2,) m: the point that sets the normal and the right side ``alpha h(reference)`` (default the
    COM position); ``shift`` (m) is added to the right side (a re-decision's innovation term,
    `controllers.timing.commit.TimingCommit.innovation`)."""
    if not (np.isfinite(alpha) and 0 < alpha <= 1):
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    ex = expected_next_state(state, r, model)
    p_now = np.asarray(state.com if reference is None else reference, dtype=float)
    e = obstacle.normal(p_now)
    h_now = float(obstacle.signed_distance(p_now))
    a = ex.gain[:, 0:2, :].transpose(0, 2, 1) @ e  # G_p^T e
    b = alpha * h_now + obstacle.radius - (ex.const[:, 0:2] - obstacle.rho) @ e
    if shift:
        b = b + float(shift)
    return Halfspace(a, b)


def candidate_times(r_nom: float, r_min: float, r_max: float, n_candidates: int) -> np.ndarray:
    """``n_candidates`` equally spaced times on ``[r_min, r_max]``, then ``r_nom`` clipped, s."""
    for name, v in (("r_nom", r_nom), ("r_min", r_min), ("r_max", r_max)):
        if not np.isfinite(v):
            raise ValueError(f"{name} must be finite (s), got {v}")
    if r_min < 0:
        raise ValueError(f"r_min must be >= 0 (s), got {r_min}")
    if r_min > r_max:
        raise ValueError(f"need r_min <= r_max, got r_min {r_min} > r_max {r_max}")
    if int(n_candidates) != n_candidates or n_candidates < 1:
        raise ValueError(f"n_candidates must be a positive integer, got {n_candidates}")
    grid = np.linspace(r_min, r_max, int(n_candidates)) if n_candidates > 1 else np.array([r_min])
    return np.append(grid, min(max(r_nom, r_min), r_max))


def choose_step(
    state: SampleState,
    u_nom,
    r_nom: float,
    obstacle: CircleObstacle,
    alpha: float,
    model: TimedStepModel,
    r_min: float,
    r_max: float,
    limits: FootstepLimits = FootstepLimits(),
    heading: float = 0.0,
    stance: str = "right",
    n_candidates: int = 33,
    w_t: float = 0.01,
    reference=None,
    shift: float = 0.0,
    reach: SwingReach | None = None,
    u_ref=None,
    lag: SwingLag | None = None,
) -> StepChoice:
    """The footstep and remaining single-support time (see the module doc).

    Args:
      state: the sampling instant's state (`SampleState`).
      u_nom: nominal footstep (2,), global axes from the stance foot, m.
      r_nom: nominal remaining single-support time, s.
      obstacle, alpha: the disk and the DTCBF rate in (0, 1].
      model: pushes, placement error, next sample (`TimedStepModel`).
      r_min, r_max: range of the remaining time, s.
      limits, heading, stance: footstep limits in the heading frame (`controllers.dtcbf`).
      n_candidates: equally spaced candidate times (``r_nom`` is added).
      w_t: weight of the step time, m^2 per unit ``(lam (r - r_nom))^2``.
      reference: the point (2,) m that sets the row's normal and ``alpha h(reference)``
        (`timed_rows`; default the COM position).
      shift: added to the row's right side, m (`timed_rows`).
      reach: with ``u_ref`` (2,), the footstep in force (global axes from the stance foot, m):
        each candidate ``r``'s footstep stays within `SwingReach.limits` around it (the swing's
        reach; default none: the footstep limits only).
      lag: the swing's tracking state (`controllers.timing.placement.SwingLag`): each row is
        imposed on the footstep the foot is predicted to land on (default none: the commanded).

    Returns:
      `StepChoice`.
    """
    u_nom = np.asarray(u_nom, dtype=float)
    if u_nom.shape != (2,) or not np.all(np.isfinite(u_nom)):
        raise ValueError(f"u_nom must be a finite (x, y) footstep, got {u_nom}")
    if not (np.isfinite(w_t) and w_t >= 0):
        raise ValueError(f"w_t must be finite and >= 0 (m^2), got {w_t}")
    if not np.isfinite(heading):
        raise ValueError(f"heading must be finite (rad), got {heading}")
    if (reach is None) != (u_ref is None):
        raise ValueError("reach and u_ref go together")
    r = candidate_times(r_nom, r_min, r_max, n_candidates)
    rows = timed_rows(state, r, obstacle, alpha, model, reference, shift)
    if lag is not None:
        rows = lag.rows(rows, r)
    if reach is None:
        boxes = [limits] * len(r)
    else:
        boxes = [reach.limits(limits, u_ref, heading, stance, rj) for rj in r.tolist()]
    nominal = Halfspace(rows.a[-1], rows.b[-1])
    if r[-1] == r_nom and required_slack(nominal, heading, stance, boxes[-1]) == 0.0:
        u = solve_footstep_exact(footstep_qp(nominal, u_nom, heading, stance, boxes[-1]))
        if np.array_equal(u, u_nom):  # cost 0 at r_nom itself: no candidate can beat it
            placed = None if lag is None else lag.placed(u, r[-1])
            return StepChoice(u, float(r_nom), 0.0, False, 0.0, nominal, placed)
    halfspaces = [Halfspace(rows.a[j], rows.b[j]) for j in range(len(r))]
    slack = np.array(
        [required_slack(hs, heading, stance, box) for hs, box in zip(halfspaces, boxes)]
    )
    admissible = np.flatnonzero(slack <= slack.min() + _TIE)
    order = admissible[np.lexsort((-r[admissible], np.abs(r[admissible] - r_nom)))]
    lam = model.hlip.lam
    best = None
    for j in order:
        bound = w_t * (lam * (r[j] - r_nom)) ** 2  # the cost's time part: no footstep does better
        if best is not None and bound > best[2] + _TIE:
            break  # later candidates are farther from r_nom
        u = solve_footstep_exact(footstep_qp(halfspaces[j], u_nom, heading, stance, boxes[j]))
        d = u - u_nom
        cost = float(d @ d) + float(bound)
        if best is None or cost < best[2] - _TIE:
            best = (j, u, cost)
    j, u, cost = best
    changed = bool(np.max(np.abs(u - u_nom)) > 1e-9 or abs(r[j] - r_nom) > 1e-12)
    placed = None if lag is None else lag.placed(u, r[j])
    return StepChoice(u, float(r[j]), float(slack[j]), changed, cost, halfspaces[j], placed)
