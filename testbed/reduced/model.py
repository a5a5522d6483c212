"""Reduced-order Monte-Carlo of the paper's Figure 1: HLIP walking past a disk under a DTCBF filter.

Per step every trial takes the nominal per-axis velocity-tracking footstep, the closed-form DTCBF
projection (controllers.dtcbf.project_footstep, written out here on a (6, N) structure-of-arrays
state so that a step is a handful of in-place array operations), and a disturbance ``D d_k``.
Failure is first passage: trial ``i`` has failed by step ``k`` if ``h(x_k') < 0`` for some
``k' <= k``.

Randomness: `simulate` draws from one ``numpy.random.SeedSequence``; `cell_seed` derives one per
``(alpha, dmax)`` cell from the run's root sequence, keyed by the cell's values, so cells are
independent of each other and of the order (and the grid) they are run in. No global seeding.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np

from controllers import hlip
from controllers.dtcbf import CircleObstacle
from testbed.reduced.disturbances import Disturbance, make_disturbance
from testbed.stats import LEVEL, bounds
from testbed.stats.binomial import clopper_pearson

ALPHAS = (0.9, 0.95, 0.999)  # DTCBF rates of the paper's Figure 1
DMAXS = (0.001, 0.01, 0.05, 0.1)  # disturbance sizes of Figure 1, m and m/s
FIGURE1_TRIALS = 5000  # Monte-Carlo trials per Figure 1 cell


@dataclasses.dataclass(frozen=True)
class Scenario:
    """The paper's Figure 1 obstacle scenario, shared by the reduced-order model and the full-body
    trials (testbed.study.scenario.SCENARIO): every layer reads the HLIP constants from ``hlip``."""

    hlip: hlip.HlipConfig = hlip.HlipConfig()  # COM height, step durations and gravity
    v_start: float = 0.1  # initial walking speed per axis, m/s
    v_des: tuple[float, float] = (0.1, 0.1)  # nominal velocity (walks diagonally), m/s
    obstacle_center: tuple[float, float] = (1.5, 1.0)  # rho, m
    obstacle_radius: float = math.sqrt(2.0) - 0.5  # r, m; h(x0) = 0.88856 m
    duration: float = 25.0  # simulated time, s

    @property
    def steps(self) -> int:
        """Horizon K = int(duration / T_SSP) (75 steps), as the paper's code counts it."""
        return int(self.duration / self.hlip.t_ssp)

    @property
    def obstacle(self) -> CircleObstacle:
        return CircleObstacle(self.obstacle_center, self.obstacle_radius)

    def initial_state(self) -> np.ndarray:
        """x0 (6,): p = 0, c = v T_SSP / 2 and COM velocity lam tanh(lam T_SSP / 2) c per axis.

        The velocity slope is the period-2 constant the paper's code uses (the period-1 orbit has
        lam coth(lam T_SSP / 2)); the deadbeat nominal removes the difference after one step.
        """
        c0 = self.v_start * self.hlip.t_ssp / 2.0
        _, sigma2 = hlip.orbit_constants(self.hlip)
        return np.array([0.0, 0.0, c0, c0, sigma2 * c0, sigma2 * c0])


class Model(NamedTuple):
    """Planar model and the nominal footstep as an affine map ``u_nom = G x + g0``."""

    A: np.ndarray  # (6, 6)
    B: np.ndarray  # (6, 2)
    D: np.ndarray  # (6, 4)
    a: np.ndarray  # per-axis (2, 2)
    b: np.ndarray  # per-axis (2, 1)
    G: np.ndarray  # (2, 6)
    g0: np.ndarray  # (2,), m


def model(scenario: Scenario, legacy: bool = False) -> Model:
    """Exact HLIP, or with ``legacy=True`` the paper code's (buggy, non-physical) matrices."""
    cfg = scenario.hlip
    if legacy:
        big_a, big_b, big_d = hlip.paper_code_planar_matrices(cfg)
        a, b = hlip.paper_code_step_matrices(cfg)
    else:
        big_a, big_b, big_d = hlip.planar_matrices(cfg)
        a, b = hlip.step_matrices(cfg)
    # hlip.velocity_tracking_step is affine in x: u = (v_des - a10 c - a11 v) / b1.
    g0 = hlip.velocity_tracking_step(np.zeros(6), np.asarray(scenario.v_des), a, b)
    gain = np.stack(
        [hlip.velocity_tracking_step(col, np.zeros(2), a, b) for col in np.eye(6)], axis=1
    )
    return Model(big_a, big_b, big_d, a, b, gain, g0)


def cell_seed(root: np.random.SeedSequence, alpha: float, dmax: float) -> np.random.SeedSequence:
    """The child of ``root`` for one ``(alpha, dmax)`` cell, keyed by the values (in units of
    1e-9)."""
    key = (round(alpha * 1e9), round(dmax * 1e9))
    if min(key) < 0:
        raise ValueError(f"alpha and dmax must be >= 0, got {alpha}, {dmax}")
    return np.random.SeedSequence(
        root.entropy, spawn_key=tuple(root.spawn_key) + key, pool_size=root.pool_size
    )


@dataclasses.dataclass(frozen=True)
class ReducedResult:
    """One cell's Monte-Carlo outcome. Step index ``k`` runs over ``0..K``."""

    alpha: float
    dmax: float  # m (position part) and m/s (velocity part)
    dist: str
    legacy: bool
    trials: int
    h0: float  # h(x0), m
    delta: float  # analytic delta of ``dist`` for the signed distance, m
    sigma: float  # analytic sigma, m
    failures: np.ndarray  # (K + 1,) trials unsafe at some k' <= k
    active: np.ndarray  # (K,) trials whose footstep the filter corrected at step k
    paths: np.ndarray  # (n_paths, K + 1, 2) COM positions p of the first n_paths trials, m
    h: np.ndarray  # (n_paths, K + 1) signed distances of those trials, m
    h_min: np.ndarray  # (trials,) min_k h(x_k), m

    @property
    def steps(self) -> int:
        return len(self.failures) - 1

    def failure_rate(self) -> np.ndarray:
        return self.failures / self.trials

    def ci(self, level: float = LEVEL):
        """Clopper-Pearson interval ``(low, high)`` of the failure rate per k."""
        return clopper_pearson(self.failures, self.trials, level)

    def bound(self) -> np.ndarray:
        """Freedman Thm. 3 bound per k (``k = 0``: 0 since h0 > 0; dmax = 0: 0, nothing is
        random)."""
        return bounds.freedman_curve(self.h0, self.steps, self.delta, self.sigma, self.alpha)


def _as_disturbance(dist, dmax: float) -> Disturbance:
    return make_disturbance(dist, dmax) if isinstance(dist, str) else dist


def simulate(
    scenario: Scenario,
    alpha: float,
    dmax: float,
    trials: int,
    dist="box",
    seed_seq: np.random.SeedSequence | None = None,
    legacy: bool = False,
    disturbances: np.ndarray | None = None,
    n_paths: int = 100,
) -> ReducedResult:
    """Monte-Carlo of one cell, vectorized over trials.

    Args:
      scenario: constants.
      alpha: DTCBF rate in (0, 1].
      dmax: disturbance size (>= 0, finite), m and m/s.
      trials: number of trials (>= 1).
      dist: 'box', 'ball', 'truncnorm' or a disturbance object (testbed.reduced.disturbances).
      seed_seq: randomness of this cell (e.g. from `cell_seed`); step k draws ``(trials, 4)``.
        Required unless ``disturbances`` is given.
      legacy: use the paper code's matrices (reproduces its published numbers).
      disturbances: optional externally supplied ``d`` (trials, K, 4), e.g. the very pushes of the
        full-body testbed; then ``seed_seq`` is not used and ``dmax``, ``dist`` only set delta,
        sigma.
      n_paths: trials whose paths and h are kept for plotting.

    Returns:
      `ReducedResult`.
    """
    if not (isinstance(trials, (int, np.integer)) and trials >= 1):
        raise ValueError(f"trials must be an integer >= 1, got {trials!r}")
    if not (0 < alpha <= 1):
        raise ValueError(f"alpha must be in (0, 1], got {alpha}")
    dist = _as_disturbance(dist, dmax)
    steps = scenario.steps
    if disturbances is not None:
        disturbances = np.asarray(disturbances, dtype=float)
        if disturbances.shape != (trials, steps, 4):
            raise ValueError(
                f"disturbances must have shape {(trials, steps, 4)}, got {disturbances.shape}"
            )
        rng = None
    elif seed_seq is None:
        raise ValueError("give seed_seq (numpy SeedSequence) or disturbances")
    else:
        rng = np.random.default_rng(seed_seq)
    m = model(scenario, legacy)
    rho0, rho1 = scenario.obstacle_center
    r = float(scenario.obstacle_radius)
    n_paths = min(n_paths, trials)

    # Closed-loop nominal prediction y = M x + m0 (u = u_nom), and the projection's pieces.
    m_cl = np.ascontiguousarray(m.A + m.B @ m.G)
    m0 = (m.B @ m.g0)[:, None]
    # Positions are kept relative to the obstacle centre: p enters the map only through p' = p + ...
    # (A[:, P] = [I; 0; 0] and the nominal ignores p), so shifting p by rho commutes with a step.
    e_p = np.zeros((6, 2))
    e_p[hlip.P] = np.eye(2)
    assert np.array_equal(m_cl[:, hlip.P], e_p), "model must be translation invariant in p"
    b_p = m.B[hlip.P]  # a = B_P^T e
    beta = b_p[0, 0]
    scalar_b = bool(np.array_equal(b_p, beta * np.eye(2)))  # both HLIP models: B_P = beta I
    b_mat = np.ascontiguousarray(m.B)
    rho = np.array([rho0, rho1])

    x = np.empty((6, trials))  # structure of arrays: row i is state component i of every trial
    x[:] = scenario.initial_state()[:, None]
    x[0] -= rho0
    x[1] -= rho1
    y = np.empty_like(x)
    nrm, gap, tmp = (np.empty(trials) for _ in range(3))
    ax, ay = np.empty(trials), np.empty(trials)  # a n, used only if B_P is not a multiple of I
    du = np.empty((2, trials))
    unsafe = np.empty(trials, dtype=bool)
    h_min = np.full(trials, np.inf)  # running min of ||p - rho||; < r: failed by step k
    failures = np.zeros(steps + 1, dtype=np.int64)
    active = np.zeros(steps, dtype=np.int64)
    paths = np.empty((n_paths, steps + 1, 2))
    h_keep = np.empty((n_paths, steps + 1))
    if disturbances is not None:
        d_all = np.ascontiguousarray(disturbances.transpose(1, 2, 0))  # (K, 4, trials)

    for k in range(steps + 1):
        # Distance ||p_k - rho|| and first passage.
        np.multiply(x[0], x[0], out=nrm)
        np.multiply(x[1], x[1], out=tmp)
        nrm += tmp
        np.sqrt(nrm, out=nrm)
        np.minimum(h_min, nrm, out=h_min)
        np.less(h_min, r, out=unsafe)
        failures[k] = np.count_nonzero(unsafe)
        paths[:, k] = x[0:2, :n_paths].T + rho
        h_keep[:, k] = nrm[:n_paths]
        if k == steps:
            break
        # Nominal prediction; DTCBF gap b - a^T u_nom = alpha h + r - e^T (p_pred - rho), e = (p -
        # rho) / n.
        np.matmul(m_cl, x, out=y)
        y += m0
        np.multiply(x[0], y[0], out=gap)
        np.multiply(x[1], y[1], out=tmp)
        gap += tmp
        gap /= nrm
        np.multiply(nrm, alpha, out=tmp)
        np.subtract(tmp, gap, out=gap)
        gap += (1.0 - alpha) * r
        np.maximum(gap, 0.0, out=gap)
        active[k] = np.count_nonzero(gap)
        # Minimum-norm correction du = a gap / ||a||^2 with a = B_P^T e.
        gap /= nrm  # from here on, e = x_p / n is folded into gap
        if scalar_b:  # a = beta e, ||a||^2 = beta^2: du = e gap / beta
            gap *= 1.0 / beta
            np.multiply(x[0], gap, out=du[0])
            np.multiply(x[1], gap, out=du[1])
        else:
            np.multiply(x[0], b_p[0, 0], out=ax)
            np.multiply(x[1], b_p[1, 0], out=tmp)
            ax += tmp
            np.multiply(x[0], b_p[0, 1], out=ay)
            np.multiply(x[1], b_p[1, 1], out=tmp)
            ay += tmp  # a * n
            np.multiply(ax, ax, out=tmp)
            tmp += ay * ay  # ||a||^2 n^2
            tmp /= nrm  # ||a||^2 n  (gap already divided by n once)
            np.divide(gap, tmp, out=tmp)
            tmp *= nrm
            np.multiply(ax, tmp, out=du[0])
            np.multiply(ay, tmp, out=du[1])
        # x_{k+1} = y + B du + D d.
        np.matmul(b_mat, du, out=x)
        x += y
        d = d_all[k] if disturbances is not None else dist.sample(rng, trials).T  # (4, trials)
        x[0:2] += d[0:2]
        x[2:4] += d[0:2]
        x[4:6] += d[2:4]
    h_min -= r
    h_keep -= r
    delta, sigma = dist.delta_sigma()
    return ReducedResult(
        float(alpha),
        float(dmax),
        dist.name,
        bool(legacy),
        int(trials),
        float(scenario.obstacle.signed_distance(scenario.initial_state()[hlip.P])),
        float(delta),
        float(sigma),
        failures,
        active,
        paths,
        h_keep,
        h_min,
    )


def run_grid(
    scenario: Scenario,
    alphas=ALPHAS,
    dmaxs=DMAXS,
    trials: int = FIGURE1_TRIALS,
    dist="box",
    seed: int = 0,
    legacy: bool = False,
    n_paths: int = 100,
) -> dict[tuple[float, float], ReducedResult]:
    """All ``(alpha, dmax)`` cells, each with its own `cell_seed` of ``SeedSequence(seed)``."""
    root = np.random.SeedSequence(seed)
    return {
        (a, d): simulate(
            scenario, a, d, trials, dist, cell_seed(root, a, d), legacy, n_paths=n_paths
        )
        for a in alphas
        for d in dmaxs
    }
