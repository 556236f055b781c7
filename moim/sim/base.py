"""What :mod:`moim.sim.rollout` needs of a simulator: one arm, stepped at the physics rate."""

from __future__ import annotations

import numpy as np

from moim.robots.registry import RobotSpec


class Simulator:
    """One arm with position servos. Angles [rad], velocities [rad/s], torques [N m].

    ``kp_factor`` and ``kv_factor`` (J,) scale the servos' stiffness and damping (actuator
    gain errors; 1 = as trained)."""

    name = "simulator"

    def __init__(
        self,
        spec: RobotSpec,
        physics_dt: float,
        kp_factor: np.ndarray | None = None,
        kv_factor: np.ndarray | None = None,
    ):
        j = spec.num_joints
        self.spec = spec
        self.physics_dt = float(physics_dt)
        self.kp_factor = np.ones(j) if kp_factor is None else np.asarray(kp_factor, float)
        self.kv_factor = np.ones(j) if kv_factor is None else np.asarray(kv_factor, float)
        self.torque_limit = np.asarray(spec.torque_limits, float)
        self._build()

    def _build(self) -> None:
        """The simulator's own setup (after the fields above are set)."""

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Joints at q moving at dq, servos holding q."""
        raise NotImplementedError

    def step(self, target: np.ndarray) -> None:
        """One physics step with servo targets (J,)."""
        raise NotImplementedError

    def joints(self) -> tuple[np.ndarray, np.ndarray]:
        """Joint angles and velocities now."""
        raise NotImplementedError

    def torque(self) -> np.ndarray:
        """Servo torques of the last step."""
        raise NotImplementedError

    def close(self) -> None:
        """Free what the simulator holds (a PyBullet server)."""
