"""The walking controller's commit to a timed step (docs/timing-aware.md, "The sampling instant").

Two sampling instants (``phase``):

* ``phase = 0`` (push-ended): the first control tick of the single-support phase at which no push
  is pending or acting: this step's push has been observed to start and to end, or no push is
  expected (``dmax = 0``); the next sample is at the next push's end plus half a control tick;
* ``phase > 0`` (fixed phase): the first tick at or after ``phase`` s into single support; this
  step's push may then be pending (part of the noise), in progress (measured: its acceleration and
  remaining time are known, `SampleState.push_accel`) or over; the next sample is ``phase`` s into
  the next single support;
* ``predicted`` (with ``phase = 0``): the push-ended instant, but the sampled quantity is
  ``y_k = h(p_hat_k)``, ``p_hat_k`` the COM position the LIP predicts at the nominal end of this
  single support (``T_SSP - elapsed`` s about the stance foot, no further push) from the measured
  state; the next sample is then, in the model, the COM position ``T_SSP`` s after the next
  single-support start with the whole next push in it (`NextSample(T_SSP)`), on which the footstep
  acts with gain ``1 - cosh(lam T_SSP)``. After the commit the decision is re-made every
  re-plan tick (`redecide`) against the commit's row (docs/timing-aware.md, "The predicted-end
  sample");
* ``cap`` (with ``predicted``): the commit at ``min(push end, cap)`` s into single support; at the
  cap this step's push may be pending or in progress (the rest of it is in the next sample, the
  next push's part after the next commit is not: `NextSample.push_cut`), and such a commit is final
  (no re-decision) (docs/timing-aware.md, "The capped commit");
* ``through`` (with ``predicted``): the decision is re-made every re-plan tick until the footstep
  freezes, also after a commit whose push was still pending, each time from the measured state and
  push status, against the commit's row shifted by the pending push's innovation (`innovation`);
  by the tower property the commit's condition then holds for the policy (docs/timing-aware.md,
  "Re-deciding through the step");
* ``moving`` (with ``through``): each re-decision's row is set at its own tick's predicted end
  ``p_hat_t`` (normal and ``alpha h(p_hat_t)``), made only when no push acts; in the HLIP model
  ``p_hat_t`` is a martingale and ``h`` convex, so the commit's condition holds by Jensen;
* ``preview`` (with ``predicted``): before the commit the swing steers to the decision a commit
  at that tick would make (no certificate cost: in the HLIP model the swing does not move the COM).

The push observer is an external-force observer (an assumption: a real robot would estimate the
force); in simulation it reads what the plant applies, ``MjData.xfrc_applied`` on the torso, and
the end time of the acting push that the plant has scheduled (`Plant.acting_push`,
the start that has been observed plus the push's known duration), never the future schedule. At the
commit the controller passes the measured state and the HLIP law's footstep for the nominal
remaining time to `TimingCommit`, which returns `choose_step`'s decision ``(u, r)``: the footstep
and the remaining single-support time. Except with ``predicted``, nothing is re-decided after it.

Remaining-time range: ``r >= max(t_min - elapsed, min_remaining)`` (the gait's shortest step and the
swing's shortest remaining time, as today's timing adaptation), ``r <= max(t_max - elapsed,
r_min)``; nominal ``r_nom = max(T_SSP - elapsed, r_min)`` clipped to that range.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from controllers.dtcbf import CircleObstacle
from controllers.footstep_qp import FootstepLimits
from controllers.hlip import lip_flow
from controllers.stepping import GaitConfig
from controllers.timing.alip import STATES
from controllers.timing.expectation import (
    NextSample,
    PushWindow,
    Quadrature,
    SampleState,
    TimedStepModel,
    h_hat,
    measured_sample,
)
from controllers.timing.filter import StepChoice, choose_step
from controllers.timing.reach import SwingReach
from controllers.timing.step_map import carried_state, push_image

CONTROL_PERIOD = 0.01  # s, the plant's control tick (testbed.sim.plant.PlantConfig)
LAG_MODES = ("off", "predict", "touchdown", "filter")  # TimingCommit.lag
CAP_NODES = 18  # push-start nodes of the capped model (h_hat's quadrature error ~1e-7 m, not 6e-6)


class CommitEvent(NamedTuple):
    """What the controller knew and decided at one sampling instant."""

    step: int  # single-support step index (the impact that ends it is events[step])
    time: float  # s, simulation time of the commit
    sample: SampleState  # F_k
    u_nom: np.ndarray  # (2,) the HLIP law's footstep for r_nom, global axes from the stance foot, m
    r_nom: float  # nominal remaining single-support time, s
    choice: StepChoice  # the decision (u, r) and its DTCBF row
    point: np.ndarray  # (2,) where h is sampled: the COM position, or its predicted-end p_hat, m


@dataclasses.dataclass(frozen=True, eq=False)
class TimingCommit:
    """The timing-aware decision at the sampling instant (the controller's ``timing_commit``).

    Attributes:
      obstacle, alpha: the disk and the DTCBF rate in (0, 1].
      gait: the gait (HLIP, footstep limits, ``t_min``, ``min_remaining``).
      dmax: push size of the scenario, m/s (0: no push is expected; commit at the step's start).
      t_max: longest single-support time the decision may choose, s.
      w_t: weight of the step time, m^2 per unit ``(lam (r - r_nom))^2`` (`choose_step`).
      n_candidates: equally spaced candidate times (`choose_step`).
      phase: 0 for the push-ended sample, else the fixed sampling time into single support, s.
      predicted: sample ``h`` at the LIP's predicted nominal end of single support and re-decide
        after the commit (needs ``phase = 0``).
      cap: with ``predicted``, the latest commit, s into single support (0: none; else in
        ``(0, T_SSP - push duration]``).
      swing_rescue: with ``predicted``, the swing clock runs before the commit on the nominal
        remaining time ``r_nom`` (today's rescue timing) instead of ``t_max``.
      through: with ``predicted``, re-decide until the footstep freezes (`redecide_through`).
      moving: with ``through``, each re-decision's row at the predicted end from its own tick
        (normal and ``alpha h(p_hat_t)``), made only at ticks with no push acting.
      from_model: with ``through``, each re-decision is made from the model's state
        (`model_state`: the commit's sample carried by the LIP under the pushes observed) instead
        of the measured one, so that the policy depends on the commit's information and the
        pushes only.
      compensate: with ``through``, each re-decision is made against the commit's row without the
        innovation shift (``alpha y_k`` itself), so that the footstep compensates a push seen after
        the commit instead of letting its image through; the last decision then meets
        ``E[h(p_next) | F_t] >= alpha y_k - slack`` at its own tick (docs/timing-aware.md, "The
        filtration at the last decision").
      preview: with ``predicted``, steer the swing before the commit to the decision a commit then
        would make.
      reach: the swing's reach (`controllers.timing.reach.SwingReach`): each decision made with
        the footstep in force ``u_ref`` (the commit and every re-decision) keeps its footstep
        within the box the swing can still reach by the decision's touchdown (default none).
      lag: the placement model of the moved swing path (`controllers.timing.placement`; the
        walking controller measures the swing's tracking state at each decision): "off"
        (default), "predict" (each decision is the filter's on the commanded footstep and
        ``h_hat`` takes where the foot is predicted to land), "touchdown" (also when it lands,
        `controllers.timing.touchdown`) or "filter" (each decision's row is imposed on that
        landing, and ``h_hat`` takes it).
      state: the velocity of the state the walking controller measures for every decision and
        sample: "com" (the COM's, default) or one of `controllers.timing.alip.STATES`' others.
    """

    obstacle: CircleObstacle
    alpha: float
    gait: GaitConfig
    dmax: float
    t_max: float = 0.45
    w_t: float = 0.01
    n_candidates: int = 33
    phase: float = 0.0
    predicted: bool = False
    cap: float = 0.0
    swing_rescue: bool = False
    through: bool = False
    preview: bool = False
    moving: bool = False
    from_model: bool = False
    compensate: bool = False
    reach: SwingReach | None = None
    lag: str = "off"
    state: str = "com"

    def __post_init__(self):
        for name in ("swing_rescue", "through", "preview"):
            if getattr(self, name) and not self.predicted:
                raise ValueError(f"{name} goes with predicted sampling")
        if self.lag not in LAG_MODES:
            raise ValueError(f"lag must be one of {', '.join(LAG_MODES)}, got {self.lag!r}")
        if self.state not in STATES:
            raise ValueError(f"state must be one of {', '.join(STATES)}, got {self.state!r}")
        if self.moving and not self.through:
            raise ValueError("moving goes with through")
        if self.from_model and (not self.through or self.moving):
            raise ValueError("from_model goes with through (not moving)")
        if self.compensate and (not self.through or self.moving or self.from_model):
            raise ValueError("compensate goes with through (not moving, not from_model)")
        if self.predicted and self.phase != 0:
            raise ValueError(f"predicted sampling is push-ended (phase 0), got phase {self.phase}")
        last = self.gait.hlip.t_ssp - PushWindow(0.0).duration
        capped = self.predicted and np.isfinite(self.cap) and 0 < self.cap <= last
        if self.cap != 0 and not capped:
            raise ValueError(
                f"cap goes with predicted and must be in (0, {last:g}] s (the latest push start), "
                f"got {self.cap}"
            )
        if not (np.isfinite(self.phase) and 0.0 <= self.phase <= last):
            raise ValueError(
                f"phase must be in [0, {last:g}] s (the latest push start), got {self.phase}"
            )

    @property
    def model(self) -> TimedStepModel:
        """The step model: the scenario's pushes, no placement error, the next sample at ``phase``
        or (push-ended) at the next push's end plus half a control tick (the observer sees the end
        at the first tick after it); ``predicted``: ``T_SSP`` after the next single-support
        start (with ``cap``: the next push's part after ``cap`` s into it left out)."""
        h = self.gait.hlip
        if self.predicted:
            if not self.cap:
                return TimedStepModel(h, PushWindow(self.dmax, t_ssp=h.t_ssp), NextSample(h.t_ssp))
            sample = NextSample(h.t_ssp, push_cut=self.cap)  # kinked in the start: more nodes
            window = PushWindow(self.dmax, t_ssp=h.t_ssp)
            return TimedStepModel(h, window, sample, quadrature=Quadrature(n_start=CAP_NODES))
        if self.phase > 0:
            return TimedStepModel(h, PushWindow(self.dmax, t_ssp=h.t_ssp), NextSample(self.phase))
        return TimedStepModel(
            h,
            PushWindow(self.dmax, t_ssp=h.t_ssp),
            NextSample(0.5 * CONTROL_PERIOD, after_push=self.dmax > 0),
        )

    @property
    def clock_duration(self) -> float:
        """The swing clock's duration before the commit, s: ``T_SSP`` at a fixed phase; the longest
        step ``t_max`` for push-ended samples (the foot is still in the air at a late commit)."""
        return self.gait.hlip.t_ssp if self.phase > 0 else self.t_max

    def point(self, sample: SampleState) -> np.ndarray:
        """Where ``h`` is sampled (2,), m: the COM position, or with ``predicted`` the LIP's COM
        position ``T_SSP - elapsed`` s later about the stance foot (backwards if negative)."""
        if not self.predicted:
            return sample.com
        flow = lip_flow(self.gait.hlip.lam, self.gait.hlip.t_ssp - sample.elapsed)
        c = sample.com - sample.stance
        return sample.stance + flow[0, 0] * c + flow[0, 1] * sample.com_vel

    def ready(self, elapsed: float, push_seen: bool, acting: bool) -> bool:
        """Whether the tick ``elapsed`` s into single support is the sampling instant."""
        if self.phase > 0:
            return elapsed >= self.phase - 1e-9
        if self.cap and elapsed >= self.cap - 1e-9:
            return True
        return not acting and (push_seen or not self.expects_push)

    @property
    def expects_push(self) -> bool:
        return self.dmax > 0

    @property
    def limits(self) -> FootstepLimits:
        g = self.gait
        return FootstepLimits(-g.step_max, g.step_max, g.width_min, g.width_max)

    def r_range(self, elapsed: float) -> tuple[float, float, float]:
        """``(r_min, r_nom, r_max)`` in s for a commit ``elapsed`` s into single support."""
        g = self.gait
        r_min = max(g.t_min - elapsed, g.min_remaining)
        r_max = max(self.t_max - elapsed, r_min)
        return r_min, min(max(g.hlip.t_ssp - elapsed, r_min), r_max), r_max

    def __call__(
        self, sample: SampleState, u_nom, yaw: float, swing_side: str, r_nom: float | None = None,
        reference=None, bounds=None, shift: float = 0.0, u_ref=None, swing_lag=None,
    ) -> StepChoice:  # fmt: skip
        """`choose_step` for the measured sample and the nominal decision ``(u_nom, r_nom)``
        (``r_nom`` None: `r_range`'s; else clipped to the range); ``reference``, ``shift``:
        `choose_step`'s; ``bounds``: ``(r_min, r_max)`` in place of `r_range`'s, s; ``u_ref``:
        the footstep in force (2,), m, around which `reach` applies (None: no reach limit);
        ``swing_lag``: the swing's tracking state (`SwingLag`; None: the row on the commanded
        footstep)."""
        r_min, r_default, r_max = self.r_range(sample.elapsed)
        if bounds is not None:
            r_min, r_max = bounds
        r_nom = r_default if r_nom is None else min(max(r_nom, r_min), r_max)
        choice = choose_step(
            sample,
            u_nom,
            r_nom,
            self.obstacle,
            self.alpha,
            self.model,
            r_min,
            r_max,
            self.limits,
            heading=yaw,
            stance="right" if swing_side == "l" else "left",
            n_candidates=self.n_candidates,
            w_t=self.w_t,
            reference=reference,
            shift=shift,
            reach=self.reach if u_ref is not None else None,
            u_ref=u_ref if self.reach is not None else None,
            lag=swing_lag if self.lag == "filter" else None,
        )
        if swing_lag is not None and self.lag in ("predict", "touchdown"):  # touchdown: its time
            tau = swing_lag.descent.contact(choice.r) if self.lag == "touchdown" else None
            choice = choice._replace(placed=swing_lag.placed(choice.u, choice.r, tau), contact=tau)
        return choice

    def commit(
        self, step: int, time: float, com, com_vel, stance_xy, elapsed: float, u_nom, r_nom, yaw,
        swing, push=None, u_ref=None, swing_lag=None,
    ) -> CommitEvent:  # fmt: skip
        """The decision at the sampling instant ``elapsed`` s into single support of ``step``, from
        the measured COM position and velocity (3,) or (2,), the stance foot (2,) and the HLIP
        law's footstep ``u_nom`` (global, m) for the nominal remaining time ``r_nom`` (s). ``push``:
        None (this step's push is
        over, or none is expected), "pending", or ``(accel (2,) m/s^2, remaining s)`` in
        progress; ``u_ref``: the footstep the swing is heading for (`reach`); ``swing_lag``: the
        swing's tracking state (`lag`)."""
        sample = measured_sample(com, com_vel, stance_xy, elapsed, push)
        point = self.point(sample)
        reference = point if self.predicted else None
        choice = self(sample, u_nom, yaw, swing, r_nom, reference, u_ref=u_ref, swing_lag=swing_lag)
        return CommitEvent(step, time, sample, u_nom, r_nom, choice, point)

    def redecide(
        self, event: CommitEvent, com, com_vel, stance_xy, elapsed: float, u_nom, r_nom, yaw, swing,
        u_ref=None, swing_lag=None,
    ) -> StepChoice:  # fmt: skip
        """The decision re-made after ``event`` (``predicted``) from the measured state ``elapsed``
        s into the same single support (this step's push is over), for the nominal ``(u_nom,
        r_nom)``, against the commit's row (its normal and ``alpha y_k`` at ``event.point``) and
        over the commit's touchdown times (its range and candidate grid, shifted by the time since
        the commit), so that the commit's own decision stays available (`can_redecide`)."""
        if not self.can_redecide(event, elapsed):
            raise ValueError(f"too late to re-decide at {elapsed} s: the commit's range has begun")
        shift = elapsed - event.sample.elapsed
        r_min, _, r_max = self.r_range(event.sample.elapsed)
        sample = SampleState(
            np.array(com[:2], dtype=float),
            np.array(com_vel[:2], dtype=float),
            np.array(stance_xy[:2], dtype=float),
            float(elapsed),
            False,
        )
        bounds = (r_min - shift, r_max - shift)
        return self(
            sample, u_nom, yaw, swing, r_nom, event.point, bounds, u_ref=u_ref, swing_lag=swing_lag
        )

    def can_redecide(self, event: CommitEvent, elapsed: float) -> bool:
        """Whether ``elapsed`` s into single support is still before the commit's earliest
        touchdown (the start of its range)."""
        return elapsed - event.sample.elapsed <= self.r_range(event.sample.elapsed)[0]

    def innovation(self, event: CommitEvent, start: float, accel) -> float:
        """``m = E[Z | F_t] - E[Z | F_k]`` (m) once the push that was pending at ``event`` has
        started at ``start`` (s, simulation time) with acceleration ``accel`` (2,) m/s^2: ``Z`` is
        ``h_bar`` (the commit's row: normal at ``event.point``) of the next sample under the
        commit's decision. The push's ``dv`` has mean zero, so ``E[Z | F_k]`` holds none of it and
        ``m`` is its image, known in full once it has started (its force and its end are
        measured)."""
        h = self.gait.hlip
        t0 = start - event.time
        if t0 < -1e-9:
            raise ValueError(f"the push started at {start} s, before the commit at {event.time} s")
        t0 = max(t0, 0.0)
        g = push_image(
            h.lam, h.t_dsp, event.choice.r, self.model.next_sample.offset, t0,
            t0 + self.model.push.duration,
        )  # fmt: skip
        e = self.obstacle.normal(np.asarray(event.point, dtype=float))
        return float(e @ (g[0] * np.asarray(accel, dtype=float)))

    def model_state(self, event: CommitEvent, time: float, seen=None):
        """The model's COM position and velocity (2,) at ``time`` (s, simulation time, within
        ``event``'s single support): the commit's sample carried by the LIP about its stance foot
        under the push acting at the commit (its measured acceleration and remaining time) and
        the push pending at the commit once seen, ``seen = (start s, accel (2,) m/s^2)``."""
        sample, tau = event.sample, time - event.time
        if tau < -1e-9:
            raise ValueError(f"time {time} s is before the commit at {event.time} s")
        windows = []
        if sample.push_accel is not None:
            windows.append((sample.push_accel, 0.0, sample.push_remaining))
        if seen is not None:
            t0 = max(seen[0] - event.time, 0.0)
            windows.append((seen[1], t0, t0 + self.model.push.duration))
        return carried_state(sample, max(tau, 0.0), self.gait.hlip.lam, windows)

    def redecide_through(
        self, event: CommitEvent, com, com_vel, stance_xy, elapsed: float, u_nom, r_nom, yaw,
        swing, push=None, shift: float = 0.0, current: float | None = None, u_ref=None,
        swing_lag=None,
    ) -> StepChoice:  # fmt: skip
        """The decision re-made (``through``) ``elapsed`` s into the single support of ``event``'s
        step from the measured state and push status ``push`` (as `commit`), for the nominal
        ``(u_nom, r_nom)``, against the commit's row: its normal and ``alpha y_k`` at
        ``event.point`` plus ``shift`` (`innovation`, 0 unless the commit's push was pending and
        has started; ignored with ``compensate``). The range is this tick's (`r_range`: a
        changed touchdown leaves the swing ``min_remaining``), widened down to ``current``, the
        remaining time of the decision in force (s), which stays available; ``u_ref``: its
        footstep (`reach`); ``swing_lag``: the swing's tracking state (`lag`)."""
        if not self.through:
            raise ValueError("redecide_through needs through=True")
        sample = measured_sample(com, com_vel, stance_xy, elapsed, push)
        r_min, _, r_max = self.r_range(elapsed)
        if current is not None:
            r_min = max(min(r_min, current), 0.0)
        if self.moving:  # the row at this tick's predicted end (no push may be acting)
            if sample.push_accel is not None or shift:
                raise ValueError("a moving re-decision is made with no push acting and no shift")
            point = self.point(sample)
            bounds = (r_min, r_max)
            return self(sample, u_nom, yaw, swing, r_nom, point, bounds, 0.0, u_ref, swing_lag)
        shift = 0.0 if self.compensate else shift
        bounds = (r_min, r_max)
        return self(sample, u_nom, yaw, swing, r_nom, event.point, bounds, shift, u_ref, swing_lag)

    def h_hat(self, event: CommitEvent) -> float:
        """``E[h(p_next) | F_k]`` (m) of the next sample for the committed decision (its predicted
        landing with `lag`)."""
        choice = event.choice
        return h_hat(event.sample, choice.landing, choice.lands, self.obstacle, self.model)
