"""The ALIP's velocity: the whole body's angular momentum about the stance pivot, over ``m z0``.

The HLIP takes the COM as a point mass, so its state's velocity is the COM's. The full body's COM
also carries the limbs' angular momentum about it, ``L_c``, which the swing leg changes through the
step; the LIP's acceleration ``lam^2 (c - p)`` leaves that change out. The angular momentum about
the stance pivot ``p`` instead,

    L_p = L_c + m (c - p) x c',

changes only by the moment of gravity about ``p`` while the centre of pressure is at ``p``
(``L_p' = m g (c - p)``, pushes aside), whatever the limbs do; the ALIP (Gong and Grizzle, "Zero
dynamics, pendulum models, and angular momentum in feedback control of bipedal locomotion", 2022)
takes it as the state. With ``v = (L_p,y, -L_p,x) / (m z0)`` in place of the COM velocity the
LIP's flow is unchanged (``c' = v`` and ``v' = lam^2 (c - p)`` for a point mass at ``z0``), so the
step model, the filter and the bound take this ``v`` as they take the COM's; for a point mass at
height ``z0`` moving horizontally it is the COM velocity. `velocity` computes it from the
measured state (MuJoCo's subtree angular momentum matrix about the COM, no simulation step).
"""

from __future__ import annotations

import numpy as np

# `TimingCommit.state`: "com" the COM velocity; "alip" the ALIP's (`velocity`) for the step model,
# the HLIP law and the rescue timing; "alip_model" the ALIP's for the step model only, the law and
# the timing on the COM's; "centroidal" (`centroidal`) for the step model only
STATES = ("com", "alip", "alip_model", "centroidal")


def pivot_velocity(l_com, com, com_vel, pivot, mass: float, z0: float) -> np.ndarray:
    """The ALIP's velocity (2,) m/s from the angular momentum about the COM ``l_com`` (3,)
    kg m^2/s, the COM position and velocity (3,) and the pivot (3,) (module doc)."""
    r = np.asarray(com, dtype=float) - np.asarray(pivot, dtype=float)
    l_p = np.asarray(l_com, dtype=float) + mass * np.cross(r, np.asarray(com_vel, dtype=float))
    return np.array([l_p[1], -l_p[0]]) / (mass * z0)


class AlipMeter:
    """The ALIP's velocity of one robot's measured state (`velocity`).

    Args:
      model: the MuJoCo model.
      root_body: the body whose subtree is the robot.
      mass: the robot's mass, kg.
      z0: the HLIP's COM height, m.
    """

    def __init__(self, model, root_body: int, mass: float, z0: float):
        if not (np.isfinite(z0) and z0 > 0):
            raise ValueError(f"z0 must be positive (m), got {z0}")
        self.model, self.root_body, self.mass, self.z0 = model, root_body, mass, z0
        self._mat = np.zeros((3, model.nv))

    def angular_momentum(self, data) -> np.ndarray:
        """The robot's angular momentum about its COM (3,), kg m^2/s (the kinematics of
        ``data``'s current state, as after ``mj_step1``)."""
        import mujoco  # noqa: PLC0415 (the module's functions import no simulator)

        mujoco.mj_angmomMat(self.model, data, self._mat, self.root_body)
        return self._mat @ data.qvel

    def centroidal(self, data, com_vel) -> np.ndarray:
        """The COM velocity (2,) m/s plus the angular momentum about the COM over ``m z0``,
        ``(L_c,y, -L_c,x) / (m z0)``: the ALIP's velocity without its terms in the COM's height
        and vertical velocity (exactly the ALIP's for a COM at ``z0`` moving horizontally)."""
        l_c = self.angular_momentum(data)
        return np.asarray(com_vel[:2], dtype=float) + np.array([l_c[1], -l_c[0]]) / (
            self.mass * self.z0
        )

    def velocity(self, data, com, com_vel, pivot) -> np.ndarray:
        """The ALIP's velocity (2,) m/s about ``pivot`` (3,) for the measured COM position and
        velocity (3,)."""
        return pivot_velocity(self.angular_momentum(data), com, com_vel, pivot, self.mass, self.z0)
