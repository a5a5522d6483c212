"""One full-body trial: the model's prediction (push-image quadrature), the filter adapter, the
record."""

import math

import numpy as np
import pytest

from controllers import hlip
from controllers.dtcbf import CircleObstacle
from controllers.stepping import GaitConfig
from testbed.sim.pushes import (
    Push,
    PushConfig,
    analytic_delta_sigma,
    hlip_image,
    position_gain_range,
    push_gain_moments,
    sample_push,
    sample_push_images,
)
from testbed.study import footstep_filter, prediction, scenario, trial
from testbed.study.compare import reduced_scenario

LAM, T = scenario.SCENARIO.hlip.lam, scenario.SCENARIO.hlip.t_ssp


def test_quadrature_reproduces_the_push_image_moments():
    nodes, w = prediction.push_quadrature(scenario.SCENARIO.hlip)
    assert math.isclose(w.sum(), 1.0, rel_tol=1e-12)
    norm = np.linalg.norm(nodes, axis=1)
    eg, eg2, gmax = push_gain_moments(LAM, T)
    assert math.isclose(w @ norm, eg * 2 / 3, rel_tol=1e-6)  # E||dv|| = 2/3 dmax
    assert math.isclose(w @ norm**2, eg2 / 2, rel_tol=1e-9)  # E||dv||^2 = dmax^2 / 2
    assert np.allclose(w @ nodes, 0.0, atol=1e-15)  # zero mean
    assert norm.max() <= gmax + 1e-12
    assert math.isclose(gmax, position_gain_range(LAM, PushConfig(1.0, t_ssp=T))[1])


def test_expected_h_matches_monte_carlo_of_the_real_pushes():
    obstacle = CircleObstacle((1.5, 1.0), math.sqrt(2) - 0.5)
    rng = np.random.default_rng(0)
    cfg = PushConfig(0.1, t_ssp=T)
    d = np.array([hlip_image(sample_push(rng, cfg), LAM, T)[:2] for _ in range(20000)])
    p = np.array([1.5 - 0.6, 1.0 - 0.25])  # near the disk, where curvature matters most
    mc = obstacle.signed_distance(p + d)
    quad = prediction.expected_h(p, obstacle, 0.1, scenario.SCENARIO.hlip)
    assert abs(quad - mc.mean()) < 4 * mc.std() / np.sqrt(mc.size)
    assert quad > obstacle.signed_distance(p)  # Jensen: E||a + b|| >= ||a||


def test_analytic_delta_sigma_cover_sampled_pushes():
    an = analytic_delta_sigma(0.1, LAM, T)
    img = sample_push_images(np.random.default_rng(1), 0.1, (50000,), LAM, T)
    norm = np.linalg.norm(img[:, :2], axis=1)
    assert norm.max() <= an.max_norm + 1e-12
    assert abs(norm.mean() - an.mean_norm) < 4 * norm.std() / np.sqrt(norm.size)
    assert math.isclose(an.delta, an.mean_norm + an.max_norm)
    assert math.isclose(an.sigma, math.sqrt(an.mean_sq_norm))
    # The vectorized draw has the distribution of testbed.sim.pushes (same moments of both parts).
    rng = np.random.default_rng(2)
    ref = np.array(
        [hlip_image(sample_push(rng, PushConfig(0.1, t_ssp=T)), LAM, T) for _ in range(20000)]
    )
    for part in (slice(0, 2), slice(2, 4)):
        a, b = np.linalg.norm(img[:, part], axis=1), np.linalg.norm(ref[:, part], axis=1)
        assert abs(a.mean() - b.mean()) < 5 * np.hypot(
            a.std() / np.sqrt(a.size), b.std() / np.sqrt(b.size)
        )


def test_filter_adapter_passes_the_stance_side():
    gait = GaitConfig()

    filt = footstep_filter.ControllerFilter(CircleObstacle((50.0, 50.0), 0.5), 0.999, gait)
    x = np.array([0.0, 0.0, 0.0, 0.05, 0.0, 0.2])
    # Swinging the left foot (standing on the right): the step must go left, within the width
    # limits.
    u, active, slack = filt(x, np.array([0.0, 0.02]), 0.0, "l")
    assert gait.width_min - 1e-12 <= u[1] <= gait.width_max + 1e-12 and slack == 0
    u, _, _ = filt(x, np.array([0.0, -0.02]), 0.0, "r")
    assert -gait.width_max - 1e-12 <= u[1] <= -gait.width_min + 1e-12


def test_child_seed_is_the_spawned_child_and_pure():
    s = np.random.SeedSequence(7).spawn(3)[2]
    assert (
        trial.child_seed(s, 1).generate_state(4).tolist()
        == s.spawn(2)[1].generate_state(4).tolist()
    )
    a = trial.child_seed(s, 0).generate_state(2)
    assert trial.child_seed(s, 0).generate_state(2).tolist() == a.tolist()


@pytest.mark.slow
def test_short_trial_record_and_indexing():
    cfg = trial.TrialConfig(dmax=0.1, alpha=0.999, steps=4, audit_states=1, audit_pushes=5)
    rec = trial.run_trial(cfg, 0, np.random.SeedSequence(3).spawn(1)[0])
    n = rec["steps_completed"]
    assert rec["outcome"] in ("safe", "unsafe", "fall", "diverged")
    assert math.isclose(rec["h0"], math.sqrt(1.5**2 + 1.0**2) - (math.sqrt(2) - 0.5), abs_tol=1e-12)
    x, h = np.asarray(rec["x"]), np.asarray(rec["h"])
    assert x.shape == (n + 1, 6) and h.shape == (n + 1,)
    assert np.allclose(x[0, :2], rec["p0"])
    assert np.allclose(np.asarray(rec["residual"]), h[1:] - np.asarray(rec["h_hat"]))
    # All K pushes are recorded (those after an early end too), with their exact HLIP images.
    assert np.asarray(rec["push_image"]).shape == (cfg.steps, 4)
    for dv, t0, img in zip(rec["push_dv"], rec["push_start"], rec["push_image"]):
        assert np.linalg.norm(dv) <= cfg.dmax
        assert np.allclose(hlip_image(Push(t0, 0.05, np.asarray(dv)), LAM, T), img)
    # The model's prediction uses the measured state and the placed footstep.

    a_mat, b_mat, _ = hlip.planar_matrices(scenario.SCENARIO.hlip)
    for k in range(1, n):
        assert np.allclose(
            np.asarray(rec["x_pred"][k]), a_mat @ x[k] + b_mat @ np.asarray(rec["u"][k])
        )
    if n == cfg.steps:
        assert len(rec["audit"]) == 1 and len(rec["audit"][0]["samples"]) == 5


def test_every_layer_reads_the_scenarios_hlip_constants():
    hlip = scenario.SCENARIO.hlip
    assert trial.walk_spec(trial.TrialConfig(steps=10)).walk.gait.hlip is hlip
    assert reduced_scenario(10).hlip is hlip and reduced_scenario(10).steps == 10
