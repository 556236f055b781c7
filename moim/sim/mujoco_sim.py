"""MuJoCo C (not MJX): the robot's MJCF with its meshes, self-collisions and joint-limit
constraints, the same position servos, stepped at ``physics_dt`` (1 kHz by default; the MJX
training model has no contacts or limit constraints and steps at 4 ms)."""

from __future__ import annotations

import numpy as np

from moim.sim.base import Simulator


class MujocoSim(Simulator):
    """One arm (:class:`moim.sim.base.Simulator`); :mod:`moim.sim.rollout` drives it."""

    name = "mujoco"

    def _build(self) -> None:
        import mujoco

        spec = self.spec
        self._mj = mujoco
        self.model = spec.load_model("robot")
        self.model.opt.timestep = self.physics_dt
        m = self.model
        self._qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in spec.joints])
        self._dadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in spec.joints])
        self._act = np.array([m.actuator(a).id for a in spec.actuators])
        # position servos: force = kp (ctrl - q) - kv dq -> gainprm[0] = kp, biasprm = (0, -kp, -kv)
        m.actuator_gainprm[self._act, 0] *= self.kp_factor
        m.actuator_biasprm[self._act, 1] *= self.kp_factor
        m.actuator_biasprm[self._act, 2] *= self.kv_factor
        self.torque_limit = np.abs(m.actuator_forcerange[self._act]).max(axis=1)
        self.data = mujoco.MjData(m)

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Joints at q [rad] moving at dq [rad/s], servos holding q."""
        self._mj.mj_resetData(self.model, self.data)
        self.data.qpos[self._qadr] = q
        self.data.qvel[self._dadr] = dq
        self.data.ctrl[self._act] = q
        self._mj.mj_forward(self.model, self.data)

    def step(self, target: np.ndarray) -> None:
        """One physics step with servo targets (J,) [rad]."""
        self.data.ctrl[self._act] = target
        self._mj.mj_step(self.model, self.data)

    def joints(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles [rad] and velocities [rad/s] now."""
        return self.data.qpos[self._qadr].copy(), self.data.qvel[self._dadr].copy()

    def torque(self) -> np.ndarray:
        """Servo torques [N m] of the last step."""
        return self.data.actuator_force[self._act].copy()
