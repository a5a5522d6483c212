"""The biped model, the leg-mass knob and the scene: mass properties, names, stance and contacts."""

import math

import mujoco
import numpy as np
import pytest

import models
from testbed.sim import scene
from testbed.sim.render import set_footstep_markers

EXPECTED_AXES = {
    "hip_yaw": (0, 0, 1),
    "hip_roll": (1, 0, 0),
    "hip_pitch": (0, 1, 0),
    "knee": (0, 1, 0),
    "ankle_pitch": (0, 1, 0),
    "ankle_roll": (1, 0, 0),
}
CORNERS = {f"{s}_foot_c{i}" for s in "lr" for i in range(4)}
KP, KD = 300.0, 10.0  # N m/rad, N m s/rad: the test's PD hold on the joint angles


@pytest.fixture(scope="module")
def model():
    return models.load_biped()


@pytest.fixture(scope="module")
def scene_model():
    return scene.build_scene()


def _at_stand(m):
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key(models.STAND_KEY).id)
    mujoco.mj_forward(m, d)
    return d


def _contact_pairs(m, d):
    return {
        tuple(sorted((m.geom(c.geom[0]).name, m.geom(c.geom[1]).name))) for c in d.contact[: d.ncon]
    }


def _check_contacts(m, d):
    pairs = _contact_pairs(m, d)
    assert pairs, "no contacts"
    for a, b in pairs:
        assert a == "floor" or b == "floor", (a, b)
        assert ({a, b} - {"floor"}) <= CORNERS, (a, b)


def _pd_hold(m, d, seconds, on_step=None):
    """Holds the stand joint angles with a clipped PD; returns the last unclipped torques."""
    q_ref = m.key(models.STAND_KEY).qpos[7:].copy()
    lo, hi = m.actuator_ctrlrange.T
    tau = np.zeros(m.nu)
    for _ in range(round(seconds / m.opt.timestep)):
        tau = KP * (q_ref - d.qpos[7:]) - KD * d.qvel[6:]
        d.ctrl[:] = np.clip(tau, lo, hi)
        mujoco.mj_step(m, d)
        if on_step is not None:
            on_step(d)
    return tau


def test_compiles_with_sane_options(model):
    assert model.opt.timestep <= 0.002
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert model.opt.impratio >= 1


def test_total_mass_and_leg_fraction(model):
    assert 25.0 <= models.robot_mass(model) <= 35.0
    upper = sum(model.body(n).mass[0] for n in models.UPPER_BODIES)
    assert upper >= 18.0
    assert models.leg_mass(model) + upper == pytest.approx(models.robot_mass(model))
    assert 0.2 < models.leg_mass_fraction(model) < 0.45


def test_inertias_positive_definite_and_triangle(model):
    for b in range(1, model.nbody):
        name = model.body(b).name
        assert model.body_mass[b] > 0, name
        i1, i2, i3 = model.body_inertia[b]
        assert min(i1, i2, i3) > 0, name
        assert i1 + i2 >= i3 and i2 + i3 >= i1 and i1 + i3 >= i2, name


def test_joint_and_actuator_names_axes_and_limits(model):
    assert model.njnt == 13 and model.joint(0).name == "root"
    assert model.jnt_type[0] == mujoco.mjtJoint.mjJNT_FREE
    assert model.body(model.jnt_bodyid[0]).name == "pelvis"
    hinges = [model.joint(j).name for j in range(1, model.njnt)]
    assert tuple(hinges) == models.JOINTS
    for j in range(1, model.njnt):
        name = model.joint(j).name
        assert model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE
        assert tuple(model.jnt_axis[j]) == EXPECTED_AXES[name[2:]], name
        assert model.jnt_limited[j] and model.jnt_range[j, 0] < model.jnt_range[j, 1], name
        assert 0.5 <= model.dof_damping[model.jnt_dofadr[j]] <= 1.0
        assert 0.01 <= model.dof_armature[model.jnt_dofadr[j]] <= 0.05
    assert model.nu == 12
    for a in range(model.nu):
        assert model.actuator(a).name == model.joint(model.actuator_trnid[a, 0]).name
        assert model.actuator_gear[a, 0] == 1 and not model.actuator_gear[a, 1:].any()
        assert model.actuator_ctrllimited[a]
        lo, hi = model.actuator_ctrlrange[a]
        assert np.isfinite([lo, hi]).all() and lo == -hi and hi >= 40


def test_chain_order_and_named_elements(model):
    for s in "lr":
        chain = ["hip_yaw_link", "hip_roll_link", "thigh", "shin", "ankle_link", "foot"]
        parent = "pelvis"
        for link in chain:
            body = model.body(f"{s}_{link}")
            assert model.body(body.parentid[0]).name == parent
            parent = body.name
        assert model.site(f"{s}_foot").bodyid[0] == model.body(f"{s}_foot").id
        for i in range(4):
            assert model.geom(f"{s}_foot_c{i}").bodyid[0] == model.body(f"{s}_foot").id
    assert model.site("torso").bodyid[0] == model.body("torso").id
    assert model.site("pelvis").bodyid[0] == model.body("pelvis").id
    # Only corner geoms can collide, and only with the floor.
    for g in range(model.ngeom):
        name = model.geom(g).name
        if name in CORNERS:
            assert model.geom_contype[g] == 0 and model.geom_conaffinity[g] != 0
        elif name != "floor":
            assert model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0, name


def test_stand_keyframe(model):
    d = _at_stand(model)
    com = d.subtree_com[model.body("pelvis").id]
    assert com[2] == pytest.approx(0.62, abs=0.03)
    knee = d.qpos[7 + models.JOINTS.index("l_knee")]
    # Deeply bent knees at the HLIP height z0 = 0.62 m leave reach for steps and pushes: with the
    # 0.36 m segments a straightened stance leg reaches >= 0.4 m ahead of the hip.
    assert math.radians(60) <= knee <= math.radians(100)
    hip = d.body("l_thigh").xpos
    ankle = d.body("l_ankle_link").xpos
    reach = np.sqrt((2 * 0.36) ** 2 - (hip[2] - ankle[2]) ** 2)
    assert reach >= 0.4
    np.testing.assert_array_equal(model.key("stand").ctrl, 0)
    left, right = d.site("l_foot").xpos, d.site("r_foot").xpos
    assert abs(left[1] - right[1]) == pytest.approx(0.2, abs=0.01)
    for s in "lr":
        site = d.site(f"{s}_foot")
        assert abs(site.xpos[2]) < 1e-3  # sole centre on the ground
        np.testing.assert_allclose(
            site.xmat.reshape(3, 3), np.eye(3), atol=1e-9
        )  # foot flat, facing +x
    np.testing.assert_allclose(d.xmat[model.body("torso").id].reshape(3, 3), np.eye(3), atol=1e-9)
    # COM over the support polygon (between the feet, within the foot length).
    assert abs(com[0] - left[0]) < 0.02 and abs(com[1]) < 1e-9
    # All 8 corners touch the floor, nothing else, without deep penetration.
    _check_contacts(model, d)
    assert d.ncon == 8
    assert min(c.dist for c in d.contact[: d.ncon]) > -2e-3


def test_stands_under_pd_within_torque_limits(model):
    d = _at_stand(model)
    feet0 = {s: d.site(f"{s}_foot").xpos.copy() for s in "lr"}
    worst = {"pen": 0.0, "z": np.inf}

    def check(d):
        _check_contacts(model, d)
        worst["pen"] = min(worst["pen"], min(c.dist for c in d.contact[: d.ncon]))
        worst["z"] = min(worst["z"], d.qpos[2])

    tau = _pd_hold(model, d, 0.2, check)
    assert worst["z"] > 0.5
    assert worst["pen"] > -2e-3
    for s in "lr":
        assert np.linalg.norm(d.site(f"{s}_foot").xpos[:2] - feet0[s][:2]) < 5e-3
    # Upright, and the holding torques leave a safety factor of at least 2.
    assert d.xmat[model.body("torso").id].reshape(3, 3)[2, 2] > math.cos(math.radians(10))
    assert np.all(np.abs(tau) <= model.actuator_ctrlrange[:, 1] / 2)


@pytest.mark.parametrize("scale", [0.5, 2.0])
def test_leg_mass_scale(model, scale):
    scaled = models.load_biped(scale)
    assert models.leg_mass(scaled) == pytest.approx(scale * models.leg_mass(model), rel=1e-12)
    for name in models.UPPER_BODIES:
        assert scaled.body(name).mass[0] == model.body(name).mass[0]
        np.testing.assert_array_equal(scaled.body(name).inertia, model.body(name).inertia)
    for name in models.LEG_BODIES:
        assert scaled.body(name).mass[0] == pytest.approx(
            scale * model.body(name).mass[0], rel=1e-12
        )
        np.testing.assert_allclose(
            scaled.body(name).inertia, scale * model.body(name).inertia, rtol=1e-12
        )
        np.testing.assert_array_equal(scaled.body(name).ipos, model.body(name).ipos)
    d = _at_stand(scaled)  # the keyframe stays valid
    _check_contacts(scaled, d)
    assert abs(d.site("l_foot").xpos[2]) < 1e-3


def test_variants():
    assert models.MODEL_VARIANTS == {"light": 0.5, "nominal": 1.0, "heavy": 2.0}
    heavy = models.load_variant("heavy")
    assert models.leg_mass(heavy) == pytest.approx(
        2 * models.leg_mass(models.load_variant("nominal"))
    )
    with pytest.raises(ValueError, match=r"unknown model 'foo'; choose from light, nominal, heavy"):
        models.load_variant("foo")
    with pytest.raises(ValueError):
        models.load_biped(0.0)


def test_scene_structure(scene_model, model):
    m = scene_model
    assert (m.nq, m.nv, m.nu) == (model.nq, model.nv, model.nu)
    assert sum(m.jnt_type == mujoco.mjtJoint.mjJNT_FREE) == 1 and m.joint("root").id == 0
    for name in [*models.JOINTS, "pelvis", "torso", "l_foot", "r_foot"]:
        assert name in {m.joint(i).name for i in range(m.njnt)} | {
            m.body(i).name for i in range(m.nbody)
        }
    np.testing.assert_array_equal(m.body_mass[: model.nbody], model.body_mass)
    obstacle = m.geom("obstacle")
    assert obstacle.contype[0] == 0 and obstacle.conaffinity[0] == 0 and obstacle.rgba[3] < 1
    assert obstacle.size[0] == pytest.approx(math.sqrt(2) - 0.5)
    np.testing.assert_allclose(obstacle.pos[:2], (1.5, 1.0))
    assert m.nmocap == scene.N_FOOTSTEP_MARKERS
    for name in scene.marker_body_names():
        assert m.body(name).mocapid[0] >= 0
        assert m.geom(name).contype[0] == 0 and m.geom(name).conaffinity[0] == 0
    assert m.key_qpos.shape == (1, m.nq) and m.key_mpos.shape == (1, 3 * m.nmocap)
    cam = m.camera("track")
    assert (
        cam.mode[0] == mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM
        and m.body(cam.bodyid[0]).name == "pelvis"
    )
    assert m.vis.global_.offwidth >= 1280 and m.vis.global_.offheight >= 720
    assert m.geom("floor").friction[0] == 1.0
    d = _at_stand(m)
    _check_contacts(m, d)
    assert d.ncon == 8


def test_scene_options():
    m = scene.build_scene(
        obstacle_center=(2.0, -1.0), obstacle_radius=0.5, n_footstep_markers=3, leg_mass_scale=2.0
    )
    assert m.nmocap == 3 and m.geom("obstacle").size[0] == 0.5
    assert models.leg_mass(m) == pytest.approx(2 * models.leg_mass(models.load_biped()), rel=1e-12)
    assert m.body("torso").mass[0] == models.load_biped().body("torso").mass[0]


def test_markers_do_not_change_dynamics(scene_model):
    m = scene_model
    runs = []
    for move in (False, True):
        d = _at_stand(m)

        def on_step(d, move=move):
            if move:  # march the markers through the robot's feet and body
                x = 0.05 * math.sin(40 * d.time)
                set_footstep_markers(m, d, [(x, 0.1, 0.0), (x, -0.1, 0.3), (0.0, 0.0, 0.6)])

        _pd_hold(m, d, 0.1, on_step)
        runs.append(d.qpos.copy())
    np.testing.assert_array_equal(runs[0], runs[1])
