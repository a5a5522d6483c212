"""The whole state an audited decision saw (testbed.study.commit_audit.audited_state) as features
for a regression of the model's per-state error (testbed.stats.state_error).

Frame: the stance foot at the origin, axes along the pelvis's heading (its yaw) and to its left.
Mirror: a state on the right foot is reflected in the sagittal plane and its legs swapped, so
every state reads as one on the left foot (lateral components, roll and yaw angles and rates, and
the legs' yaw and roll joints change sign). What the features are, in order (`NAMES`):

- the sample: COM minus stance foot (forward, lateral), COM velocity (forward, lateral), the time
  into single support;
- the pelvis: height, roll, pitch, linear velocity (forward, lateral, vertical), angular velocity
  (roll, pitch, yaw rates, in the pelvis frame);
- the joints: angle and rate of each of the stance leg's six joints, then the swing leg's;
- the swing foot relative to the stance foot (forward, lateral, vertical);
- the disk's outward normal at the model's predicted next COM, in the same frame (forward,
  lateral), and ``h_k``.

The error of ``h`` is the position error projected on that normal, so `design` also gives each
state feature times each component of the normal.
"""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

LEG = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")
MIRRORED = ("hip_yaw", "hip_roll", "ankle_roll")  # joints whose sign flips in the mirror
NAMES = (
    *("com_fwd", "com_lat", "comvel_fwd", "comvel_lat", "elapsed"),
    *("pelvis_z", "roll", "pitch", "vel_fwd", "vel_lat", "vel_z", "rate_roll", "rate_pitch"),
    "rate_yaw",
    *(f"stance_{j}" for j in LEG),
    *(f"stance_{j}_rate" for j in LEG),
    *(f"swing_{j}" for j in LEG),
    *(f"swing_{j}_rate" for j in LEG),
    *("swing_fwd", "swing_lat", "swing_z"),
    *("normal_fwd", "normal_lat", "h_k"),
)
STATE_PART = NAMES.index("normal_fwd")  # the features multiplied by the normal in `design`


class StateFeatures:
    """Features of audited states for one robot model (its joint layout and foot sites)."""

    def __init__(self, model: mujoco.MjModel):
        self.model, self.data = model, mujoco.MjData(model)
        self.qpos = {s: [model.joint(f"{s}_{j}").qposadr[0] for j in LEG] for s in "lr"}
        self.dof = {s: [model.joint(f"{s}_{j}").dofadr[0] for j in LEG] for s in "lr"}
        self.sign = np.array([-1.0 if j in MIRRORED else 1.0 for j in LEG])
        self.foot = {s: model.site(f"{s}_foot").id for s in "lr"}

    def __call__(self, state: dict, center, predicted_com, h_k: float) -> np.ndarray:
        """The `NAMES` features of one ``state`` (an audit entry's), with the disk's ``center``
        and the model's predicted next COM (both (x, y), m)."""
        d = self.data
        d.qpos[:], d.qvel[:] = state["qpos"], state["qvel"]
        mujoco.mj_kinematics(self.model, d)
        s = state["sample"]
        stance = np.asarray(s["stance"], dtype=float)
        feet = {k: d.site_xpos[i, :2] for k, i in self.foot.items()}
        side = min(feet, key=lambda k: np.linalg.norm(feet[k] - stance))  # the stance foot
        swing = "r" if side == "l" else "l"
        m = -1.0 if side == "r" else 1.0  # the mirror's sign of lateral components
        quat = np.asarray(state["qpos"][3:7], dtype=float)
        yaw, pitch, roll = Rotation.from_quat(quat, scalar_first=True).as_euler("ZYX")
        c, sn = np.cos(yaw), np.sin(yaw)

        def plane(v):  # world (x, y) -> (forward, lateral), mirrored
            v = np.asarray(v, dtype=float)
            return np.array([c * v[0] + sn * v[1], m * (-sn * v[0] + c * v[1])])

        qv = np.asarray(state["qvel"], dtype=float)
        qp = np.asarray(state["qpos"], dtype=float)
        joint_sign = self.sign if side == "r" else np.ones(len(LEG))
        swing_foot = d.site_xpos[self.foot[swing]] - d.site_xpos[self.foot[side]]
        normal = np.asarray(predicted_com, dtype=float) - np.asarray(center, dtype=float)
        normal = normal / np.linalg.norm(normal)
        return np.concatenate(
            [
                plane(np.asarray(s["com"]) - stance),
                plane(s["com_vel"]),
                [s["elapsed"], qp[2], m * roll, pitch],
                plane(qv[:2]),
                [qv[2], m * qv[3], qv[4], m * qv[5]],
                joint_sign * qp[self.qpos[side]],
                joint_sign * qv[self.dof[side]],
                joint_sign * qp[self.qpos[swing]],
                joint_sign * qv[self.dof[swing]],
                plane(swing_foot[:2]),
                [swing_foot[2]],
                plane(normal),
                [h_k],
            ]
        )


def design(features: np.ndarray) -> np.ndarray:
    """(M, F) features -> the regression's columns: the features, and the state part times each
    component of the normal (the position error's projection on it)."""
    f = np.asarray(features, dtype=float)
    state = f[:, :STATE_PART]
    n_fwd, n_lat = f[:, STATE_PART : STATE_PART + 1], f[:, STATE_PART + 1 : STATE_PART + 2]
    return np.hstack([f, state * n_fwd, state * n_lat])
