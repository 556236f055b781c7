"""Improved mode's IK with mink: the whole arm, joint position and velocity limits.

Per frame, warm-started from the previous frame's solution:

* :class:`moim.retarget.tasks.PositionTask` (a mink task) on the ``wrist`` site (joint 6 centre), cost
  ``ik.wrist_cost``, and on the ``elbow`` site (joint 4 centre), cost ``ik.elbow_cost``. With
  the targets at the robot's own link lengths both are reachable together whenever the joint
  limits allow, and elbow + wrist fix joints 1-4 (the arm's swivel plane included);
* :class:`moim.retarget.tasks.NullSpacePostureTask` toward the middle of each joint's range
  (``ik.posture_cost``; 0 on the iiwa, whose ranges are symmetric), acting only in the
  (damped) null space of the elbow + wrist tasks: the redundant wrist joints 5-7 stay at
  their centres (on the iiwa 0, so the flange continues the forearm), and near the shoulder
  singularity or a straight elbow joints 1 and 3 are kept centred instead of drifting into a
  limit, with no bias on the tasks elsewhere;
* Levenberg-Marquardt damping ``ik.damping`` (each step is pulled toward the current pose,
  i.e. toward the previous frame's solution, with no bias once converged);
* :class:`mink.ConfigurationLimit` (joint position limits) and
  :class:`moim.retarget.limits.FrameVelocityLimit` (``|q[t] - q[t-1]| <= v_max * dt``, the
  control period ``dt``), so neither limit can be violated and no frame-to-frame jump
  (elbow flip) larger than ``v_max * dt`` can happen.

Up to ``ik.max_iters`` QP iterations per frame, stopping when the wrist and the elbow are
within ``ik.tol_m`` or the step is below ``ik.step_tol_rad``. Frame 0 is solved from several fixed
seed poses (no velocity limit) and the best is kept: lowest task cost, then farthest inside
the joint limits (which picks one of the two mirror elbow branches deterministically).

Nothing here assumes the iiwa's symmetric joint ranges: seeds are clipped into the robot's
limits, "inside the limits" is measured from each range's centre, and the reachability test
takes the arm's shortest shoulder-wrist distance from its own forward kinematics.

An elbow that bends both ways (the iiwa: joint 4 in +-120 deg) passes through the straight
arm onto the mirrored elbow branch by itself. One that bends one way only (the Panda: joint 4
in [-pi, 0]) stops on the straight arm when the motion bends it again on the other side; the
tracking then restarts on the mirrored branch and moves there at the speed limits
(``ik.branch_restart_tol_m``, :meth:`ArmIK.solve_path`); with the automatic time scale the
source holds still meanwhile (:func:`moim.retarget.timing.warped_time_grid`).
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
from moim.robots.kinematics import Kinematics

# Frame-0 seeds: (q1, q2, q4) combinations, other joints 0 [rad]; each robot clips them into
# its joint limits (:func:`seeds_for`).
SEEDS = np.array(
    [
        [q1, q2, 0.0, q4, 0.0, 0.0, 0.0]
        for q1, q2, q4 in itertools.product((0.0, 1.57, -1.57), (0.8, -0.8), (1.2, -1.2))
    ]
)


# Seeds keep this far inside the joint limits [rad] (a seed on a limit has no room to move).
SEED_MARGIN = 0.05


def _inner_limits(spec: RobotSpec) -> tuple[np.ndarray, np.ndarray]:
    """(J,) lower and upper joint limits [rad] less :data:`SEED_MARGIN`, for start poses."""
    return spec.joint_limits[:, 0] + SEED_MARGIN, spec.joint_limits[:, 1] - SEED_MARGIN


def seeds_for(spec: RobotSpec) -> np.ndarray:
    """:data:`SEEDS` clipped into ``spec``'s joint limits (less :data:`SEED_MARGIN`), repeats
    dropped; on the iiwa all seeds lie inside and are unchanged."""
    clipped = np.clip(SEEDS, *_inner_limits(spec))
    _, first = np.unique(clipped, axis=0, return_index=True)
    return clipped[np.sort(first)]


def limit_centre_and_half_range(spec: RobotSpec) -> tuple[np.ndarray, np.ndarray]:
    """(J,) middle of each joint's range and half its width [rad]."""
    lo, hi = spec.joint_limits[:, 0], spec.joint_limits[:, 1]
    return (lo + hi) / 2, (hi - lo) / 2


def shortest_shoulder_wrist(spec: RobotSpec, samples: int = 721) -> float:
    """The least shoulder-wrist site distance [m] the arm can take: joint 4 over its range,
    the other joints at their range centres (with axes 1-3 through the shoulder site and the
    wrist site on axis 5, as on the iiwa and the Panda, only joint 4 changes the distance)."""
    centre, _ = limit_centre_and_half_range(spec)
    q = np.tile(centre, (samples, 1))
    q[:, 3] = np.linspace(spec.joint_limits[3, 0], spec.joint_limits[3, 1], samples)
    sites = Kinematics(spec).sites(q)
    return float(np.linalg.norm(sites[:, 2] - sites[:, 0], axis=1).min())


def one_sided_elbow(spec: RobotSpec) -> bool:
    """True when joint 4's range lies on one side of 0 (the elbow bends one way only)."""
    lo, hi = spec.joint_limits[3]
    return not (lo < 0.0 < hi)


def mirrored_branches(spec: RobotSpec, q: np.ndarray, bend: float = 0.3) -> list[np.ndarray]:
    """Starts on the other elbow branch of pose ``q`` for a one-sided elbow [rad].

    The elbow's bend plane turned by pi about the upper arm: joint 3 + pi, or, the same
    shoulder orientation written the other way, joint 1 + pi with joint 2 negated. Joint 4 is
    bent ``bend`` rad into its range so that the IK can leave the straight arm; all is clipped
    into the joint limits (less :data:`SEED_MARGIN`).
    """
    lo, hi = _inner_limits(spec)
    bends_negative = spec.joint_limits[3, 1] <= 0.0
    a, b = q.copy(), q.copy()
    a[2] += -np.pi if a[2] > 0 else np.pi
    b[0] += -np.pi if b[0] > 0 else np.pi
    b[1] = -b[1]
    out = []
    for c in (a, b):
        c[3] = min(c[3], hi[3] - bend) if bends_negative else max(c[3], lo[3] + bend)
        out.append(np.clip(c, lo, hi))
    return out


@dataclass
class PathSolution:
    """IK along a path: joint angles (T, 7) [rad], QP iterations per frame (T,), and the
    frames where a one-sided elbow restarted on its mirrored branch (see
    :meth:`ArmIK.solve_path`)."""

    q: np.ndarray
    iterations: np.ndarray
    restarts: np.ndarray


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
        self._centre, self._half_range = limit_centre_and_half_range(spec)
        self.posture.set_target(self._centre)
        self.tasks = [self.wrist, self.elbow, self.posture]
        self.seeds = seeds_for(spec)
        self.spec = spec
        self.restarts_enabled = one_sided_elbow(spec) and ik["branch_restart_tol_m"] > 0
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
        """Frame 0 from every seed of :func:`seeds_for`.

        Among the solutions whose task cost is within ``first_frame_cost_tol`` of the lowest
        (both mirror elbow branches reach the same targets), keep the one farthest inside the
        joint limits (smallest ``sum ((q - centre) / half_range)^2``).
        """
        sols, total = [], 0
        for seed in self.seeds:
            q, it = self.solve_frame(
                seed, wrist_target, elbow_target, None, self.ik["first_frame_iters"]
            )
            total += it
            sols.append((self._cost(wrist_target, elbow_target), q))
        best_cost = min(c for c, _ in sols)
        near = [q for c, q in sols if c <= best_cost + self.ik["first_frame_cost_tol"]]
        inside = lambda q: float(np.sum(((q - self._centre) / self._half_range) ** 2))  # noqa: E731
        return min(near, key=inside), total

    def _restart(
        self, q_prev: np.ndarray, wrist_target: np.ndarray, elbow_target: np.ndarray
    ) -> tuple[np.ndarray | None, int]:
        """A pose on the mirrored elbow branches of ``q_prev`` (no velocity limit) that reaches
        the wrist within ``branch_restart_tol_m``, the quickest to move to at the joint speed
        limits; None when there is none."""
        best, best_time, total = None, np.inf, 0
        for start in mirrored_branches(self.spec, q_prev):
            q, it = self.solve_frame(
                start, wrist_target, elbow_target, None, self.ik["first_frame_iters"]
            )
            total += it
            wrist_err = np.linalg.norm(self._wrist_pos() - wrist_target)
            move_time = float(np.max(np.abs(q - q_prev) / self.window.max_step))
            if wrist_err < self.ik["branch_restart_tol_m"] and move_time < best_time:
                best, best_time = q, move_time
        return best, total

    def solve_path(
        self, wrist: np.ndarray, elbow: np.ndarray, velocity_limits: bool
    ) -> PathSolution:
        """IK along (T, 3) wrist and elbow targets [m], warm-started frame to frame.

        A one-sided elbow (:func:`one_sided_elbow`) that misses the wrist by more than
        ``ik.branch_restart_tol_m`` is restarted on its mirrored branches
        (:func:`mirrored_branches`). Without velocity limits it jumps there; with them it
        moves there in joint space at most ``v_max * dt`` per joint and frame, while a
        shadow solution, free of the velocity limit, keeps tracking the targets on the new
        branch, and tracking resumes once the arm has caught up with it.
        """
        n = wrist.shape[0]
        q = np.zeros((n, self.model.nq))
        iters = np.zeros(n, dtype=int)
        restarts: list[int] = []
        q[0], iters[0] = self.solve_first(wrist[0], elbow[0])
        check = self.restarts_enabled
        step_max = self.window.max_step
        shadow = None  # the pose on the new branch the arm is moving to
        for t in range(1, n):
            if shadow is not None:
                shadow, iters[t] = self.solve_frame(
                    shadow, wrist[t], elbow[t], None, self.ik["max_iters"]
                )
            else:
                prev = q[t - 1] if velocity_limits else None
                q[t], iters[t] = self.solve_frame(
                    q[t - 1], wrist[t], elbow[t], prev, self.ik["max_iters"]
                )
                tol = self.ik["branch_restart_tol_m"]
                if check and np.linalg.norm(self._wrist_pos() - wrist[t]) > tol:
                    goal, it = self._restart(q[t - 1], wrist[t], elbow[t])
                    iters[t] += it
                    if goal is not None:
                        restarts.append(t)
                        if velocity_limits:
                            shadow = goal  # moved to from this frame on, below
                        else:
                            q[t] = goal
            if shadow is not None:  # one step toward the new branch at the speed limits
                q[t] = q[t - 1] + np.clip(shadow - q[t - 1], -step_max, step_max)
                if np.abs(shadow - q[t]).max() < 1e-9:
                    shadow = None
        self.window.set_previous(None)
        return PathSolution(q, iters, np.array(restarts, dtype=int))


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
    distance (joint 4's range bounds how far the elbow can fold:
    :func:`shortest_shoulder_wrist`), then a wrist-only IK with position limits only, from
    the tracked pose and up to ``seeds`` seed poses.
    """
    ok = np.ones(wrist.shape[0], dtype=bool)
    idx = np.nonzero(check)[0]
    if idx.size == 0:
        return ok
    s = np.array([0.0, 0.0, spec.link_lengths["base_to_shoulder"]])
    d_min = shortest_shoulder_wrist(spec)
    pik = PointIK(spec, spec.sites["wrist"], "site", damping=1e-3, solver=solver)
    seed_poses = seeds_for(spec)[:seeds]
    for t in idx:
        if np.linalg.norm(wrist[t] - s) < d_min - 1e-9:
            ok[t] = False
            continue
        starts = [q_tracked[t], *seed_poses]
        ok[t] = any(pik.solve(q0, wrist[t], iters, tol)[1] <= tol for q0 in starts)
    return ok
