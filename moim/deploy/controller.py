"""The reference controller: joint angles and velocities in, servo targets out, once per
control period, exactly as the policy saw the world in training (:mod:`moim.envs.imitation`).

    policy = load_policy("exported/")
    ctrl = Controller(policy, q_ref)          # q_ref (T, J) [rad] at policy.control_period
    target = ctrl.reset()                     # put the arm at q_ref[0]; hold this target
    while not ctrl.done:
        target = ctrl.step(q, dq)             # measured (J,) [rad], [rad/s] -> (J,) [rad]

Each :meth:`Controller.step` builds the observation from the measurement, the reference
frames ahead and the robot's site errors (NumPy forward kinematics), runs the ONNX policy,
and turns its action into servo targets for the next reference frame: residual actions add
``scale`` x action to that frame, absolute ones are the angles themselves; the low-pass filter
(on the whole target or on the residual alone) acts as in training. Targets come out clipped
to the servos' range and are meant to be sent at once: the controller adds no delay of its
own (a policy trained with ``action.latency_steps = 1`` expects the world to bring one
control period of delay). No JAX, no MuJoCo.
"""

from __future__ import annotations

import numpy as np

from moim.deploy.policy import DeployedPolicy

_EPS = 1e-8  # std floor of the study's z-score (moim.envs.observation.zscore)
ELBOW, EE = "elbow", "ee"  # the sites whose reference-minus-robot errors are observed


class Controller:
    """One reference, one episode; see the module docstring. ``replay=True`` is the PD
    replay baseline under the same controller: zero residuals (or the reference itself for
    absolute actions) instead of the policy's actions."""

    def __init__(
        self,
        policy: DeployedPolicy,
        q_ref: np.ndarray,
        dq_ref: np.ndarray | None = None,
        replay: bool = False,
    ):
        m = policy.meta
        self.policy = policy
        self.replay = replay
        self.q_ref = np.asarray(q_ref, np.float64)
        dt = policy.control_period
        if self.q_ref.ndim != 2 or self.q_ref.shape[1] != policy.num_joints:
            raise ValueError(f"q_ref must be (T, {policy.num_joints}), got {self.q_ref.shape}")
        if self.q_ref.shape[0] < 2:
            raise ValueError("q_ref needs at least 2 frames")
        self.dq_ref = (
            np.gradient(self.q_ref, dt, axis=0) if dq_ref is None else np.asarray(dq_ref, float)
        )
        if self.dq_ref.shape != self.q_ref.shape:
            raise ValueError(f"dq_ref must be {self.q_ref.shape}, got {self.dq_ref.shape}")
        obs, act, smooth = m["observation"], m["action"], m["smoothing"]
        self._kind = obs["kind"]
        self._future = np.asarray(obs.get("future_frames", [1]), int)
        self._servo_obs = bool(obs.get("servo_target", False))
        self._normalise = obs.get("study_normalise", "none")
        self._na = int(act["size"])
        self._residual = act["kind"] == "residual"
        self._scale = float(act["scale_rad"])
        self._s = float(smooth["factor"])
        self._smooth_residual = smooth["on"] == "residual"
        self._lead = int(m["reference"]["lead_frames"])
        self._lo, self._hi = policy.ctrl_range.T
        # reference sites once, for every frame: (T, 2, 3) elbow, ee [m]
        self._ref_sites = policy.chain.sites(self.q_ref, (ELBOW, EE))
        self.reset()

    @property
    def num_frames(self) -> int:
        return int(self.q_ref.shape[0])

    @property
    def frame(self) -> int:
        """The reference frame the last targets aim at (the frame scored after this step)."""
        return self._frame

    @property
    def done(self) -> bool:
        """The last reference frame has been aimed at."""
        return self._steps > 0 and self._frame >= self.num_frames - 1

    def reset(self, start: int = 0) -> np.ndarray:
        """Start at reference frame ``start``; the servo targets (J,) [rad] to hold while the
        arm is brought to ``q_ref[start]``."""
        if not 0 <= start < self.num_frames - 1:
            raise ValueError(f"start {start} not in [0, {self.num_frames - 1})")
        self._obs_frame = start  # the frame the next observation shows
        self._frame = start  # the frame the last targets aimed at
        self._next = start + self._lead  # the frame the next targets aim at
        self._target = self.q_ref[start].copy()  # smoothed servo targets (unclipped)
        self._prev_q_ref = self.q_ref[start].copy()
        self._last_action = np.zeros(self._na)
        self._prev_q: np.ndarray | None = None
        self._prev_obs_ref = self.q_ref[start].copy()
        self._steps = 0
        return np.clip(self._target, self._lo, self._hi)

    def observation(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """The policy's observation (N,) for measured q (J,) [rad], dq (J,) [rad/s] now."""
        k, t_last = self._obs_frame, self.num_frames - 1
        if self._kind == "study":
            na = self._na
            first = self._steps == 0  # the study's reset observation has zero velocities
            step_ref = np.zeros(na) if first else (self.q_ref[k] - self._prev_obs_ref)[:na]
            step = np.zeros(na) if first else (q - self._prev_q)[:na]
            ee = self.policy.chain.sites(q, (EE,))[0]
            parts = [self.q_ref[k][:na], self.q_ref[k][:na] - q[:na], step_ref - step]
            parts.append(self._ref_sites[k, 1] - ee)
            if self._normalise == "per_part":
                return np.concatenate([_zscore(p) for p in parts]).astype(np.float32)
            obs = np.concatenate(parts)
            return (_zscore(obs) if self._normalise == "whole" else obs).astype(np.float32)
        elbow, ee = self.policy.chain.sites(q, (ELBOW, EE))
        future = self.q_ref[np.minimum(k + self._future, t_last)]
        parts = [
            q,
            dq,
            (future - q).ravel(),
            self.dq_ref[min(k + 1, t_last)],
            self._ref_sites[k, 1] - ee,
            self._ref_sites[k, 0] - elbow,
            self._last_action,
        ]
        if self._servo_obs:
            parts.append(self._target - q)
        return np.concatenate(parts).astype(np.float32)

    def step(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """Servo targets (J,) [rad] for the next control period, from the arm's joint angles
        q (J,) [rad] and velocities dq (J,) [rad/s] measured now."""
        q, dq = np.asarray(q, np.float64), np.asarray(dq, np.float64)
        if self.replay:
            k = min(self._next, self.num_frames - 1)
            na = self._na
            action = np.zeros(na) if self._residual else self.q_ref[k, :na] / self._scale
        else:
            action = self.policy.act(self.observation(q, dq)).astype(np.float64)
        return self.targets(action, q)

    def targets(self, action: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Servo targets (J,) [rad] of ``action`` (A,) (clipped to [-1, 1]) for the next
        reference frame, advancing the controller one step; q (J,) [rad] is the measurement
        the action answered (the study's observation differences it)."""
        k = min(self._next, self.num_frames - 1)
        q_ref = self.q_ref[k]
        # np.minimum/np.maximum: np.clip's Python wrapper costs ~10 us a call
        action = np.minimum(np.maximum(np.asarray(action, np.float64), -1.0), 1.0)
        target = q_ref.copy()
        target[: self._na] = self._scale * action + (q_ref[: self._na] if self._residual else 0)
        prev = self._target
        if self._smooth_residual:  # the reference passes the filter unchanged
            prev = prev + q_ref - self._prev_q_ref
        s = self._s
        smoothed = target if self._steps == 0 or s >= 1.0 else s * target + (1.0 - s) * prev
        # the next observation shows frame k (and, for the study's, velocities since now)
        self._prev_obs_ref, self._prev_q = self.q_ref[self._obs_frame].copy(), np.array(q)
        self._obs_frame, self._frame, self._next = k, k, k + 1
        self._target, self._prev_q_ref, self._last_action = smoothed, q_ref.copy(), action
        self._steps += 1
        return np.minimum(np.maximum(smoothed, self._lo), self._hi)


def _zscore(x: np.ndarray) -> np.ndarray:
    """(x - mean) / std over the whole vector, std floored (moim.envs.observation.zscore)."""
    return (x - x.mean()) / max(float(x.std()), _EPS)
