"""IK tasks that mink does not have in the form needed here."""

from __future__ import annotations

import mink
import mujoco
import numpy as np


class PositionTask(mink.Task):
    r"""Drive one point of the robot (a site or a body origin) to a position, in the world frame.

    Error :math:`e(q) = p(q) - p^*` [m] (world = robot base frame), Jacobian the translational
    frame Jacobian :math:`\partial p / \partial q` (3, nv). Unlike :class:`mink.FrameTask`
    with ``orientation_cost=0``, whose error is the translation part of an SE(3) logarithm
    (which mixes in the frame's orientation error, so joints that only turn the frame --
    the iiwa's 5-7 for the wrist site -- are pushed around), this error is the plain
    Euclidean offset, and only joints that move the point act on it.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        frame: str,
        frame_type: str,
        cost: float,
        lm_damping: float = 0.0,
    ):
        super().__init__(cost=np.full(3, float(cost)), gain=1.0, lm_damping=lm_damping)
        if frame_type not in ("site", "body"):
            raise ValueError(f"frame_type must be 'site' or 'body', got {frame_type!r}")
        self.frame_type = frame_type
        self.frame_id = model.site(frame).id if frame_type == "site" else model.body(frame).id
        self.target = np.zeros(3)
        self._jac = np.zeros((3, model.nv))

    def set_target(self, position: np.ndarray) -> None:
        """Target position (3,) [m], robot base frame."""
        self.target = np.asarray(position, np.float64).copy()

    def position(self, configuration: mink.Configuration) -> np.ndarray:
        """Current position (3,) [m] of the point (a view into MuJoCo data)."""
        data = configuration.data
        return (
            data.site_xpos[self.frame_id] if self.frame_type == "site" else data.xpos[self.frame_id]
        )

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        return self.position(configuration) - self.target

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        m, d = configuration.model, configuration.data
        if self.frame_type == "site":
            mujoco.mj_jacSite(m, d, self._jac, None, self.frame_id)
        else:
            mujoco.mj_jac(m, d, self._jac, None, d.xpos[self.frame_id], self.frame_id)
        return self._jac.copy()


class NullSpacePostureTask(mink.Task):
    r"""Posture toward ``q*`` acting only where the position tasks leave the arm free.

    Error :math:`N (q \ominus q^*)` and Jacobian :math:`N`, with the (damped) null-space
    projector of the stacked position-task Jacobians :math:`J`:

    .. math:: N = I - J^T (J J^T + \lambda^2 I)^{-1} J

    Where :math:`J` has full rank the posture does not bias the tasks; directions whose
    singular value is well below ``singular_damping`` :math:`\lambda` [m/rad] count as free,
    so near the shoulder singularity (iiwa joint 2 ~ 0, joints 1 and 3 turn about the same
    axis) or a straight elbow (joint 3 free) the pose is pulled toward ``q*`` instead of
    drifting into a joint limit. Joints that move no task point (the iiwa's 5-7 for the
    wrist site) are always free and so are held at ``q*``.
    """

    def __init__(
        self, model: mujoco.MjModel, cost: float, tasks: list[PositionTask], singular_damping: float
    ):
        super().__init__(cost=np.full(model.nv, float(cost)), gain=1.0)
        self.tasks = tasks
        self.lam2 = float(singular_damping) ** 2
        self.target_q = np.zeros(model.nq)
        self._eye = np.eye(model.nv)
        self._n: np.ndarray | None = None
        self._n_q: np.ndarray | None = None

    def set_target(self, q: np.ndarray) -> None:
        """Rest posture (nq,) [rad]."""
        self.target_q = np.asarray(q, np.float64).copy()

    def _projector(self, configuration: mink.Configuration) -> np.ndarray:
        q = configuration.q
        if self._n is None or self._n_q is None or not np.array_equal(q, self._n_q):
            j = np.vstack([t.compute_jacobian(configuration) for t in self.tasks])
            jjt = j @ j.T + self.lam2 * np.eye(j.shape[0])
            self._n = self._eye - j.T @ np.linalg.solve(jjt, j)
            self._n_q = q.copy()
        return self._n

    def compute_error(self, configuration: mink.Configuration) -> np.ndarray:
        dq = np.empty(configuration.nv)
        mujoco.mj_differentiatePos(configuration.model, dq, 1.0, self.target_q, configuration.q)
        return self._projector(configuration) @ dq

    def compute_jacobian(self, configuration: mink.Configuration) -> np.ndarray:
        return self._projector(configuration)
