"""testbed.study.state_features: a state and its mirror image read the same (the mirror checked by
forward kinematics), the frame is the stance foot's and the pelvis's heading, and `design`'s
interaction columns."""

import mujoco
import numpy as np
import pytest

from testbed.study.scenario import physics_model
from testbed.study.state_features import LEG, MIRRORED, NAMES, STATE_PART, StateFeatures, design


@pytest.fixture(scope="module")
def robot():
    model = physics_model("light")
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("stand").id)
    rng = np.random.default_rng(2)
    qpos = data.qpos.copy()
    qpos[7:] += 0.1 * rng.standard_normal(model.nq - 7)  # a bent, asymmetric pose
    yaw = 0.4
    qpos[3:7] = [np.cos(yaw / 2), 0.02, -0.03, np.sin(yaw / 2)]
    qpos[3:7] /= np.linalg.norm(qpos[3:7])
    qvel = 0.3 * rng.standard_normal(model.nv)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    stance = data.site_xpos[model.site("l_foot").id, :2].copy()
    state = {
        "qpos": qpos.tolist(),
        "qvel": qvel.tolist(),
        "sample": {
            "com": (stance + [0.05, -0.02]).tolist(),
            "com_vel": [0.3, 0.1],
            "stance": stance.tolist(),
            "elapsed": 0.2,
        },
    }
    return model, state


def mirror(model, state):
    """The state reflected in the world's x-z plane, legs swapped (yaw and roll joints negated)."""
    qp, qv = np.array(state["qpos"]), np.array(state["qvel"])
    qp2, qv2 = qp.copy(), qv.copy()
    qp2[1], qv2[1] = -qp[1], -qv[1]
    w, x, y, z = qp[3:7]
    qp2[3:7] = [w, -x, y, -z]
    qv2[3], qv2[5] = -qv[3], -qv[5]
    for j in LEG:
        s = -1.0 if j in MIRRORED else 1.0
        for a, b in (("l", "r"), ("r", "l")):
            qp2[model.joint(f"{a}_{j}").qposadr[0]] = s * qp[model.joint(f"{b}_{j}").qposadr[0]]
            qv2[model.joint(f"{a}_{j}").dofadr[0]] = s * qv[model.joint(f"{b}_{j}").dofadr[0]]
    s = state["sample"]
    flip = [1.0, -1.0]
    sample = {k: (np.multiply(s[k], flip).tolist()) for k in ("com", "com_vel", "stance")}
    return {"qpos": qp2.tolist(), "qvel": qv2.tolist(), "sample": {**sample, "elapsed": 0.2}}


def feet(model, qpos):
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    return {s: data.site_xpos[model.site(f"{s}_foot").id].copy() for s in "lr"}


def test_the_mirror_image_reads_the_same(robot):
    model, state = robot
    other = mirror(model, state)
    # the mirror itself, by forward kinematics: each foot lands where the other one's image is
    a, b = feet(model, state["qpos"]), feet(model, other["qpos"])
    for s, t in (("l", "r"), ("r", "l")):
        np.testing.assert_allclose(b[t], a[s] * [1.0, -1.0, 1.0], atol=1e-12)
    f = StateFeatures(model)
    center, predicted = np.array([1.5, 1.0]), np.array([0.3, -0.1])
    one = f(state, center, predicted, 0.8)
    two = f(other, center * [1, -1], predicted * [1, -1], 0.8)
    assert one.shape == (len(NAMES),)
    np.testing.assert_allclose(two, one, atol=1e-12)
    # and it is not the identity: the swing leg's joints are not the stance leg's
    i, j = NAMES.index("stance_hip_roll"), NAMES.index("swing_hip_roll")
    assert abs(one[i] - one[j]) > 1e-3


def test_the_frame_is_the_stance_foot_and_heading(robot):
    model, state = robot
    f = StateFeatures(model)
    x = f(state, np.array([1.5, 1.0]), np.array([0.3, -0.1]), 0.8)
    yaw = 0.4  # the pelvis's, to about 1e-3 rad (the quaternion's small roll and pitch)
    got = dict(zip(NAMES, x))
    heading = np.array([np.cos(yaw), np.sin(yaw)])
    # COM offset (0.05, -0.02) in the world, read along the heading and its left
    assert got["com_fwd"] == pytest.approx(np.dot([0.05, -0.02], heading), abs=2e-3)
    left = np.array([-heading[1], heading[0]])
    assert got["com_lat"] == pytest.approx(np.dot([0.05, -0.02], left), abs=2e-3)
    assert got["elapsed"] == 0.2 and got["h_k"] == 0.8
    assert np.hypot(got["normal_fwd"], got["normal_lat"]) == pytest.approx(1.0)
    fp = feet(model, state["qpos"])
    swing = fp["r"] - fp["l"]
    assert got["swing_z"] == pytest.approx(swing[2])
    assert np.hypot(got["swing_fwd"], got["swing_lat"]) == pytest.approx(np.hypot(*swing[:2]))


def test_design_multiplies_the_state_by_the_normal():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((4, len(NAMES)))
    d = design(x)
    assert d.shape == (4, len(NAMES) + 2 * STATE_PART)
    np.testing.assert_array_equal(d[:, : len(NAMES)], x)
    n_fwd = x[:, STATE_PART]
    np.testing.assert_allclose(
        d[:, len(NAMES) : len(NAMES) + STATE_PART], x[:, :STATE_PART] * n_fwd[:, None]
    )
