"""The study's IK (FACTS.md step 5), with mink: one target point, joint limits, warm start.

The study called PyBullet's null-space IK on the wrist target with damping 0.1 and rest
pose = the previous frame's solution. Here: a position task (:class:`moim.retarget.tasks.PositionTask`) on the
point the study drove (``ik.target_frame``, default body ``link7``: PyBullet's end-effector
link index 6), Levenberg-Marquardt damping ``ik.damping``, :class:`mink.ConfigurationLimit`
(the model's joint limits, which the study did not enforce), each frame started from the
previous frame's solution (the minimum-norm damped step then keeps the redundant joints
near that rest pose, as PyBullet's null-space term does), ``ik.max_iters`` QP iterations
at most, stopping once the point is within ``ik.tol_m``.
"""

from __future__ import annotations

import mink
import numpy as np

from moim.errors import ConfigError
from moim.retarget.tasks import PositionTask
from moim.robots import RobotSpec


class PointIK:
    """Position-only IK of one frame of the robot (positions [m] in the robot base frame)."""

    def __init__(
        self,
        spec: RobotSpec,
        frame: str,
        frame_type: str,
        damping: float,
        solver: str,
        rest_cost: float = 0.0,
    ):
        self.model = spec.load_model("robot")
        self.configuration = mink.Configuration(self.model)
        self.task = PositionTask(self.model, frame, frame_type, cost=1.0)
        self.rest = mink.PostureTask(self.model, cost=float(rest_cost)) if rest_cost > 0 else None
        self.tasks = [self.task] if self.rest is None else [self.task, self.rest]
        self.limits = [mink.ConfigurationLimit(self.model)]
        self.damping, self.solver = float(damping), solver
        self.frame, self.frame_type = frame, frame_type
        self._pos = lambda: self.task.position(self.configuration)

    def point(self) -> np.ndarray:
        """Current position (3,) [m] of the driven point."""
        return np.array(self._pos())

    def solve(
        self,
        q0: np.ndarray,
        target: np.ndarray,
        max_iters: int,
        tol: float,
        rest: np.ndarray | None = None,
    ) -> tuple[np.ndarray, float, int]:
        """Iterate from ``q0`` (7,) [rad] toward ``target`` (3,) [m]; returns (q, error [m], iterations).

        ``rest`` (7,) [rad]: target of the rest-pose task (when built with ``rest_cost > 0``).
        """
        cfg = self.configuration
        cfg.update(q0)
        if self.rest is not None:
            self.rest.set_target(q0 if rest is None else rest)
        self.task.set_target(target)
        err = float(np.linalg.norm(self._pos() - target))
        it = 0
        while it < max_iters and err > tol:
            v = mink.solve_ik(
                cfg, self.tasks, 1.0, self.solver, damping=self.damping, limits=self.limits
            )
            cfg.integrate_inplace(v, 1.0)
            err = float(np.linalg.norm(self._pos() - target))
            it += 1
        return cfg.q.copy(), err, it


def solve_point_path(
    ik: PointIK,
    targets: np.ndarray,
    *,
    max_iters: int,
    tol: float,
    first_frame_iters: int,
    start: str = "previous",
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """IK along a path of ``targets`` (N, 3) [m].

    ``start="previous"``: frame 0 from the zero pose, then each frame warm-started from the
    previous solution. ``start="zero"``: every frame from the zero pose with the rest-pose
    task pulling toward the previous solution (what the study's PyBullet calls did: its
    reference robot never moved, so each call began at zero, and ``max_iters`` = 20 is
    PyBullet's default iteration count). Returns ``(q (N, nq) [rad], error (N,) [m],
    iterations (N,))``.
    """
    if start not in ("previous", "zero"):
        raise ConfigError(f"ik.start must be 'previous' or 'zero', got {start!r}")
    n = targets.shape[0]
    q = np.zeros((n, ik.model.nq))
    err = np.zeros(n)
    iters = np.zeros(n, dtype=int)
    prev = np.zeros(ik.model.nq)
    for t in range(n):
        budget = first_frame_iters if t == 0 else max_iters
        q0 = prev if start == "previous" else np.zeros(ik.model.nq)
        prev, err[t], iters[t] = ik.solve(q0, targets[t], budget, tol, rest=prev)
        q[t] = prev
    return q, err, iters
