"""What the timed step model averages over: the pending push, the next step's push before the next
sample, the placement error; its expected next state and ``h_hat = E[h(p_next) | F_k]``.

``F_k`` is what the controller knows at the sampling instant (the footstep decision): the measured
COM position and velocity, the stance foot, the time ``elapsed`` since this single-support phase
began and whether this step's push is still to come (`SampleState`). Given the decision ``(u, r)``
the next sample's COM position is (`controllers.timing.step_map`)

    p_next = const(r, s) + beta(s) (u + e) + g_pend dv_pend + g_next dv_next,

``beta(s) = 1 - cosh(lam s)``, with these random parts, independent of each other:

- the pending push (only if ``push_pending``): its start uniform on the rest of its window,
  ``[elapsed, T_SSP - duration]`` after the step's start (the scenario's push start is uniform on
  ``[0, T_SSP - duration]``, conditioned on not having started by ``elapsed``), ``dv`` uniform in
  the disk of radius ``dmax``; it may run past the impact (a shortened step) and acts wherever it
  falls;
- the placement error ``e`` (`PlacementError`: weighted nodes; default zero);
- the next step's push: start uniform on ``[0, T_SSP - duration]`` after the next single-support
  start (delayed to the end of the pending push if that is still acting, as testbed.sim.walk
  schedules it, when ``PushWindow.waits``), its own ``dv``; only what acts before the next sample
  counts;
- the next sample's time ``s`` after the next single-support start (`NextSample`): fixed, or the
  end of the next step's push plus an offset (then random, and tied to that push's start);
- with ``NextSample.push_cut`` (the capped commit, docs/timing-aware.md): only the part of the next
  push before ``push_cut`` s after the next single-support start counts (the next commit comes at
  ``min(push end, push_cut)``; what acts after it is in the sample after).

The pushes' ``dv`` have mean zero and are independent of the starts, so ``E[p_next]`` is
``E[const + beta u] + E[beta] E[e]``: affine in ``u`` for each ``r``. A push in progress at the
sampling instant is measured (an external-force observer, `controllers.timing.commit`):
``push_accel`` (m/s^2, the force over the robot's mass) acting for the known ``push_remaining`` s
after the sampling instant, a deterministic term of ``p_next`` (`push_image` of that window); if it
outlasts the step the next push waits for it, integrated by the same start nodes (a kink).

Expectations use a fixed product quadrature (as testbed.study.prediction): Gauss-Legendre in each
push start, Gauss-Legendre in the radius of ``dv`` (density ``2 rho``) and equally spaced angles.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import numpy as np

from controllers.dtcbf import CircleObstacle
from controllers.hlip import HlipConfig
from controllers.timing.step_map import NextState, next_state, push_image


class SampleState(NamedTuple):
    """The state at the sampling instant (``F_k``), global frame."""

    com: np.ndarray  # (2,) COM position, m
    com_vel: np.ndarray  # (2,) COM velocity, m/s
    stance: np.ndarray  # (2,) stance foot (HLIP pivot), m
    elapsed: float  # time since this single-support phase began, s
    push_pending: bool  # this step's push has not started yet
    push_accel: np.ndarray | None = None  # (2,) m/s^2 of a push in progress (measured), or None
    push_remaining: float = 0.0  # s that push still acts after the sampling instant


def check_state(state: SampleState) -> None:
    """ValueError naming the field of a malformed `SampleState`."""
    for name in ("com", "com_vel", "stance"):
        v = np.asarray(getattr(state, name), dtype=float)
        if v.shape != (2,) or not np.all(np.isfinite(v)):
            raise ValueError(f"state.{name} must be a finite (x, y) pair, got {v}")
    if not (np.isfinite(state.elapsed) and state.elapsed >= 0):
        raise ValueError(f"state.elapsed must be finite and >= 0 (s), got {state.elapsed}")
    if state.push_accel is not None:
        a = np.asarray(state.push_accel, dtype=float)
        if a.shape != (2,) or not np.all(np.isfinite(a)) or state.push_pending:
            raise ValueError("state.push_accel must be a finite (x, y) pair, with no push pending")
        if not (np.isfinite(state.push_remaining) and state.push_remaining >= 0):
            raise ValueError(f"state.push_remaining must be >= 0 (s), got {state.push_remaining}")


@dataclasses.dataclass(frozen=True)
class PushWindow:
    """One push per step (testbed.sim.pushes): ``dv`` uniform in the disk of radius ``dmax`` (m/s),
    a constant force for ``duration`` s, starting uniform on ``[0, t_ssp - duration]`` after each
    single-support start."""

    dmax: float
    duration: float = 0.05  # s, testbed.sim.pushes.PUSH_DURATION
    t_ssp: float = 0.33  # nominal single-support time that sets the start window, s
    waits: bool = True  # a push due while the previous one acts starts when that one ends

    def __post_init__(self):
        if not (np.isfinite(self.dmax) and self.dmax >= 0):
            raise ValueError(f"dmax must be finite and >= 0 (m/s), got {self.dmax}")
        if not (np.isfinite(self.duration) and 0 < self.duration < self.t_ssp):
            raise ValueError(f"duration must be in (0, t_ssp) (s), got {self.duration}")

    @property
    def last_start(self) -> float:
        """Latest start after the single-support start, s."""
        return self.t_ssp - self.duration


@dataclasses.dataclass(frozen=True)
class NextSample:
    """When the next sample is taken, s after the next single-support start: ``offset`` (fixed),
    or, with ``after_push``, the end of the next step's push plus ``offset``; ``push_cut``: the
    next push's force after ``push_cut`` s into the next single support is not in the sample (inf:
    all of it is)."""

    offset: float = 0.33
    after_push: bool = False
    push_cut: float = np.inf

    def __post_init__(self):
        if not (np.isfinite(self.offset) and self.offset >= 0):
            raise ValueError(f"offset must be finite and >= 0 (s), got {self.offset}")
        if not self.push_cut > 0:
            raise ValueError(f"push_cut must be > 0 (s), got {self.push_cut}")


@dataclasses.dataclass(frozen=True, eq=False)
class PlacementError:
    """Distribution of the placement error ``e`` (landed minus commanded foot, m) as weighted
    nodes."""

    nodes: np.ndarray  # (m, 2), m
    weights: np.ndarray  # (m,), sum 1

    def __post_init__(self):
        n, w = np.asarray(self.nodes, dtype=float), np.asarray(self.weights, dtype=float)
        if n.ndim != 2 or n.shape[1] != 2 or w.shape != (n.shape[0],) or not n.size:
            raise ValueError(f"placement nodes (m, 2) and weights (m,), got {n.shape}, {w.shape}")
        if not (np.all(np.isfinite(n)) and np.all(w >= 0) and abs(w.sum() - 1.0) < 1e-12):
            raise ValueError("placement nodes must be finite and weights >= 0 with sum 1")
        object.__setattr__(self, "nodes", n)
        object.__setattr__(self, "weights", w)

    @property
    def mean(self) -> np.ndarray:
        return self.weights @ self.nodes

    @classmethod
    def zero(cls) -> PlacementError:
        return cls(np.zeros((1, 2)), np.ones(1))

    @classmethod
    def from_samples(cls, samples) -> PlacementError:
        """Equal weights on measured errors (n, 2), m."""
        s = np.asarray(samples, dtype=float)
        return cls(s, np.full(len(s), 1.0 / len(s)))

    @classmethod
    def gaussian(cls, mean, cov, n: int = 3) -> PlacementError:
        """``N(mean, cov)`` by an ``n x n`` Gauss-Hermite product rule (exact for polynomials of
        degree < 2 n per axis)."""
        x, w = np.polynomial.hermite_e.hermegauss(n)  # weight exp(-x^2 / 2)
        w = w / w.sum()
        chol = np.linalg.cholesky(np.asarray(cov, dtype=float))
        z = np.stack(np.meshgrid(x, x, indexing="ij"), axis=-1).reshape(-1, 2)
        return cls(np.asarray(mean, dtype=float) + z @ chol.T, np.outer(w, w).ravel())


class Quadrature(NamedTuple):
    n_start: int = 6  # Gauss-Legendre nodes per push start
    n_radius: int = 4  # Gauss-Legendre nodes in the radius of dv
    n_angle: int = 12  # equally spaced angles of dv


@dataclasses.dataclass(frozen=True, eq=False)
class TimedStepModel:
    """Everything the timed step model needs besides ``F_k`` and the decision."""

    hlip: HlipConfig
    push: PushWindow
    next_sample: NextSample = NextSample()
    placement: PlacementError = dataclasses.field(default_factory=PlacementError.zero)
    quadrature: Quadrature = Quadrature()


@functools.cache
def _leggauss(n: int):
    return np.polynomial.legendre.leggauss(n)


def _legendre(lo: float, hi: float, n: int):
    """Gauss-Legendre nodes on ``[lo, hi]`` and weights summing to 1."""
    x, w = _leggauss(n)
    return lo + 0.5 * (x + 1.0) * (hi - lo), w / 2.0


def disk_nodes(n_radius: int, n_angle: int):
    """Nodes (K, 2) and weights (K,) of the uniform distribution on the unit disk."""
    rho, wr = _legendre(0.0, 1.0, n_radius)
    wr = wr * 2.0 * rho
    ang = 2.0 * np.pi * (np.arange(n_angle) + 0.5) / n_angle
    nodes = rho[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)[None]
    return nodes.reshape(-1, 2), np.repeat(wr / n_angle, n_angle)


class Scenarios(NamedTuple):
    """Quadrature over the push starts (pending push ``i``, next push ``j``), candidates ``r``."""

    s: np.ndarray  # (R, I, J) next sample after the next single-support start, s
    weights: np.ndarray  # (I, J)
    pending: np.ndarray | None  # (I,) pending push start after the sampling instant, s
    next_start: np.ndarray  # (R, I, J) next push start after the sampling instant, s


def _pending(state: SampleState, push: PushWindow) -> bool:
    """Whether a push is still to come (ValueError if ``elapsed`` is past its latest start)."""
    if state.push_pending and state.elapsed > push.last_start:
        raise ValueError(
            f"state.elapsed {state.elapsed} s is past the latest push start "
            f"{push.last_start} s: the push cannot still be pending"
        )
    return bool(state.push_pending) and push.dmax > 0


def scenarios(state: SampleState, r, model: TimedStepModel) -> Scenarios:
    """The push-start quadrature nodes for remaining times ``r`` (R,)."""
    push, q = model.push, model.quadrature
    r = np.atleast_1d(np.asarray(r, dtype=float))
    t_next = (r + model.hlip.t_dsp)[:, None, None]
    start, w_next = _legendre(0.0, push.last_start, q.n_start)
    start = np.broadcast_to(start[None, None, :], (len(r), 1, q.n_start))
    pending = None
    if _pending(state, push):
        pending, w_pend = _legendre(0.0, push.last_start - state.elapsed, q.n_start)
        if push.waits:
            start = np.maximum(start, (pending + push.duration)[None, :, None] - t_next)
        else:
            start = np.broadcast_to(start, (len(r), q.n_start, q.n_start))
    else:
        w_pend = np.ones(1)
        if state.push_accel is not None and push.waits:  # the measured push may outlast the step
            start = np.maximum(start, state.push_remaining - t_next)
    weights = np.outer(w_pend, w_next)
    start = np.broadcast_to(start, (len(r),) + weights.shape)
    s = model.next_sample.offset + (start + push.duration if model.next_sample.after_push else 0.0)
    s = np.broadcast_to(s, start.shape)
    return Scenarios(s, weights, pending, t_next + start)


def expected_next_state(state: SampleState, r, model: TimedStepModel) -> NextState:
    """``E[x_next | F_k]`` for each remaining time ``r`` (R,) as ``const + gain @ u``: the pushes
    average out (mean-zero ``dv``), the placement error's mean is in ``const``."""
    check_state(state)
    r = np.atleast_1d(np.asarray(r, dtype=float))
    lam, t_dsp, mean_e = model.hlip.lam, model.hlip.t_dsp, model.placement.mean
    _pending(state, model.push)  # the same checks as the full expectation
    if not model.next_sample.after_push:  # s fixed: the push starts do not matter for the mean
        ns = next_state(
            state.com, state.com_vel, state.stance, r, model.next_sample.offset, lam, t_dsp
        )
        const = ns.const
        if state.push_accel is not None:
            const = const + _measured_push(state, r, model.next_sample.offset, lam, t_dsp)
        return NextState(const + ns.gain @ mean_e, ns.gain)
    sc = scenarios(state, r, model)
    ns = next_state(state.com, state.com_vel, state.stance, r[:, None, None], sc.s, lam, t_dsp)
    const = np.einsum("rijk,ij->rk", ns.const, sc.weights)
    gain = np.einsum("rijkl,ij->rkl", ns.gain, sc.weights)
    if state.push_accel is not None:
        known = _measured_push(state, r[:, None, None], sc.s, lam, t_dsp)  # (R, I, J, 6)
        const = const + np.einsum("rijk,ij->rk", known, sc.weights)
    return NextState(const + gain @ mean_e, gain)


def _measured_push(state: SampleState, r, s, lam: float, t_dsp: float):
    """The measured push's effect on ``[p, c, v]`` at the next sample (..., 6); ``c`` moves with
    ``p`` (the feet do not move while it acts)."""
    g = push_image(lam, t_dsp, r, s, 0.0, state.push_remaining)  # (..., 2): [dp, dv] per unit a
    a = np.asarray(state.push_accel, dtype=float)
    dp, dv = g[..., 0:1] * a, g[..., 1:2] * a
    return np.concatenate([dp, dp, dv], axis=-1)


def h_hat(state: SampleState, u, r: float, obstacle: CircleObstacle, model: TimedStepModel):
    """``E[h(p_next) | F_k]`` (m) of the true distance ``h = ||p - rho|| - r_obs`` for the decision
    ``(u, r)``, over both pushes, the placement error and the next sample's time."""
    check_state(state)
    u = np.asarray(u, dtype=float)
    if u.shape != (2,) or not np.all(np.isfinite(u)):
        raise ValueError(f"u must be a finite (x, y) footstep, got {u}")
    lam, t_dsp, push, q = model.hlip.lam, model.hlip.t_dsp, model.push, model.quadrature
    sc = scenarios(state, [r], model)
    s, t_next = sc.s[0], sc.next_start[0]
    ns = next_state(state.com, state.com_vel, state.stance, r, s, lam, t_dsp)
    beta = ns.gain[..., 0, 0]  # (I, J): p's footstep gain, 1 - cosh(lam s)
    mean = ns.const[..., 0:2] + beta[..., None] * u  # (I, J, 2)
    if state.push_accel is not None:
        mean = mean + _measured_push(state, r, s, lam, t_dsp)[..., 0:2]
    z, wz = disk_nodes(q.n_radius, q.n_angle)
    cut = r + t_dsp + model.next_sample.push_cut  # after it: the next commit's, not in this sample
    end = np.maximum(np.minimum(t_next + push.duration, cut), t_next)
    g_next = push_image(lam, t_dsp, r, s, t_next, end)[..., 0] / push.duration
    if sc.pending is None:
        g_pend, z_pend, w_pend = np.zeros_like(beta), np.zeros((1, 2)), np.ones(1)
    else:
        t0 = sc.pending[:, None]
        g_pend = push_image(lam, t_dsp, r, s, t0, t0 + push.duration)[..., 0] / push.duration
        z_pend, w_pend = z, wz
    e, we = model.placement.nodes, model.placement.weights
    p = (
        mean[:, :, None, None, None, :]
        + push.dmax * g_pend[:, :, None, None, None, None] * z_pend[None, None, :, None, None, :]
        + push.dmax * g_next[:, :, None, None, None, None] * z[None, None, None, :, None, :]
        + beta[:, :, None, None, None, None] * e[None, None, None, None, :, :]
    )
    w = (
        sc.weights[:, :, None, None, None]
        * w_pend[None, None, :, None, None]
        * wz[None, None, None, :, None]
        * we[None, None, None, None, :]
    )
    return float(np.sum(obstacle.signed_distance(p) * w))


def measured_sample(com, com_vel, stance_xy, elapsed: float, push=None) -> SampleState:
    """`SampleState` from the measured COM position and velocity (3,) or (2,), the stance foot and
    the push status ``push``: None (over, or none expected), "pending", or ``(accel (2,) m/s^2,
    remaining s)`` in progress."""
    measured = push is not None and push != "pending"
    return SampleState(
        np.array(com[:2], dtype=float),
        np.array(com_vel[:2], dtype=float),
        np.array(stance_xy[:2], dtype=float),
        float(elapsed),
        push == "pending",
        np.array(push[0], dtype=float) if measured else None,
        float(push[1]) if measured else 0.0,
    )
