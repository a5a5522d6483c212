"""Read-only kinematic and dynamic queries on a biped's MjModel/MjData, names resolved once to ids.

The controller reads the plant's ``MjData`` after the plant has run the position and velocity stages
(``mj_step1``): Jacobians, the inertia matrix and bias forces are computed here from that state;
nothing here steps or writes the simulation state.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

SIDES = ("l", "r")
_LEG_JOINTS = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ankle_pitch", "ankle_roll")


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    idx = mujoco.mj_name2id(model, obj, name)
    if idx < 0:
        raise ValueError(f"model has no {obj.name.removeprefix('mjOBJ_').lower()} named '{name}'")
    return idx


@dataclasses.dataclass(frozen=True)
class FootIds:
    body: int
    site: int
    corner_geoms: tuple[int, ...]
    corners_local: np.ndarray  # (4, 3) contact points in the sole-site frame, m


class RobotModel:
    """Ids, limits and per-tick queries of the biped.

    Args:
      model: compiled model (robot alone or composed scene).
      prefix: name prefix of the robot's elements in ``model`` (e.g. ``"biped/"`` after attachment).
    """

    def __init__(self, model: mujoco.MjModel, prefix: str = ""):
        self.model = model
        self.prefix = prefix
        obj = mujoco.mjtObj
        self.root_body = _id(model, obj.mjOBJ_BODY, prefix + "pelvis")
        self.torso_body = _id(model, obj.mjOBJ_BODY, prefix + "torso")
        self.torso_site = _id(model, obj.mjOBJ_SITE, prefix + "torso")
        self.feet = {side: self._foot(side) for side in SIDES}
        self._corner_range = {}
        for side, foot in self.feet.items():
            ids = sorted(foot.corner_geoms)
            if ids != list(range(ids[0], ids[0] + len(ids))):
                raise ValueError(f"corner geoms of foot '{side}' must be consecutive in the model")
            self._corner_range[side] = (ids[0], ids[-1])
        self.joint_names = tuple(f"{s}_{j}" for s in SIDES for j in _LEG_JOINTS)
        self.actuators = np.array(
            [_id(model, obj.mjOBJ_ACTUATOR, prefix + n) for n in self.joint_names]
        )
        joints = model.actuator_trnid[self.actuators, 0]
        self.act_dofs = model.jnt_dofadr[joints].copy()
        self.act_qpos = model.jnt_qposadr[joints].copy()
        # Contiguous index ranges read as slices (much cheaper than fancy indexing every tick).
        self._qpos_idx = _as_slice(self.act_qpos)
        self._qvel_idx = _as_slice(self.act_dofs)
        self.tau_lo = model.actuator_ctrlrange[self.actuators, 0].copy()
        self.tau_hi = model.actuator_ctrlrange[self.actuators, 1].copy()
        self.mass = float(model.body_subtreemass[self.root_body])
        self.nv = model.nv
        # Work buffers.
        self._mass = np.zeros((model.nv, model.nv))

    def _foot(self, side: str) -> FootIds:
        m, obj = self.model, mujoco.mjtObj
        body = _id(m, obj.mjOBJ_BODY, f"{self.prefix}{side}_foot")
        site = _id(m, obj.mjOBJ_SITE, f"{self.prefix}{side}_foot")
        geoms = tuple(_id(m, obj.mjOBJ_GEOM, f"{self.prefix}{side}_foot_c{i}") for i in range(4))
        site_pos = m.site_pos[site]
        site_rot = np.zeros(9)
        mujoco.mju_quat2Mat(site_rot, m.site_quat[site])
        corners = []
        for g in geoms:
            lowest = m.geom_pos[g] - np.array(
                [0.0, 0.0, m.geom_size[g, 0]]
            )  # sphere bottom, body frame
            corners.append(site_rot.reshape(3, 3).T @ (lowest - site_pos))
        return FootIds(body, site, geoms, np.array(corners))

    # --- dynamics -----------------------------------------------------------------------------
    def mass_matrix(self, data: mujoco.MjData) -> np.ndarray:
        """Dense joint-space inertia (nv, nv); valid after the position stage."""
        mujoco.mj_fullM(self.model, data, self._mass)
        return self._mass

    @staticmethod
    def bias(data: mujoco.MjData) -> np.ndarray:
        """``qfrc_bias - qfrc_passive`` (nv,): what actuators and contacts must balance at rest."""
        return data.qfrc_bias - data.qfrc_passive

    # --- frames ---------------------------------------------------------------------------------
    def site_jacobian(
        self, data: mujoco.MjData, site: int, out: np.ndarray | None = None
    ) -> np.ndarray:
        """(6, nv) [translational; rotational] Jacobian of a site (written into ``out`` if
        given)."""
        out = np.zeros((6, self.nv)) if out is None else out
        mujoco.mj_jacSite(self.model, data, out[:3], out[3:], site)
        return out

    def com_jacobian(self, data: mujoco.MjData, out: np.ndarray | None = None) -> np.ndarray:
        """(3, nv) Jacobian of the whole-robot COM."""
        out = np.zeros((3, self.nv)) if out is None else out
        mujoco.mj_jacSubtreeCom(self.model, data, out, self.root_body)
        return out

    def com_position(self, data: mujoco.MjData) -> np.ndarray:
        """Whole-robot COM position (3,), a copy."""
        return data.subtree_com[self.root_body].copy()

    def com(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Whole-robot COM position and velocity (3,), (3,); the velocity needs
        ``mj_subtreeVel``."""
        return self.com_position(data), data.subtree_linvel[self.root_body].copy()

    def foot_pose(self, data: mujoco.MjData, side: str) -> tuple[np.ndarray, np.ndarray]:
        """Sole-centre position (3,) and rotation matrix (3, 3) of a foot."""
        site = self.feet[side].site
        return data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()

    def in_contact(self, data: mujoco.MjData, side: str) -> bool:
        """True if any corner of the foot touches something (penetration or within margin)."""
        n = data.ncon
        if n == 0:
            return False
        contact = data.contact
        lo, hi = self._corner_range[side]
        # A handful of contacts: a Python loop over the lists beats numpy's per-call cost (~3 vs ~20
        # us).
        for (g1, g2), dist in zip(contact.geom[:n].tolist(), contact.dist[:n].tolist()):
            if dist <= 1e-4 and (lo <= g1 <= hi or lo <= g2 <= hi):
                return True
        return False

    def joint_positions(self, data: mujoco.MjData) -> np.ndarray:
        """Actuated joint angles in actuator order (a view when they are contiguous)."""
        return data.qpos[self._qpos_idx]

    def joint_velocities(self, data: mujoco.MjData) -> np.ndarray:
        return data.qvel[self._qvel_idx]


def _as_slice(idx: np.ndarray):
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx
