"""The biped model: its MJCF file, loading, and the leg-mass knob.

``models/biped.xml`` is a 31 kg, 12-joint 3-D biped (free base ``root`` on body ``pelvis``, torso
welded to the pelvis, two 6-joint legs, flat feet with 4 corner contact spheres each). The leg-mass
knob scales the mass *and* the rotational inertia of every leg body (hip links, thigh, shin, ankle
link, foot) by one factor through ``mujoco.MjSpec``; the COM of each body stays where it is, so the
``stand`` keyframe stays valid (the robot's COM height moves a little with the factor).

``scale_leg_mass`` is the one implementation of the knob; ``testbed.sim.scene`` applies it to the
composed scene spec as well.
"""

from __future__ import annotations

import importlib.resources
from collections.abc import Iterable

import mujoco
import numpy as np

BIPED_XML = str(importlib.resources.files(__name__).joinpath("biped.xml"))

ROOT_BODY = "pelvis"  # body carrying the free joint "root"
UPPER_BODIES = ("pelvis", "torso")
_LEG_LINKS = ("hip_yaw_link", "hip_roll_link", "thigh", "shin", "ankle_link", "foot")
LEG_BODIES = tuple(f"{side}_{link}" for side in "lr" for link in _LEG_LINKS)
JOINTS = tuple(
    f"{side}_{j}"
    for side in "lr"
    for j in ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
)  # actuated joints, also the actuator names, in qpos order
STAND_KEY = "stand"

# Leg mass scale per named variant.
MODEL_VARIANTS = {"light": 0.5, "nominal": 1.0, "heavy": 2.0}


def load_biped_spec() -> mujoco.MjSpec:
    """Returns a fresh, editable spec of ``biped.xml``."""
    return mujoco.MjSpec.from_file(BIPED_XML)


def scale_leg_mass(
    spec: mujoco.MjSpec, leg_mass_scale: float, bodies: Iterable[str] = LEG_BODIES
) -> None:
    """Scales mass and inertia of the leg bodies of ``spec`` in place.

    Args:
        spec: a spec containing the biped (bodies named as in ``LEG_BODIES``).
        leg_mass_scale: factor (> 0) applied to each leg body's mass and rotational inertia.
        bodies: names of the bodies to scale.

    Raises:
        ValueError: on a non-positive factor, a missing body, or a body without explicit inertia.
    """
    if not np.isfinite(leg_mass_scale) or leg_mass_scale <= 0:
        raise ValueError(f"leg_mass_scale must be a positive finite number, got {leg_mass_scale!r}")
    for name in bodies:
        body = spec.body(name)
        if body is None:
            raise ValueError(
                f"unknown body '{name}' in spec; leg bodies are {', '.join(LEG_BODIES)}"
            )
        if not body.explicitinertial:
            raise ValueError(f"body '{name}' has no explicit <inertial>; cannot scale it")
        body.mass = body.mass * leg_mass_scale
        if np.all(np.isfinite(body.fullinertia)):
            body.fullinertia = np.asarray(body.fullinertia) * leg_mass_scale
        else:
            body.inertia = np.asarray(body.inertia) * leg_mass_scale


def load_biped(leg_mass_scale: float = 1.0) -> mujoco.MjModel:
    """Compiles the biped alone (with its plain floor) with the leg masses scaled by
    ``leg_mass_scale``."""
    spec = load_biped_spec()
    if leg_mass_scale != 1.0:
        scale_leg_mass(spec, leg_mass_scale)
    return spec.compile()


def load_variant(name: str) -> mujoco.MjModel:
    """Compiles a named variant of ``MODEL_VARIANTS`` ("light", "nominal", "heavy")."""
    if name not in MODEL_VARIANTS:
        raise ValueError(f"unknown model '{name}'; choose from {', '.join(MODEL_VARIANTS)}")
    return load_biped(MODEL_VARIANTS[name])


def robot_mass(model: mujoco.MjModel) -> float:
    """Total mass of the robot (subtree of the root body), kg."""
    return float(model.body_subtreemass[model.body(ROOT_BODY).id])


def leg_mass(model: mujoco.MjModel) -> float:
    """Total mass of both legs, kg."""
    return float(sum(model.body(name).mass[0] for name in LEG_BODIES))


def leg_mass_fraction(model: mujoco.MjModel) -> float:
    """Mass of both legs divided by the robot's total mass."""
    return leg_mass(model) / robot_mass(model)
