"""Known-truth processes for coverage studies: the reduced-order HLIP closed loop, vectorized over
trials.

The closed loop is that of `testbed.reduced.model.simulate` (exact HLIP matrices of
``testbed.reduced.model.model(scenario)``, nominal footstep ``u = G x + g0``, the closed-form DTCBF
projection of the footstep onto the half-space constraint, ``x_{k+1} = y + B du + D d``), written as
one map `HlipProcess.step` so that a trial and the audit's re-simulation from a saved state use the
very same step. States are structure-of-arrays ``(6, n)`` in world coordinates (rows
``p (2), c (2), v (2)``); disturbances are ``(n, 4)`` rows ``[d_p (2), d_v (2)]``: ``d_p`` is added
to ``p`` and ``c``, ``d_v`` to ``v`` (the push's HLIP image, testbed.sim.pushes).

Variants (`ProcessSpec.kind`):

* ``"exact"``: the disturbances are the exact push images of the full-body testbed
  (`testbed.sim.pushes.sample_push_images`, ``dv`` uniform in the disk of radius ``dmax``).
* ``"biased"``: as exact, plus a state-dependent bias the model does not know: in states with
  ``h(x_k) < bias_below`` the next COM position (``p`` and ``c``, as a position disturbance would)
  is moved by ``bias`` metres toward the obstacle centre, along the direction from the centre to the
  nominal next position. There ``E[h_{k+1} | x_k]`` drops by about ``bias`` below the model's value,
  and below ``alpha h_k`` wherever the filter is active.
* ``"heavy"``: heavy-tailed pushes: with probability ``heavy_prob`` a push's ``dv`` (hence its whole
  HLIP image, which is linear in ``dv``) is scaled by ``heavy_scale`` (a two-component scale
  mixture).

The modeler's prediction for the plug-in bound is the *nominal* model's `HlipProcess.h_hat`:
``testbed.study.prediction.expected_h`` at the undisturbed, unbiased closed-loop next position with
the nominal ``dmax`` (the modeler knows neither the bias nor the heavy tail).

h is the signed distance ``||p - rho|| - r`` to the scenario's disk; "unsafe by K" is first passage
``min_{k <= K} h(x_k) < 0``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from controllers import hlip
from testbed.reduced import model as reduced
from testbed.sim.pushes import analytic_delta_sigma, sample_push_images
from testbed.stats.certify import AuditData
from testbed.study.prediction import expected_h

KINDS = ("exact", "biased", "heavy")


@dataclasses.dataclass(frozen=True)
class ProcessSpec:
    """One known-truth process (see the module doc)."""

    kind: str = "exact"
    alpha: float = 0.95  # DTCBF rate in (0, 1]
    dmax: float = 0.5  # nominal push size: radius of the COM velocity change, m/s
    bias: float = 0.0  # "biased": shift of the next COM position toward the centre, m
    bias_below: float = 0.0  # "biased": the shift acts where h(x_k) < bias_below, m
    heavy_prob: float = 0.0  # "heavy": probability that a push is scaled
    heavy_scale: float = 1.0  # "heavy": the scale of such a push

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")
        if not 0.0 < self.alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {self.alpha}")
        if not (np.isfinite(self.dmax) and self.dmax > 0):
            raise ValueError(f"dmax must be finite and > 0, got {self.dmax}")
        if self.bias < 0 or not 0.0 <= self.heavy_prob <= 1.0 or self.heavy_scale <= 0:
            raise ValueError("need bias >= 0, heavy_prob in [0, 1] and heavy_scale > 0")

    @property
    def label(self) -> str:
        base = f"alpha={self.alpha:g}, dmax={self.dmax:g}"
        if self.kind == "biased":
            return f"{base}, b={self.bias:g} m below h={self.bias_below:g} m"
        if self.kind == "heavy":
            return f"{base}, x{self.heavy_scale:g} w.p. {self.heavy_prob:g}"
        return base


@dataclasses.dataclass(frozen=True)
class Trajectories:
    """Trials of a process over ``k = 0..K`` (not stopped: the arrays run on after a first unsafe
    step)."""

    h: np.ndarray  # (n, K + 1) h(x_k)
    states: np.ndarray | None  # (K + 1, 6, n) x_k, or None when not kept
    stop: np.ndarray  # (n,) index of the first unsafe state, K where none

    @property
    def unsafe(self) -> np.ndarray:
        """(n,) bool: unsafe by K."""
        return np.any(self.h < 0, axis=1)

    def stopped_paths(self) -> list[np.ndarray]:
        """Per trial ``h_0 .. h_T`` of the stopped process (T = first unsafe step, or K)."""
        return [self.h[i, : self.stop[i] + 1] for i in range(self.h.shape[0])]


class HlipProcess:
    """The closed loop of `testbed.reduced.model.simulate` as a one-step map, plus the variant's
    randomness."""

    def __init__(self, spec: ProcessSpec, scenario: reduced.Scenario | None = None):
        self.spec = spec
        self.scenario = scenario = scenario or reduced.Scenario()
        m = reduced.model(scenario)
        self.K = scenario.steps
        self.lam, self.t_ssp = scenario.hlip.lam, scenario.hlip.t_ssp
        self.obstacle = scenario.obstacle
        self.rho = np.asarray(scenario.obstacle_center, dtype=float)
        self.r = float(scenario.obstacle_radius)
        self.m_cl = np.ascontiguousarray(m.A + m.B @ m.G)
        self.m0 = (m.B @ m.g0)[:, None]
        self.b_mat = np.ascontiguousarray(m.B)
        self.b_p = m.B[hlip.P]
        d_expected = np.zeros((6, 4))
        d_expected[0:2, 0:2] = d_expected[2:4, 0:2] = np.eye(2)
        d_expected[4:6, 2:4] = np.eye(2)
        if not np.array_equal(m.D, d_expected):
            raise ValueError("the model's D is not [d_p on p and c, d_v on v]")
        self.x0 = scenario.initial_state()
        self.h0 = float(self.obstacle.signed_distance(self.x0[hlip.P]))
        an = analytic_delta_sigma(spec.dmax, self.lam, self.t_ssp)
        self.delta_ref, self.sigma_ref = float(an.delta), float(an.sigma)

    # ---- the map ---------------------------------------------------------------------------------

    def initial(self, n: int) -> np.ndarray:
        """(6, n) copies of x_0."""
        return np.repeat(self.x0[:, None], n, axis=1)

    def h(self, x: np.ndarray) -> np.ndarray:
        """(n,) signed distances of states (6, n)."""
        return np.hypot(x[0] - self.rho[0], x[1] - self.rho[1]) - self.r

    def nominal(self, x: np.ndarray) -> np.ndarray:
        """(6, n) the undisturbed, unbiased closed-loop next state ``y + B du`` (filtered
        footstep)."""
        alpha, r = self.spec.alpha, self.r
        q0, q1 = x[0] - self.rho[0], x[1] - self.rho[1]
        nrm = np.hypot(q0, q1)
        y = self.m_cl @ x + self.m0
        # Half-space DTCBF constraint a^T u >= b (controllers.dtcbf.project_footstep), e = q /
        # ||q||: its violation by u_nom is alpha h + r - e^T (p_pred - rho), and du its minimum-norm
        # correction.
        short = (
            alpha * nrm
            - (q0 * (y[0] - self.rho[0]) + q1 * (y[1] - self.rho[1])) / nrm
            + (1.0 - alpha) * r
        )
        short = np.maximum(short, 0.0)
        ax = q0 * self.b_p[0, 0] + q1 * self.b_p[1, 0]  # B_P^T q = ||q|| a
        ay = q0 * self.b_p[0, 1] + q1 * self.b_p[1, 1]
        scale = short * nrm / (ax * ax + ay * ay)  # du = a short / ||a||^2 with a = B_P^T q / ||q||
        return y + self.b_mat @ np.stack([ax * scale, ay * scale])

    def step(self, x: np.ndarray, d: np.ndarray) -> np.ndarray:
        """x_{k+1} (6, n) from states x (6, n) and disturbances d (n, 4), with the variant's
        bias."""
        out = self.nominal(x)
        spec = self.spec
        if spec.kind == "biased" and spec.bias > 0:
            where = self.h(x) < spec.bias_below
            q0, q1 = out[0] - self.rho[0], out[1] - self.rho[1]
            shift = np.where(where, spec.bias / np.hypot(q0, q1), 0.0)
            out[0] -= shift * q0
            out[1] -= shift * q1
            out[2] -= shift * q0
            out[3] -= shift * q1
        d = np.asarray(d, dtype=float)
        out[0:2] += d[:, 0:2].T
        out[2:4] += d[:, 0:2].T
        out[4:6] += d[:, 2:4].T
        return out

    def sample(self, rng: np.random.Generator, shape) -> np.ndarray:
        """Disturbances ``shape + (4,)`` of the variant (push images; scaled ones for "heavy")."""
        shape = tuple(np.atleast_1d(shape)) if not isinstance(shape, tuple) else shape
        d = sample_push_images(rng, self.spec.dmax, shape, self.lam, self.t_ssp)
        if self.spec.kind == "heavy" and self.spec.heavy_prob > 0:
            big = rng.uniform(size=shape) < self.spec.heavy_prob
            d[big] *= self.spec.heavy_scale
        return d

    def h_hat(self, x: np.ndarray) -> np.ndarray:
        """(n,) the nominal model's ``E h(x_{k+1})`` (no bias, nominal push distribution)."""
        p_mean = self.nominal(x)[hlip.P].T
        return expected_h(p_mean, self.obstacle, self.spec.dmax, self.scenario.hlip)

    # ---- trials ----------------------------------------------------------------------------------

    def run(
        self,
        n: int,
        rng: np.random.Generator | None = None,
        disturbances: np.ndarray | None = None,
        keep_states: bool = True,
    ) -> Trajectories:
        """``n`` trials over K steps; step k draws ``(n, 4)`` from ``rng`` unless ``disturbances``
        (n, K, 4)."""
        K = self.K
        if disturbances is not None:
            disturbances = np.asarray(disturbances, dtype=float)
            if disturbances.shape != (n, K, 4):
                raise ValueError(
                    f"disturbances must have shape {(n, K, 4)}, got {disturbances.shape}"
                )
        elif rng is None:
            raise ValueError("give rng or disturbances")
        x = self.initial(n)
        h = np.empty((n, K + 1))
        states = np.empty((K + 1, 6, n)) if keep_states else None
        h[:, 0] = self.h(x)
        if keep_states:
            states[0] = x
        for k in range(K):
            d = disturbances[:, k] if disturbances is not None else self.sample(rng, (n,))
            x = self.step(x, d)
            h[:, k + 1] = self.h(x)
            if keep_states:
                states[k + 1] = x
        neg = h < 0
        stop = np.where(neg.any(axis=1), np.argmax(neg, axis=1), K)
        return Trajectories(h, states, stop)

    def failure_count(self, n: int, rng: np.random.Generator, chunk: int = 200_000) -> int:
        """Trials (of ``n``) unsafe by K, in chunks of ``chunk`` trials (for the large truth
        run)."""
        failed = 0
        for start in range(0, n, chunk):
            m = min(chunk, n - start)
            x = self.initial(m)
            bad = self.h(x) < 0
            for _ in range(self.K):
                x = self.step(x, self.sample(rng, (m,)))
                bad |= self.h(x) < 0
            failed += int(bad.sum())
        return failed

    def audit(
        self,
        traj: Trajectories,
        draws: int,
        pushes: int,
        rng_states: np.random.Generator,
        rng_pushes: np.random.Generator,
        pred: np.ndarray | None = None,
    ):
        """`testbed.stats.certify.AuditData` of ``draws`` states per trial under ``pushes`` fresh
        disturbances.

        The states are drawn uniformly without replacement from ``k = 1..K-1`` by ``rng_states``
        (not the trials' stream); those at or after a trial's stop (first unsafe step) are left out.
        ``pred``: the trials' `predictions` if already computed (the audited states' ``h_hat`` are
        taken from it).
        """

        K = self.K
        n = traj.h.shape[0]
        if traj.states is None:
            raise ValueError("the audit needs the trials' states (run with keep_states=True)")
        draws = min(int(draws), K - 1)
        order = (
            np.argsort(rng_states.uniform(size=(n, K - 1)), axis=1)[:, :draws] + 1
        )  # (n, S) in 1..K-1
        trial = np.repeat(np.arange(n), draws)
        ks = order.ravel()
        keep = ks < traj.stop[trial]
        trial, ks = trial[keep], ks[keep]
        x = traj.states[ks, :, trial].T  # (6, M)
        m = trial.size
        xr = np.repeat(x, pushes, axis=1)  # (6, M N), state-major
        d = self.sample(rng_pushes, (m * pushes,))
        samples = self.h(self.step(xr, d)).reshape(m, pushes)
        fields = {"trial": trial, "h_now": traj.h[trial, ks], "samples": samples, "draws": draws}
        if (
            "h_hat" in AuditData.__dataclass_fields__
        ):  # the model's predicted mean at each audited state
            fields["h_hat"] = (
                pred[trial, ks] if pred is not None else self.h_hat(x) if m else np.zeros(0)
            )
        return AuditData(**fields)

    def predictions(self, traj: Trajectories) -> np.ndarray:
        """(n, K) the model's ``h_hat(x_k)`` (its prediction of ``h(x_{k+1})``) along every
        trial."""
        if traj.states is None:
            raise ValueError("predictions need the trials' states (run with keep_states=True)")
        K, n = self.K, traj.h.shape[0]
        x = traj.states[:K].transpose(1, 0, 2).reshape(6, K * n)  # column k n + i
        return self.h_hat(x).reshape(K, n).T

    def gaps(self, traj: Trajectories, pred: np.ndarray | None = None) -> list[np.ndarray]:
        """Per trial, the model's margin ``h_hat(x_k) - alpha h_k`` over the stopped path's steps
        ``k < T``."""
        pred = self.predictions(traj) if pred is None else pred
        gap = pred - self.spec.alpha * traj.h[:, : self.K]
        return [gap[i, : traj.stop[i]] for i in range(gap.shape[0])]

    def residuals(self, traj: Trajectories, pred: np.ndarray | None = None):
        """(residuals, trial ids) of every step ``k = 0..K-1``: ``h(x_{k+1}) - h_hat(x_k)``.

        All K steps of each trial, also those after its first unsafe state, as the full-body records
        (testbed.study.trial) keep them and testbed.study.compare.aggregate pools them.
        """
        pred = self.predictions(traj) if pred is None else pred
        n = pred.shape[0]
        return (traj.h[:, 1:] - pred).ravel(), np.repeat(np.arange(n), self.K)
