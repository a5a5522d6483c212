"""The ALIP's velocity (controllers/timing/alip.py) against closed forms and the laws of motion, and
the timing-aware walk on it against the COM velocity's."""

import numpy as np
import pytest

from controllers.timing.alip import AlipMeter, pivot_velocity

Z0 = 0.62
G = 9.81

TWO_LINKS = """
<mujoco>
  <option gravity="0 0 -9.81" timestep="0.0005" integrator="RK4"/>
  <worldbody>
    <body name="torso" pos="0.1 -0.2 0.7">
      <freejoint/>
      <geom type="capsule" size="0.05 0.2" mass="8" contype="0" conaffinity="0"/>
      <body name="leg" pos="0 0 -0.25">
        <joint name="hip" type="hinge" axis="0.3 1 0.2"/>
        <geom type="capsule" fromto="0 0 0 0 0.05 -0.4" size="0.04" mass="3"
              contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""

BOX = """
<mujoco>
  <worldbody>
    <body name="box" pos="0 0 1">
      <freejoint/>
      <inertial pos="0 0 0" mass="2" diaginertia="0.3 0.5 0.7"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_a_point_mass_at_z0_moving_horizontally_gives_its_velocity():
    v = pivot_velocity(np.zeros(3), [0.3, -0.1, Z0], [0.4, 0.2, 0.0], [0.1, 0.05, 0.0], 30.0, Z0)
    np.testing.assert_allclose(v, [0.4, 0.2], atol=1e-15)
    # higher up, and rising: L_p = m (z v - (c - p) v_z) per axis, over m z0
    v = pivot_velocity(
        np.zeros(3), [0.3, -0.1, 2 * Z0], [0.4, 0.2, 0.5], [0.1, 0.05, 0.0], 30.0, Z0
    )
    np.testing.assert_allclose(v, [2 * 0.4 - 0.2 * 0.5 / Z0, 2 * 0.2 + 0.15 * 0.5 / Z0], atol=1e-14)
    # the limbs' angular momentum about the COM, (L_y, -L_x) / (m z0)
    v = pivot_velocity([1.5, 3.0, 9.0], [0, 0, Z0], np.zeros(3), np.zeros(3), 30.0, Z0)
    np.testing.assert_allclose(v, [3.0 / (30 * Z0), -1.5 / (30 * Z0)], atol=1e-15)


def test_a_spinning_box_has_its_inertia_times_its_rate():
    import mujoco  # noqa: PLC0415

    model = mujoco.MjModel.from_xml_string(BOX)
    data = mujoco.MjData(model)
    data.qpos[3:7] = np.array([np.cos(0.4), np.sin(0.4) * 0.6, 0.0, np.sin(0.4) * 0.8])
    data.qvel[:] = [0.5, -0.3, 0.2, 1.0, -2.0, 0.5]  # linear (world), angular (body frame)
    mujoco.mj_forward(model, data)
    meter = AlipMeter(model, 1, 2.0, Z0)
    rot = data.xmat[1].reshape(3, 3)
    expected = rot @ (np.array([0.3, 0.5, 0.7]) * data.qvel[3:])
    np.testing.assert_allclose(meter.angular_momentum(data), expected, atol=1e-12)
    # the centroidal state: the COM's plus (L_y, -L_x) / (m z0); the ALIP's for a COM at z0 moving
    # horizontally (the box is 1 m up: the pivot 1 - z0 below)
    vel = np.array([0.5, -0.3, 0.0])
    l_c = expected
    np.testing.assert_allclose(
        meter.centroidal(data, vel), vel[:2] + np.array([l_c[1], -l_c[0]]) / (2.0 * Z0), atol=1e-12
    )
    pivot = np.array([0.2, -0.1, 1.0 - Z0])
    np.testing.assert_allclose(
        meter.centroidal(data, vel), meter.velocity(data, data.xpos[1], vel, pivot), atol=1e-12
    )


def test_in_free_flight_its_rate_is_the_lips_whatever_the_limbs_do():
    """About a fixed pivot only gravity has a moment, so ``v' = lam^2 (c - p)`` exactly (the ALIP's
    identity), while the COM velocity's own rate is ``0`` and the limbs swap angular momentum."""
    import mujoco  # noqa: PLC0415

    model = mujoco.MjModel.from_xml_string(TWO_LINKS)
    data = mujoco.MjData(model)
    data.qvel[:] = [0.3, -0.2, 0.5, 1.0, -0.5, 2.0, 6.0]
    mass = float(model.body_subtreemass[1])
    meter, pivot = AlipMeter(model, 1, mass, Z0), np.array([-0.2, 0.3, 0.0])

    def state():
        mujoco.mj_forward(model, data)
        mujoco.mj_subtreeVel(model, data)
        com, vel = data.subtree_com[1].copy(), data.subtree_linvel[1].copy()
        return com, meter.velocity(data, com, vel, pivot), data.subtree_angmom[1].copy()

    com, v0, l0 = state()
    t, rates, l_leg = [0.0], [G / Z0 * (com[:2] - pivot[:2])], []
    for _ in range(400):
        mujoco.mj_step(model, data)
        com, v, lc = state()
        t.append(data.time)
        rates.append(G / Z0 * (com[:2] - pivot[:2]))
        np.testing.assert_allclose(lc, l0, atol=1e-9)  # about the COM: conserved
        l_leg.append(data.subtree_angmom[2].copy())
    integral = np.trapezoid(np.array(rates), np.array(t), axis=0)
    np.testing.assert_allclose(v - v0, integral, atol=1e-7)
    assert np.ptp(np.array(l_leg), axis=0).max() > 0.05  # the limbs did exchange momentum


def test_the_commit_refuses_an_unknown_state():
    from controllers.stepping import GaitConfig  # noqa: PLC0415
    from controllers.timing.commit import TimingCommit  # noqa: PLC0415
    from testbed.study.scenario import SCENARIO  # noqa: PLC0415

    with pytest.raises(ValueError, match="state must be one of com, alip"):
        TimingCommit(SCENARIO.obstacle, 0.99, GaitConfig(), 0.1, state="lip")


def test_with_heavy_legs_the_alip_state_removes_the_residuals_bias():
    """The heavy legs' swing carries angular momentum that the COM velocity's LIP misses (-16 mm
    a step at dmax 0.05, results/timing_aware/centroidal_terms/dmax_005); on the ALIP state the
    residual is centred, whether the HLIP law takes it too (alip) or not (alip_model). With
    alip_model the walk is aware_ontime's up to the first commit, so its HLIP law's footstep
    there is the same; with alip it is not."""
    from experiments.timing_arms import ARMS  # noqa: PLC0415
    from testbed.study.trial import TrialConfig, trial_fn  # noqa: PLC0415 (imports mujoco)

    means, first = {}, {}
    for arm in ("aware_ontime", "aware_alip", "aware_alip_model"):
        cfg = TrialConfig(
            dmax=0.05, alpha=0.99, steps=30, audit_states=0, model="heavy", **ARMS[arm].changes
        )
        rec = trial_fn(cfg.to_dict(), 0, np.random.SeedSequence(0, spawn_key=(0,)))
        assert rec["outcome"] == "safe"
        residual = np.asarray(rec["residual"][1:], dtype=float)
        means[arm] = 1e3 * float(np.mean(residual[np.isfinite(residual)]))
        first[arm] = np.asarray(rec["timed_u_nom"][0], dtype=float)
    assert means["aware_ontime"] < -10.0, means  # one trial, 29 steps: -20 mm
    assert abs(means["aware_alip"]) < 5.0, means  # -3 mm
    assert abs(means["aware_alip_model"]) < 5.0, means  # -2.5 mm
    np.testing.assert_array_equal(first["aware_alip_model"], first["aware_ontime"])
    assert np.abs(first["aware_alip"] - first["aware_ontime"]).max() > 1e-4
