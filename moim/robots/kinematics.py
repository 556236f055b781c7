"""Forward kinematics on the host (MuJoCo C): joint angles -> site positions."""

from __future__ import annotations

import mujoco
import numpy as np

from moim.robots.registry import SITE_ROLES, RobotSpec


class Kinematics:
    """FK for one robot; ids resolved once. Positions [m] in the robot base (= world) frame."""

    def __init__(self, spec: RobotSpec, role: str = "robot"):
        self.spec = spec
        self.model = spec.load_model(role)
        self.data = mujoco.MjData(self.model)
        self.qpos_adr = np.array(
            [self.model.jnt_qposadr[self.model.joint(j).id] for j in spec.joints], dtype=int
        )
        self.site_ids = np.array([self.model.site(spec.sites[r]).id for r in SITE_ROLES], dtype=int)
        self.link_body_ids = np.array([self.model.body(b).id for b in spec.link_bodies], dtype=int)

    def sites(self, qpos: np.ndarray) -> np.ndarray:
        """(T, J) [rad] -> (T, 4, 3) [m] positions of the shoulder, elbow, wrist, ee sites."""
        qpos = np.atleast_2d(np.asarray(qpos, np.float64))
        out = np.empty((qpos.shape[0], len(self.site_ids), 3))
        for t, q in enumerate(qpos):
            self.data.qpos[self.qpos_adr[: q.shape[0]]] = q
            mujoco.mj_kinematics(self.model, self.data)
            out[t] = self.data.site_xpos[self.site_ids]
        return out

    def links(self, qpos: np.ndarray) -> np.ndarray:
        """(T, J) [rad] -> (T, 7, 3) [m] origins of the link bodies (joint centres)."""
        qpos = np.atleast_2d(np.asarray(qpos, np.float64))
        out = np.empty((qpos.shape[0], len(self.link_body_ids), 3))
        for t, q in enumerate(qpos):
            self.data.qpos[self.qpos_adr[: q.shape[0]]] = q
            mujoco.mj_kinematics(self.model, self.data)
            out[t] = self.data.xpos[self.link_body_ids]
        return out
