"""PyBullet, on the study's own model: ``pybullet_data/kuka_iiwa/model.urdf`` (the URDF that
``assets/iiwa_mjcf`` was converted from), fixed base at the origin, its own inertials
(``URDF_USE_INERTIA_FROM_FILE``; PyBullet would otherwise recompute them from the collision
meshes), PyBullet's defaults otherwise (no self-collision, its link damping, no armature).

Servos: PyBullet's ``POSITION_CONTROL`` motor, a velocity constraint solved implicitly each
step with the robot's torque limits as its force bound: the joint's next velocity is
``kp_pb (target - q) / dt + (1 - kd_pb) dq``. A PD torque servo with the MJCF's gains would be
unstable here at 1 kHz (the URDF's wrist has 0.001 kg m^2 and no armature: kv dt / I = 8 > 2),
so the motor's gains are mapped from the MJCF servo (``servo``):

- ``"pd"`` (default): the MJCF servo's law per unit of inertia, kp_pb = kp / I dt^2 and
  kd_pb = kv / I dt, I the joint's own inertia in the MJCF (links and armature, diagonal of
  the mass matrix) at the episode's start pose: each joint answers a target as the servo the
  policy was trained with, without the gravity sag (the motor holds against gravity) or the
  coupling between joints;
- ``"position"``: PyBullet's stiff position servo (velocity gain 1), a first-order lag at
  rate kp / kv (13 1/s on joint 1): the joint's velocity follows its angle error at once.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from moim.errors import InputError
from moim.robots.registry import RobotSpec
from moim.sim.base import Simulator

URDF = "kuka_iiwa/model.urdf"  # in pybullet_data
URDF_JOINTS = tuple(f"lbr_iiwa_joint_{i}" for i in range(1, 8))  # -> joint1..7 of the MJCF
ROBOTS = ("iiwa14",)  # the robots whose URDF this simulates
GRAVITY = -9.81  # [m/s^2] along z
SERVOS = ("pd", "position")


class PybulletSim(Simulator):
    """One iiwa in its own PyBullet server (DIRECT, no GUI); see the module docstring."""

    name = "pybullet"

    def __init__(self, spec: RobotSpec, *args: Any, servo: str = "pd", **kwargs: Any):
        """:class:`moim.sim.base.Simulator`'s arguments, and ``servo`` ("pd" or "position")."""
        if servo not in SERVOS:
            from moim.errors import UnknownNameError

            raise UnknownNameError("PyBullet servo", servo, list(SERVOS))
        if spec.name not in ROBOTS:
            raise InputError(
                spec.folder / "robot.json",
                f"--sim pybullet simulates the study's URDF {URDF}, robot {', '.join(ROBOTS)} "
                f"only, not {spec.name}",
            )
        import pybullet
        import pybullet_data

        super().__init__(spec, *args, **kwargs)
        self._p = pybullet
        self._client = pybullet.connect(pybullet.DIRECT)
        c = self._client
        pybullet.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        pybullet.setGravity(0, 0, GRAVITY, physicsClientId=c)
        pybullet.setTimeStep(self.physics_dt, physicsClientId=c)
        self._body = pybullet.loadURDF(
            URDF,
            [0, 0, 0],
            useFixedBase=True,
            flags=pybullet.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=c,
        )
        names = {
            pybullet.getJointInfo(self._body, i, physicsClientId=c)[1].decode(): i
            for i in range(pybullet.getNumJoints(self._body, physicsClientId=c))
        }
        self._joints = [names[n] for n in URDF_JOINTS]
        import mujoco

        self._mj = mujoco
        self._model = spec.load_model("robot")  # the servos the policy was trained with
        m = self._model
        act = np.array([m.actuator(a).id for a in spec.actuators])
        self._dadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in spec.joints])
        self._qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in spec.joints])
        self.kp = m.actuator_gainprm[act, 0] * self.kp_factor
        self.kv = -m.actuator_biasprm[act, 2] * self.kv_factor
        self.servo = servo
        self.position_gain, self.velocity_gain = self._gains(np.zeros(spec.num_joints))
        self._forces = self.torque_limit.tolist()
        # the URDF's default velocity motors would brake the joints: off
        pybullet.setJointMotorControlArray(
            self._body,
            self._joints,
            pybullet.VELOCITY_CONTROL,
            forces=[0.0] * len(self._joints),
            physicsClientId=c,
        )
        self._target: np.ndarray | None = None
        self._states: list | None = None

    def _gains(self, q: np.ndarray) -> tuple[list[float], list[float]]:
        """The motor's position and velocity gains (see the module docstring) at pose q."""
        dt = self.physics_dt
        if self.servo == "position":
            return (dt * self.kp / self.kv).tolist(), [1.0] * len(self.kp)
        data = self._mj.MjData(self._model)
        data.qpos[self._qadr] = q
        self._mj.mj_forward(self._model, data)
        full = np.zeros((self._model.nv, self._model.nv))
        self._mj.mj_fullM(self._model, data, full)
        inertia = np.diag(full)[self._dadr]
        return (self.kp / inertia * dt * dt).tolist(), (self.kv / inertia * dt).tolist()

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        self.position_gain, self.velocity_gain = self._gains(np.asarray(q, float))
        for j, a, v in zip(self._joints, q, dq, strict=True):
            self._p.resetJointState(self._body, j, float(a), float(v), physicsClientId=self._client)
        self._target = None
        self._states = None

    def step(self, target: np.ndarray) -> None:
        """One physics step with servo targets (J,) [rad] (the motors are set when they change)."""
        if self._target is None or not np.array_equal(target, self._target):
            self._p.setJointMotorControlArray(
                self._body,
                self._joints,
                self._p.POSITION_CONTROL,
                targetPositions=np.asarray(target, float).tolist(),
                targetVelocities=[0.0] * len(self._joints),
                forces=self._forces,
                positionGains=self.position_gain,
                velocityGains=self.velocity_gain,
                physicsClientId=self._client,
            )
            self._target = np.array(target, float)
        self._p.stepSimulation(physicsClientId=self._client)
        self._states = None

    def _read(self) -> list:
        if self._states is None:
            self._states = self._p.getJointStates(
                self._body, self._joints, physicsClientId=self._client
            )
        return self._states

    def joints(self) -> tuple[np.ndarray, np.ndarray]:
        s = self._read()
        return np.array([x[0] for x in s]), np.array([x[1] for x in s])

    def torque(self) -> np.ndarray:
        """Motor torques [N m] of the last step."""
        return np.array([x[3] for x in self._read()])

    def close(self) -> None:
        if self._client is not None:
            self._p.disconnect(physicsClientId=self._client)
            self._client = None
