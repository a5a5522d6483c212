"""One trial of the paper's obstacle scenario walked by the full-body biped, with its step-to-step
record.

Scenario (testbed.reduced.model.Scenario, the paper's Figure 1): start at the robot's initial
COM, ``v_des = (0.1, 0.1)`` m/s, a disk of radius ``r = sqrt 2 - 0.5`` m, ``K = 75`` steps at 3
steps/s. Each single-support step the HLIP planner proposes a footstep, the DTCBF filter
(controllers.dtcbf, with ``alpha``) corrects it within the gait's footstep limits, and one push
(testbed.sim.pushes, ``dv`` uniform in the disk of radius ``dmax`` m/s) disturbs the step.

Indexing (the paper's): ``x_0`` is the robot's initial state (the ``stand`` keyframe, COM ``p0``, at
rest); ``x_k`` for ``k >= 1`` is the measured pre-impact state ``[p, c, v]`` of impact ``k - 1``
(``events[k-1]``). The footstep ``u_k`` (k >= 1) is the one placed at that impact (chosen by the
filter from the planner's prediction of ``x_k``); the push ``d_k = pushes[k]`` acts during the step
from ``x_k`` to ``x_{k+1}`` (``d_0`` during the start-up's first single-support step).

Design decisions:

* ``h0``: the obstacle is shifted by the robot's initial COM offset, ``rho' = rho + p0``, so the
  geometry relative to the start and ``h(x_0) = ||rho|| - r = 0.88856`` m are exactly the paper's
  (the scene, the filter and the safety check all use the shifted disk). Positions in the record are
  global (shifted).
* ``h_hat_{k+1}``: the HLIP model's conditional mean of ``h(x_{k+1})`` from the measured ``x_k`` and
  the placed footstep ``u_k``: ``E h(A x_k + B u_k + D d)`` over the push distribution's exact HLIP
  image ``d_p = g(t0) dv`` (testbed.sim.pushes), by a fixed product quadrature (Gauss-Legendre in
  ``t0`` and in the radius, equally spaced angles; error < 1e-9 m here because h is smooth at these
  distances). The first step (``x_0 -> x_1``) is not an HLIP step (it contains the start-up double
  support): its prediction is ``h`` of the undisturbed walk's first pre-impact state (computed once
  per process) plus the same push-image curvature term, i.e. the full-body simulation itself is the
  model for that one step.
* The filter's own condition is on the planner's predicted pre-impact state and the commanded
  footstep; ``filter_gap_k = h_hat_{k+1} - alpha h_k`` records how far that guarantee carries over
  to the measured state and the placed footstep (negative: the condition the bound assumes fails by
  that much).
* Outcome: "unsafe" (``h(x_k) < 0`` at some ``k <= K`` before any fall), else "fall" / "diverged"
  (the walk ended early), else "safe".
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections.abc import Callable

import numpy as np

from controllers import hlip
from testbed.sim.pushes import hlip_image, sample_push
from testbed.study.commit_audit import audit_commits, snapshot_commits
from testbed.study.footstep_filter import ControllerFilter
from testbed.study.prediction import expected_h
from testbed.study.scenario import SCENARIO, initial_com, obstacle_for, physics_model
from testbed.study.timed_record import timed_fields
from testbed.study.timing_commit import timing_commit
from testbed.study.trial_audit import (
    AUDIT_PUSHES,
    AUDIT_STATES,
    audit_snapshots,
    draw_states,
    snapshot_states,
)

PATH_EVERY = 0.05  # s, sampling of the recorded COM path


@dataclasses.dataclass(frozen=True)
class TrialConfig:
    """What one trial walks (all trials of a run share it)."""

    dmax: float = 0.1  # push size: radius of the COM velocity change, m/s
    alpha: float = 0.999  # DTCBF rate in (0, 1]
    steps: int = SCENARIO.steps  # horizon K, steps
    model: str = "nominal"  # leg-mass variant (models.MODEL_VARIANTS)
    hold_cop: bool = (
        True  # centre of pressure held at the sole centre; False: released (ankle strategy)
    )
    audit_states: int = (
        AUDIT_STATES  # states per trial re-simulated under fresh pushes (assumption audit)
    )
    audit_pushes: int = AUDIT_PUSHES  # fresh pushes per audited state
    robust_timing: bool = (
        False  # DTCBF row for every duration timing adaptation may give the next step
    )
    safe_timing: bool = (
        False  # timing adaptation prefers durations that keep h(x_k+1) >= alpha h(x_k)
    )
    timing_aware: bool = False  # footstep and step time decided at the sampling instant (issue 17)
    timing_phase: float = 0.0  # timing_aware's sample: 0 when the push has ended, else fixed, s
    timing_predicted: bool = (
        False  # timing_aware: h at the predicted end of single support, re-decided
    )
    timing_cap: float = 0.0  # timing_predicted: the latest commit, s into single support (0: none)
    timing_swing: str = "tmax"  # timing_predicted: the swing clock before the commit (or "rescue")
    timing_redecide: str = "commit"  # timing_predicted: re-decisions until ("through": to freeze)
    timing_preview: bool = False  # timing_predicted: the swing steered by a preview decision
    timing_weight: float = 0.01  # timing_aware: the filter's price of the step time (w_t), m^2
    timing_filtration: str = "commit"  # timing_aware: F_k at the commit, "final" or "touchdown"
    swing_replan: bool = False  # the swing's horizontal path re-planned at a new target
    swing_reach: float = 0.0  # timing_aware + swing_replan: a decision's added swing accel, m/s^2
    timing_lag: str = "off"  # timing_aware, moved swing: the placement model, "predict" or "filter"
    timing_state: str = "com"  # timing_aware: the decisions' velocity (controllers.timing.alip)

    @classmethod
    def from_stored(cls, config: dict) -> TrialConfig:
        """The config a run folder stored (``trials.run.json``'s ``config.trial``); keys that are
        not fields (none today) are left out."""
        fields = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in config.items() if k in fields})

    def to_dict(self) -> dict:
        """The fields as a dict; the later options only when not at their defaults, so runs stored
        before they existed resume."""
        out, fields = dataclasses.asdict(self), dataclasses.fields(self)
        first = next(i for i, f in enumerate(fields) if f.name == "robust_timing")
        for f in fields[first:]:  # the options added since the first stored runs
            if out[f.name] == f.default:
                del out[f.name]
        return out


# --------------------------------------------------------------------------------------------------
# The trial's walker and its seeds.


def walk_spec(config: TrialConfig):
    # after configure_gl: the walk imports mujoco; CLIs import this module before MUJOCO_GL is set
    from testbed.sim.walk import WalkSpec  # noqa: PLC0415

    t_ssp = SCENARIO.hlip.t_ssp
    # Long enough for K impacts with late touchdowns; the walk stops at K impacts.
    seconds = 1.0 + 1.6 * t_ssp * (config.steps + 1)
    spec = WalkSpec(v_des=SCENARIO.v_des, seconds=seconds, dmax=config.dmax, max_steps=config.steps)
    gait = dataclasses.replace(spec.walk.gait, hlip=SCENARIO.hlip)  # the scenario's HLIP constants
    walk = dataclasses.replace(
        spec.walk, gait=gait, hold_cop=config.hold_cop, swing_replan=config.swing_replan
    )
    return dataclasses.replace(spec, walk=walk)


def make_walker(
    config: TrialConfig,
    seed_seq: np.random.SeedSequence,
    on_tick: Callable | None = None,
    model=None,
):
    """The trial's walker: robot model (default `physics_model`), DTCBF filter, the trial's push
    stream."""
    # after configure_gl: the walk imports mujoco; CLIs import this module before MUJOCO_GL is set
    from testbed.sim.walk import Walker  # noqa: PLC0415

    spec = walk_spec(config)
    filt = ControllerFilter(
        obstacle_for(config.model), config.alpha, spec.walk.gait, config.robust_timing
    )
    model = physics_model(config.model) if model is None else model
    if config.timing_aware:
        commit = timing_commit(config, spec, obstacle_for(config.model))
        rng = np.random.default_rng(child_seed(seed_seq, 0))
        return Walker(model, spec, rng, on_tick=on_tick, timing_commit=commit)
    return Walker(
        model,
        spec,
        np.random.default_rng(child_seed(seed_seq, 0)),
        footstep_filter=filt,
        on_tick=on_tick,
        timing_guard=filt.timing_guard if config.safe_timing else None,
    )


def child_seed(seed_seq: np.random.SeedSequence, j: int) -> np.random.SeedSequence:
    """Child j of a trial's seed (0: the pushes, 1: the audit), without mutating ``seed_seq``."""
    return np.random.SeedSequence(
        seed_seq.entropy, spawn_key=tuple(seed_seq.spawn_key) + (j,), pool_size=seed_seq.pool_size
    )


# --------------------------------------------------------------------------------------------------
# The model of step 0 (the start-up is not an HLIP step; testbed.study.prediction has the others).


@functools.cache
def nominal_first_position(
    model_name: str,
    alpha: float,
    hold_cop: bool = True,
    robust_timing: bool = False,
    safe_timing: bool = False,
    swing_replan: bool = False,
) -> tuple[float, float]:
    """COM position (x, y) at the first impact of the undisturbed walk (the model of step 0)."""
    config = TrialConfig(
        dmax=0.0,
        alpha=alpha,
        steps=1,
        model=model_name,
        audit_states=0,
        hold_cop=hold_cop,
        robust_timing=robust_timing,
        safe_timing=safe_timing,
        swing_replan=swing_replan,
    )
    walker = make_walker(config, np.random.SeedSequence(0))
    walker.run_until(1)
    ev = walker.controller.events
    if not ev:
        raise RuntimeError("the undisturbed walk did not reach its first impact")
    return float(ev[0].x_pre[0]), float(ev[0].x_pre[1])


# --------------------------------------------------------------------------------------------------
# One trial.


def run_trial(
    config: TrialConfig,
    index: int,
    seed_seq: np.random.SeedSequence,
    on_tick=None,
    audit: bool = True,
    model=None,
) -> dict:
    """Walk one trial and return its JSON-able record (see the module doc for the indexing).

    Args:
      config: the run's settings.
      index: trial number (unused except for the record; the randomness is all in ``seed_seq``).
      seed_seq: the trial's seed (the runner's child ``index``).
      on_tick: optional per-tick callback (video); must not change the state.
      audit: re-simulate ``config.audit_states`` saved states under fresh pushes.
      model: compiled model to walk in (default `physics_model`; the video passes `scene_model`).

    Returns:
      dict with the outcome, per-step arrays, the pushes (all K, also those after a fall, drawn from
      the same stream: the reduced-order model gets the very same pushes), the COM path and the
      audit samples.
    """
    started = time.perf_counter()
    K = config.steps
    walker = make_walker(config, seed_seq, on_tick, model)
    gait = walker.spec.walk.gait
    lam, t_ssp = gait.hlip.lam, gait.hlip.t_ssp
    obstacle = obstacle_for(config.model)
    audit_rng = np.random.default_rng(child_seed(seed_seq, 1))
    audit_ks = set()
    if audit and config.dmax > 0:
        audit_ks = draw_states(audit_rng, config.audit_states, K)
    snapshots = (
        snapshot_commits(walker, audit_ks, config.timing_filtration)
        if config.timing_aware
        else snapshot_states(walker, audit_ks)
    )
    walker.run_until()
    result = walker.result()
    ev = result.events
    n = len(ev)  # impacts reached: x_1..x_n measured

    # Pushes: the first len(result.pushes) acted; draw the rest of the K from the same stream.
    pushes = list(result.pushes)
    applied = len(pushes)
    if config.dmax > 0:
        while len(pushes) < K:
            pushes.append(sample_push(walker.rng, walker.push_config))
    images = (
        np.array([hlip_image(p, lam, t_ssp) for p in pushes[:K]]).reshape(-1, 4)
        if config.dmax > 0
        else np.zeros((K, 4))
    )

    p0 = np.array(initial_com(config.model))
    stance0 = walker.controller.feet_start[walker.controller.first_stance][:2]
    x = np.zeros((n + 1, 6))
    x[0] = np.concatenate([p0, p0 - stance0, np.zeros(2)])
    for j, e in enumerate(ev):
        x[j + 1] = e.x_pre
    h = obstacle.signed_distance(x[:, hlip.P])

    a_mat, b_mat, _ = hlip.planar_matrices(gait.hlip)
    u = np.full((n, 2), np.nan)  # u_k, k = 0..n-1 (u_0: start-up, none)
    u_nom, u_cmd = np.full((n, 2), np.nan), np.full((n, 2), np.nan)
    active, slack = np.zeros(n, dtype=bool), np.zeros(n)
    x_pred = np.full((n, 6), np.nan)  # model mean of x_{k+1}
    for k in range(1, n):
        e = ev[k - 1]
        u[k] = e.landed_xy - e.stance_xy
        u_nom[k], u_cmd[k] = e.u_nom, e.u_cmd
        active[k], slack[k] = e.filter_active, e.filter_slack
        x_pred[k] = a_mat @ x[k] + b_mat @ u[k]
    h_hat = np.full(n, np.nan)  # h_hat_{k+1}
    if n >= 1:
        p_first = np.array(
            nominal_first_position(
                config.model,
                config.alpha,
                config.hold_cop,
                config.robust_timing,
                config.safe_timing,
                config.swing_replan,
            )
        )
        x_pred[0, hlip.P] = p_first
        h_hat[0] = expected_h(p_first, obstacle, config.dmax, gait.hlip)
    if n >= 2:
        h_hat[1:] = expected_h(x_pred[1:, hlip.P], obstacle, config.dmax, gait.hlip)
    residual = h[1:] - h_hat
    filter_gap = h_hat - config.alpha * h[:n]

    unsafe_at = np.flatnonzero(h < 0)
    first_unsafe = int(unsafe_at[0]) if unsafe_at.size else None
    if result.outcome != "ok":
        ended = result.outcome
    elif n < K:
        ended = "short"  # the time limit ran out before K impacts (should not happen)
    else:
        ended = "safe"
    outcome = "unsafe" if first_unsafe is not None else ended

    every = max(1, int(round(PATH_EVERY / walker.plant.dt)))  # com_path: one sample per tick
    record = {
        "outcome": outcome,
        "walk_outcome": result.outcome,
        "first_unsafe": first_unsafe,
        "steps_completed": n,
        "h0": float(h[0]),
        "p0": p0,
        "obstacle": list(obstacle.center),
        "x": x,
        "h": h,
        "u": u,
        "u_nom": u_nom,
        "u_cmd": u_cmd,
        "filter_active": active,
        "filter_slack": slack,
        "x_pred": x_pred,
        "h_hat": h_hat,
        "residual": residual,
        "filter_gap": filter_gap,
        "push_dv": np.array([p.dv for p in pushes[:K]]).reshape(-1, 2),
        "push_start": np.array([p.start for p in pushes[:K]]),
        "push_image": images,
        "pushes_applied": applied,
        "footsteps": np.array([e.landed_xy for e in ev]).reshape(-1, 2),
        "stance0": stance0,
        "com_path": result.com_path[::every, :2],
        "sim_seconds": result.seconds_walked,
        "wall_seconds": result.wall_seconds,
        "qp_failures": result.qp_failures,
        # Steps the planner re-timed (footstep saturated; the HLIP's fixed T_SSP did not hold
        # there).
        "step_duration": np.array([e.step_duration for e in ev]),
        "retimed": np.array([e.retimed for e in ev], dtype=bool),
    }
    if config.timing_aware:  # the sample h replaces the pre-impact one (testbed.study.timed_record)
        record.update(timed_fields(walker, config, obstacle, h, outcome, ended))
        audited = audit_commits(  # the arm's own samples (testbed.study.commit_audit)
            walker, snapshots, config.audit_pushes, audit_rng, record["h"], record["h_hat"],
            obstacle,
        )  # fmt: skip
    else:
        # The audit may have saved x_n, the state whose step ended the walk: predict it too.
        h_hat_audit = h_hat
        if 1 <= n < K and n in snapshots:
            e = ev[n - 1]
            x_last = a_mat @ x[n] + b_mat @ (e.landed_xy - e.stance_xy)
            x_p = x_last[hlip.P]
            h_hat_audit = np.append(h_hat, expected_h(x_p, obstacle, config.dmax, gait.hlip))
        audited = audit_snapshots(
            walker, snapshots, config.audit_pushes, audit_rng, h, h_hat_audit, obstacle
        )
    record["audit_draws"] = sorted(audit_ks)  # drawn states: the certificate needs the unaudited
    record["audit"] = audited
    record["trial_seconds"] = time.perf_counter() - started  # walk and audit (the cost of a trial)
    return record


def trial_fn(config: dict, index: int, seed_seq: np.random.SeedSequence) -> dict:
    """The runner's trial function (use ``functools.partial(trial_fn, config.to_dict())``)."""
    return run_trial(TrialConfig(**config), index, seed_seq)


def warm_up(config: dict) -> None:
    """The runner's ``warmup`` for `trial_fn` (``functools.partial(warm_up, config.to_dict())``).

    Walks one audited step of the same robot: imports the controllers, loads the numba kernels from
    their cache and builds this process's cached scenario pieces (about 1 s, which a worker's first
    trial would otherwise pay). Trials do not depend on it: their randomness is all in their seeds,
    and the per-process caches hold functions of the config only.
    """
    run_trial(TrialConfig(**{**config, "steps": 1}), 0, np.random.SeedSequence(0))
