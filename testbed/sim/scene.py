"""The simulation scene: the biped on a checker floor, the obstacle, footstep markers and cameras.

The scene is composed with ``dm_control.mjcf`` using the robot's own MJCF as the root model and
adding the scene elements to it. So nothing is attached and nothing gets a prefix: every robot name
in the scene model is exactly the name in ``models/biped.xml`` (``model.body("pelvis")``,
``model.site("l_foot")``, ``model.joint("l_knee")``, actuator ``"l_knee"``, free joint ``"root"``),
there is exactly one free joint, and the ``stand`` keyframe carries over (the markers are mocap
bodies without joints: ``nq`` and ``nv`` are those of the robot alone; ``key_mpos`` holds the
markers' parked positions).

Added elements:
  * ``floor``: the robot's plane, given a checker material (friction 1.0, unchanged).
  * ``obstacle``: a vertical, semi-transparent red cylinder, visual only (contype = conaffinity =
    0).
  * ``footstep_{i}``, i = 0..n-1: mocap bodies with a flat, visual-only box geom ``footstep_{i}``
    each, parked 1 m below the floor until ``testbed.sim.render.set_footstep_markers`` moves them.
  * cameras ``track`` (mode trackcom on ``pelvis``: follows the robot's COM, fixed orientation, from
    behind-right and above) and ``overview`` (fixed, the whole course from the start to past the
    obstacle).
  * skybox, lights, and an offscreen buffer of 1280 x 720.
"""

from __future__ import annotations

import math

from testbed.sim.gl_backend import (
    configure_gl,
)  # not testbed.sim.render: it imports this module (markers)

# dm_control and mujoco fix their GL backend at import: set MUJOCO_GL first (egl by default)
configure_gl()

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import mjcf  # noqa: E402

import models  # noqa: E402

OBSTACLE_CENTER = (1.5, 1.0)  # m, the paper's rho
OBSTACLE_RADIUS = math.sqrt(2.0) - 0.5  # m, the paper's r
OBSTACLE_HEIGHT = 1.0  # m, drawn height of the cylinder
N_FOOTSTEP_MARKERS = 8
MARKER_SIZE = (0.10, 0.05, 0.002)  # m, half sizes of a marker box (the foot's footprint)
MARKER_PARK = (0.0, 0.0, -1.0)  # m, where unused markers wait (below the floor, out of sight)
OFFSCREEN_SIZE = (1280, 720)  # px, width x height
TRACK_CAMERA_OFFSET = (
    -1.7,
    -1.5,
    0.8,
)  # m, from the robot's COM (behind-right and above for +x, +y walking)


def _look_at_xyaxes(offset: np.ndarray, target: np.ndarray) -> str:
    """The MJCF ``xyaxes`` of a camera at ``offset`` looking at ``target`` with world z up."""
    forward = target - offset
    forward = forward / np.linalg.norm(forward)
    x = np.cross(forward, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, forward)
    return " ".join(f"{v:.5f}" for v in (*x, *y))


def marker_body_names(n: int = N_FOOTSTEP_MARKERS) -> list[str]:
    """Names of the footstep marker bodies (and of their geoms)."""
    return [f"footstep_{i}" for i in range(n)]


def build_scene_mjcf(
    obstacle_center: tuple[float, float] = OBSTACLE_CENTER,
    obstacle_radius: float = OBSTACLE_RADIUS,
    n_footstep_markers: int = N_FOOTSTEP_MARKERS,
) -> mjcf.RootElement:
    """Builds the scene as a ``dm_control.mjcf`` element tree (robot at unit leg mass).

    Args:
        obstacle_center: (x, y) of the obstacle's axis, m.
        obstacle_radius: obstacle radius, m (> 0).
        n_footstep_markers: number of footstep marker mocap bodies (>= 0).
    """
    if not obstacle_radius > 0:
        raise ValueError(f"obstacle_radius must be positive, got {obstacle_radius!r}")
    if n_footstep_markers < 0:
        raise ValueError(f"n_footstep_markers must be >= 0, got {n_footstep_markers!r}")
    root = mjcf.from_path(models.BIPED_XML)
    root.model = "biped_scene"

    glob = root.visual.get_children("global")
    glob.offwidth, glob.offheight = OFFSCREEN_SIZE
    root.visual.get_children(
        "quality"
    ).shadowsize = 2048  # one shadow light; software GL pays per texel
    headlight = root.visual.get_children("headlight")
    headlight.ambient = (0.3, 0.3, 0.3)
    headlight.diffuse = (0.5, 0.5, 0.5)

    root.asset.add(
        "texture",
        name="skybox",
        type="skybox",
        builtin="gradient",
        rgb1=(0.55, 0.7, 0.9),
        rgb2=(0.1, 0.15, 0.25),
        width=512,
        height=512,
    )
    root.asset.add(
        "texture",
        name="checker",
        type="2d",
        builtin="checker",
        rgb1=(0.32, 0.36, 0.42),
        rgb2=(0.22, 0.25, 0.3),
        width=512,
        height=512,
        mark="edge",
        markrgb=(0.6, 0.6, 0.6),
    )
    root.asset.add(
        "material",
        name="checker",
        texture="checker",
        texrepeat=(1, 1),
        texuniform=True,
        reflectance=0.0,
    )

    floor = root.find("geom", "floor")
    floor.material = "checker"
    floor.rgba = None
    floor.size = (0, 0, 0.05)

    wb = root.worldbody
    wb.add(
        "light",
        name="key",
        pos=(-2.0, -3.0, 5.0),
        dir=(0.4, 0.6, -1.0),
        diffuse=(0.6, 0.6, 0.6),
        castshadow=True,
    )
    cx, cy = obstacle_center
    wb.add(
        "geom",
        name="obstacle",
        type="cylinder",
        size=(obstacle_radius, OBSTACLE_HEIGHT / 2),
        pos=(cx, cy, OBSTACLE_HEIGHT / 2),
        rgba=(0.9, 0.1, 0.1, 0.35),
        contype=0,
        conaffinity=0,
        group=2,
    )
    for name in marker_body_names(n_footstep_markers):
        body = wb.add("body", name=name, mocap=True, pos=MARKER_PARK)
        body.add(
            "geom",
            name=name,
            type="box",
            size=MARKER_SIZE,
            rgba=(0.1, 0.8, 0.3, 0.6),
            contype=0,
            conaffinity=0,
            group=2,
        )

    # Overview: the course from the start (0, 0) past the obstacle, seen from the right side and
    # above.
    course = np.array([1.4, 1.2, 0.3])
    eye = np.array([1.4, -3.6, 3.4])
    wb.add("camera", name="overview", pos=eye, xyaxes=_look_at_xyaxes(eye, course), fovy=50)

    # Track: constant offset from the robot's COM, fixed orientation, aimed a bit ahead of the
    # robot.
    pelvis = root.find("body", models.ROOT_BODY)
    offset = np.array(TRACK_CAMERA_OFFSET)
    aim = np.array([0.25, 0.25, -0.25])  # relative to the COM: ahead (+x, +y) and lower
    pelvis.add(
        "camera",
        name="track",
        mode="trackcom",
        pos=offset,
        xyaxes=_look_at_xyaxes(offset, aim),
        fovy=45,
    )
    return root


def scene_spec(
    obstacle_center: tuple[float, float] = OBSTACLE_CENTER,
    obstacle_radius: float = OBSTACLE_RADIUS,
    n_footstep_markers: int = N_FOOTSTEP_MARKERS,
    leg_mass_scale: float = 1.0,
) -> mujoco.MjSpec:
    """The scene as an editable ``mujoco.MjSpec``, leg masses scaled by ``leg_mass_scale``."""
    root = build_scene_mjcf(obstacle_center, obstacle_radius, n_footstep_markers)
    spec = mujoco.MjSpec.from_string(root.to_xml_string(), assets=root.get_assets())
    if leg_mass_scale != 1.0:
        models.scale_leg_mass(spec, leg_mass_scale)
    return spec


def build_scene(
    obstacle_center: tuple[float, float] = OBSTACLE_CENTER,
    obstacle_radius: float = OBSTACLE_RADIUS,
    n_footstep_markers: int = N_FOOTSTEP_MARKERS,
    leg_mass_scale: float = 1.0,
) -> mujoco.MjModel:
    """Compiles the scene (see the module docstring for what it holds and how things are named).

    Args:
        obstacle_center: (x, y) of the obstacle's axis, m.
        obstacle_radius: obstacle radius, m.
        n_footstep_markers: number of footstep marker mocap bodies.
        leg_mass_scale: factor on the mass and inertia of every leg body
          (``models.scale_leg_mass``).

    Returns:
        The compiled model; the robot's names are unprefixed and its ``stand`` keyframe is kept.
    """
    return scene_spec(
        obstacle_center, obstacle_radius, n_footstep_markers, leg_mass_scale
    ).compile()
