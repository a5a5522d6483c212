"""Every whole-body task's Jacobian against finite differences of its own error.

For random seeded configurations of the biped, each task's error is evaluated at ``qpos`` moved by
``+-h`` along every tangent direction (``mj_integratePos``: the free joint's rotation included);
the central difference of the error must equal ``-J`` times the direction (the reference is held
fixed, so the error changes by minus the task quantity's change). The orientation tasks' desired
frame is the frame at the base configuration, where the error's derivative is exactly ``-J``.
"""

import mujoco
import numpy as np
import pytest

import models
from controllers.robot import RobotModel
from controllers.wbc.tasks import ComTask, FootTask, OrientationTask, PostureTask, Task, TaskStack

STEP = 1e-6  # rad or m along each tangent direction
RTOL = 1e-6


@pytest.fixture(scope="module")
def model():
    return models.load_biped()


def _configuration(model, seed: int) -> mujoco.MjData:
    """The stand pose moved along a random tangent direction (base pose and every joint), with a
    random velocity."""
    rng = np.random.default_rng(seed)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(models.STAND_KEY).id)
    mujoco.mj_integratePos(model, data.qpos, rng.normal(0.0, 0.3, model.nv), 1.0)
    data.qvel[:] = rng.normal(0.0, 0.5, model.nv)
    mujoco.mj_forward(model, data)
    return data


def _task_updates(model, data0: mujoco.MjData) -> dict:
    """Each task's ``update(data) -> Task``, with references fixed at ``data0``'s quantities."""
    robot = RobotModel(model)
    nu = len(robot.act_dofs)
    stack = TaskStack(model.nv, [("com", 3), ("torso", 3), ("swing", 6), ("posture", nu)])
    com = ComTask(stack["com"], kp=1.0, kd=1.0)
    torso = OrientationTask(stack["torso"], model, robot.torso_site, kp=1.0, kd=1.0, weight=1.0)
    foot = FootTask(stack["swing"], model, kp=1.0, kd=1.0, weight=1.0)
    posture = PostureTask(stack["posture"], robot.act_dofs, kp=1.0, kd=1.0, weight=1.0)
    com_ref = np.zeros((3, 3))
    com_ref[0] = robot.com_position(data0)
    torso_des = data0.site_xmat[robot.torso_site].reshape(3, 3).copy()
    q_nominal = robot.joint_positions(data0).copy()

    def com_update(data):
        jac = robot.com_jacobian(data)
        args = dict(bias=np.zeros(3), com=robot.com_position(data), com_vel=jac @ data.qvel)
        return com.update(jacobian=jac, **args, reference=com_ref, w_xy=1.0, w_z=1.0)

    def foot_update(side):
        site = robot.feet[side].site
        ref = np.zeros((3, 3))
        ref[0] = data0.site_xpos[site]
        rot_des = data0.site_xmat[site].reshape(3, 3).copy()
        return lambda data: foot.update(data, site=site, reference=ref, rot_des=rot_des)

    return {
        "com": com_update,
        "torso": lambda data: torso.update(data, rot_des=torso_des),
        "left foot": foot_update("l"),
        "right foot": foot_update("r"),
        "posture": lambda data: posture.update(
            q=robot.joint_positions(data), qd=robot.joint_velocities(data), q_nominal=q_nominal
        ),
    }


def assert_jacobian_matches_error(model, data0, update) -> None:
    """``-d(error)/d(step)`` by central differences along each tangent direction equals the
    task's Jacobian column, to ``RTOL`` of the Jacobian's largest entry."""
    task: Task = update(data0)
    jac = task.jacobian.copy()
    data = mujoco.MjData(model)
    data.qvel[:] = data0.qvel
    fd = np.zeros_like(jac)
    for i in range(model.nv):
        direction = np.zeros(model.nv)
        direction[i] = 1.0
        errors = []
        for sign in (1.0, -1.0):
            data.qpos[:] = data0.qpos
            mujoco.mj_integratePos(model, data.qpos, direction, sign * STEP)
            mujoco.mj_forward(model, data)
            errors.append(update(data).error.copy())
        fd[:, i] = -(errors[0] - errors[1]) / (2.0 * STEP)
    scale = np.abs(jac).max()
    assert scale > 0
    np.testing.assert_allclose(fd, jac, rtol=RTOL, atol=RTOL * scale)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("name", ["com", "torso", "left foot", "right foot", "posture"])
def test_task_jacobian_is_the_derivative_of_its_error(model, seed, name):
    data0 = _configuration(model, seed)
    assert_jacobian_matches_error(model, data0, _task_updates(model, data0)[name])
