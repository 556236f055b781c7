"""Improved mode's IK with mink: the whole arm, joint position and velocity limits.

Per frame, warm-started from the previous frame's solution:

* :class:`moim.retarget.tasks.PositionTask` (a mink task) on the ``wrist`` site (joint 6 centre), cost
  ``ik.wrist_cost``, and on the ``elbow`` site (joint 4 centre), cost ``ik.elbow_cost``. With
  the targets at the robot's own link lengths both are reachable together whenever the joint
  limits allow, and elbow + wrist fix joints 1-4 (the arm's swivel plane included);
* :class:`moim.retarget.tasks.NullSpacePostureTask` toward 0 (``ik.posture_cost``), acting
  only in the (damped) null space of the elbow + wrist tasks: the redundant wrist joints 5-7
  stay at 0, so the flange continues the forearm, and near the shoulder singularity or a
  straight elbow joints 1 and 3 are kept centred instead of drifting into a limit, with no
  bias on the tasks elsewhere;
* Levenberg-Marquardt damping ``ik.damping`` (each step is pulled toward the current pose,
  i.e. toward the previous frame's solution, with no bias once converged);
* :class:`mink.ConfigurationLimit` (joint position limits) and
  :class:`moim.retarget.limits.FrameVelocityLimit` (``|q[t] - q[t-1]| <= v_max * dt``, the
  control period ``dt``), so neither limit can be violated and no frame-to-frame jump
  (elbow flip) larger than ``v_max * dt`` can happen.

Up to ``ik.max_iters`` QP iterations per frame, stopping when the wrist and the elbow are
within ``ik.tol_m`` or the step is below ``ik.step_tol_rad``. Frame 0 is solved from several fixed
seed poses (no velocity limit) and the best is kept: lowest task cost, then smallest
``|q|`` (which picks one of the two mirror elbow branches deterministically).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import mink
import numpy as np

from moim.retarget.ik_faithful import PointIK
from moim.retarget.limits import FrameVelocityLimit
from moim.retarget.tasks import NullSpacePostureTask, PositionTask
from moim.robots import RobotSpec

# Frame-0 seeds: (q1, q2, q4) combinations, other joints 0 [rad].
SEEDS = np.array(
    [
        [q1, q2, 0.0, q4, 0.0, 0.0, 0.0]
        for q1, q2, q4 in itertools.product((0.0, 1.57, -1.57), (0.8, -0.8), (1.2, -1.2))
    ]
)


@dataclass
class PathSolution:
    """IK along a path: joint angles (T, 7) [rad] and QP iterations per frame (T,)."""

    q: np.ndarray
    iterations: np.ndarray


class ArmIK:
    """Elbow + wrist IK of one robot (positions [m] in the robot base frame)."""

    def __init__(self, spec: RobotSpec, ik: dict, control_dt: float):
        self.model = spec.load_model("robot")
        self.configuration = mink.Configuration(self.model)
        self.ik = ik
        lm = ik["task_lm_damping"]
        self.wrist = PositionTask(self.model, spec.sites["wrist"], "site", ik["wrist_cost"], lm)
        self.elbow = PositionTask(self.model, spec.sites["elbow"], "site", ik["elbow_cost"], lm)
        self.posture = NullSpacePostureTask(
            self.model, ik["posture_cost"], [self.wrist, self.elbow], ik["posture_singular_damping"]
        )
        self.tasks = [self.wrist, self.elbow, self.posture]
        self._qmax = np.abs(spec.joint_limits).min(axis=1)
        self.window = FrameVelocityLimit(spec.velocity_limits, control_dt)
        self.limits = [mink.ConfigurationLimit(self.model), self.window]
        self._wrist_pos = lambda: self.wrist.position(self.configuration)
        self._elbow_pos = lambda: self.elbow.position(self.configuration)

    def _cost(self, wrist_target: np.ndarray, elbow_target: np.ndarray) -> float:
        ew = np.sum((self._wrist_pos() - wrist_target) ** 2)
        ee = np.sum((self._elbow_pos() - elbow_target) ** 2)
        return float(self.ik["wrist_cost"] * ew + self.ik["elbow_cost"] * ee)

    def solve_frame(
        self,
        q0: np.ndarray,
        wrist_target: np.ndarray,
        elbow_target: np.ndarray,
        q_prev: np.ndarray | None,
        max_iters: int,
    ) -> tuple[np.ndarray, int]:
        """Iterate from ``q0``; ``q_prev`` (or None) is the previous frame for the velocity limit."""
        cfg, ik = self.configuration, self.ik
        cfg.update(q0)
        self.wrist.set_target(wrist_target)
        self.elbow.set_target(elbow_target)
        self.window.set_previous(q_prev)
        it = 0
        while it < max_iters:
            v = mink.solve_ik(
                cfg, self.tasks, 1.0, ik["solver"], damping=ik["damping"], limits=self.limits
            )
            cfg.integrate_inplace(v, 1.0)
            it += 1
            err = max(
                np.linalg.norm(self._wrist_pos() - wrist_target),
                np.linalg.norm(self._elbow_pos() - elbow_target),
            )
            if err < ik["tol_m"] or np.abs(v).max() < ik["step_tol_rad"]:
                break
        return cfg.q.copy(), it

    def solve_first(
        self, wrist_target: np.ndarray, elbow_target: np.ndarray
    ) -> tuple[np.ndarray, int]:
        """Frame 0 from every seed in :data:`SEEDS`.

        Among the solutions whose task cost is within ``first_frame_cost_tol`` of the lowest
        (both mirror elbow branches reach the same targets), keep the one farthest inside the
        joint limits (smallest ``sum (q / q_limit)^2``).
        """
        sols, total = [], 0
        for seed in SEEDS:
            q, it = self.solve_frame(
                seed, wrist_target, elbow_target, None, self.ik["first_frame_iters"]
            )
            total += it
            sols.append((self._cost(wrist_target, elbow_target), q))
        best_cost = min(c for c, _ in sols)
        near = [q for c, q in sols if c <= best_cost + self.ik["first_frame_cost_tol"]]
        return min(near, key=lambda q: float(np.sum((q / self._qmax) ** 2))), total

    def solve_path(
        self, wrist: np.ndarray, elbow: np.ndarray, velocity_limits: bool
    ) -> PathSolution:
        """IK along (T, 3) wrist and elbow targets [m], warm-started frame to frame."""
        n = wrist.shape[0]
        q = np.zeros((n, self.model.nq))
        iters = np.zeros(n, dtype=int)
        q[0], iters[0] = self.solve_first(wrist[0], elbow[0])
        for t in range(1, n):
            prev = q[t - 1] if velocity_limits else None
            q[t], iters[t] = self.solve_frame(
                q[t - 1], wrist[t], elbow[t], prev, self.ik["max_iters"]
            )
        self.window.set_previous(None)
        return PathSolution(q, iters)


def reachable_frames(
    spec: RobotSpec,
    wrist: np.ndarray,
    q_tracked: np.ndarray,
    check: np.ndarray,
    *,
    tol: float,
    seeds: int,
    iters: int,
    solver: str,
) -> np.ndarray:
    """Which wrist targets (T, 3) [m] some joint-limited pose reaches within ``tol`` [m].

    Frames with ``check`` false are taken as reachable (the tracking IK already reached
    them). Checked frames: first the exact necessary condition on the shoulder-wrist
    distance (``|q4| <= limit`` bounds how far the elbow can fold), then a wrist-only IK with
    position limits only, from the tracked pose and up to ``seeds`` seed poses.
    """
    lengths = spec.link_lengths
    s = np.array([0.0, 0.0, lengths["base_to_shoulder"]])
    a, b = lengths["upper_arm"], lengths["forearm"]
    q4max = float(np.min(np.abs(spec.joint_limits[3])))
    d_min = np.sqrt(a * a + b * b + 2 * a * b * np.cos(q4max))
    ok = np.ones(wrist.shape[0], dtype=bool)
    idx = np.nonzero(check)[0]
    if idx.size == 0:
        return ok
    pik = PointIK(spec, spec.sites["wrist"], "site", damping=1e-3, solver=solver)
    for t in idx:
        if np.linalg.norm(wrist[t] - s) < d_min - 1e-9:
            ok[t] = False
            continue
        starts = [q_tracked[t], *SEEDS[:seeds]]
        ok[t] = any(pik.solve(q0, wrist[t], iters, tol)[1] <= tol for q0 in starts)
    return ok
