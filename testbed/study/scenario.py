"""The scenario pieces of a study trial, built once per process: the robot's initial COM, the
shifted obstacle, the compiled physics model and the scene a video renders.

``SCENARIO`` (testbed.reduced.model.Scenario, the paper's Figure 1) holds the obstacle, the
commanded velocity, the horizon and the HLIP constants (``SCENARIO.hlip``) that every layer reads:
the trials' gait (testbed.study.trial.walk_spec), the model's prediction, the aggregation and the
reduced-order re-run.
"""

from __future__ import annotations

import functools

from controllers.dtcbf import CircleObstacle
from testbed.reduced.model import Scenario

SCENARIO = Scenario()

# mujoco, models and the scene are imported inside the functions: they import mujoco, which a CLI
# imports only after configure_gl has chosen MUJOCO_GL (testbed.sim.gl_backend).


@functools.cache
def initial_com(model_name: str) -> tuple[float, float]:
    """Planar COM (x, y) of the robot in its ``stand`` keyframe, m."""
    import mujoco  # noqa: PLC0415

    from controllers.robot import RobotModel  # noqa: PLC0415
    from models import STAND_KEY, load_variant  # noqa: PLC0415

    model = load_variant(model_name)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(STAND_KEY).id)
    mujoco.mj_forward(model, data)
    com = data.subtree_com[RobotModel(model).root_body]
    return float(com[0]), float(com[1])


def obstacle_for(model_name: str):
    """The paper's disk shifted by the robot's initial COM offset (so that h(x_0) = 0.88856 m)."""
    p0 = initial_com(model_name)
    rho = SCENARIO.obstacle_center
    return CircleObstacle((rho[0] + p0[0], rho[1] + p0[1]), SCENARIO.obstacle_radius)


@functools.cache
def physics_model(model_name: str):
    """The robot alone (``models.load_variant``): what trials simulate.

    Its physics is bitwise that of `scene_model` (the scene adds only visual, contact-free elements;
    tests/test_run.py re-simulates a trial in the scene and compares), and it needs no OpenGL:
    building the scene imports dm_control, which initializes the GL backend at import.
    """
    from models import load_variant  # noqa: PLC0415

    return load_variant(model_name)


@functools.cache
def scene_model(model_name: str):
    """The scene (robot, shifted obstacle, footstep markers) that videos render."""
    from models import MODEL_VARIANTS  # noqa: PLC0415
    from testbed.sim.scene import build_scene  # noqa: PLC0415

    obstacle = obstacle_for(model_name)
    return build_scene(
        obstacle_center=obstacle.center,
        obstacle_radius=obstacle.radius,
        leg_mass_scale=MODEL_VARIANTS[model_name],
    )
