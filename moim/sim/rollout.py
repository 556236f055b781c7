"""Closed-loop rollouts of :class:`moim.deploy.Controller` in MuJoCo C or PyBullet.

Every control period the controller reads the joints (plus ``deploy.noise_*``) and returns
servo targets; they reach the servos ``deploy.latency_s`` later (a queue at the physics
rate); between control steps the physics runs ``round(period / deploy.physics_dt)`` steps
(a period that is no multiple of it runs at period / n). Row ``t`` of the
:class:`moim.motion.rollout.Rollout` is the arm after control step ``t`` beside the reference
frame that step aimed at, as in the MJX rollouts (:mod:`moim.envs.rollout`); site and link
positions are the robot MJCF's forward kinematics of the simulated joint angles.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from ml_collections import ConfigDict

from moim.deploy import Controller
from moim.motion.rollout import Rollout
from moim.robots.registry import RobotSpec
from moim.sim.base import Simulator


def simulator_factory(name: str) -> type[Simulator]:
    """The simulator class of ``--sim`` ``name`` (mujoco or pybullet)."""
    if name == "mujoco":
        from moim.sim.mujoco_sim import MujocoSim

        return MujocoSim
    if name == "pybullet":
        from moim.sim.pybullet_sim import PybulletSim

        return PybulletSim
    from moim.errors import UnknownNameError

    raise UnknownNameError("simulator", name, ["mujoco", "pybullet"])


def gain_factors(spec: RobotSpec, cfg: ConfigDict) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint kp and kv factors: ``kp_scale`` / ``kv_scale`` times, with ``gain_error``, a
    uniform draw in [1 - e, 1 + e] per joint and gain (seed ``deploy.seed``)."""
    j = spec.num_joints
    rng = np.random.default_rng([int(cfg.seed), 1])
    e = float(cfg.gain_error)
    spread = rng.uniform(1.0 - e, 1.0 + e, (2, j)) if e > 0 else np.ones((2, j))
    return float(cfg.kp_scale) * spread[0], float(cfg.kv_scale) * spread[1]


def substeps(period: float, physics_dt: float) -> tuple[int, float]:
    """Physics steps per control period and their length [s] (period / n, n >= 1)."""
    n = max(1, int(round(period / physics_dt)))
    return n, period / n


def run_episode(
    controller: Controller, sim: Simulator, cfg: ConfigDict, start: int = 0
) -> dict[str, np.ndarray]:
    """One closed-loop episode from reference frame ``start`` to the end: the arm starts on
    the reference there (at its velocity). Rows (steps, J) qpos, qvel, torque and (steps,)
    frame, the reference frame each step aimed at."""
    rng = np.random.default_rng([int(cfg.seed), 0])
    n_sub, _ = substeps(controller.policy.control_period, sim.physics_dt)
    delay = int(round(float(cfg.latency_s) / sim.physics_dt))
    current = controller.reset(start)
    sim.reset(controller.q_ref[start], controller.dq_ref[start])
    pending: deque[tuple[int, np.ndarray]] = deque()
    rows: dict[str, list] = {"qpos": [], "qvel": [], "torque": [], "frame": []}
    sq, sqd = float(cfg.noise_q_rad), float(cfg.noise_qd_rad_s)
    step = 0
    while not controller.done:
        q, dq = sim.joints()
        if sq > 0:
            q = q + rng.normal(0.0, sq, q.shape)
        if sqd > 0:
            dq = dq + rng.normal(0.0, sqd, dq.shape)
        pending.append((step * n_sub + delay, controller.step(q, dq)))
        for s in range(n_sub):
            while pending and pending[0][0] <= step * n_sub + s:
                current = pending.popleft()[1]
            sim.step(current)
        q, dq = sim.joints()
        rows["qpos"].append(q)
        rows["qvel"].append(dq)
        rows["torque"].append(sim.torque())
        rows["frame"].append(controller.frame)
        step += 1
    return {k: np.asarray(v) for k, v in rows.items()}


def sim_rollout(
    controller: Controller,
    sim: Simulator,
    cfg: ConfigDict,
    ref_sites: np.ndarray,
    ref_links: np.ndarray,
    kinematics: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
    meta: dict[str, Any] | None = None,
) -> Rollout:
    """:func:`run_episode` from frame 0 as a Rollout; ``ref_sites`` (T, 4, 3) and
    ``ref_links`` (T, L, 3) [m] are the reference's positions per frame, ``kinematics(q)`` the
    robot's (sites, links) for joint angles (steps, J)."""
    rows = run_episode(controller, sim, cfg)
    frames = rows["frame"]
    sites, links = kinematics(rows["qpos"])
    n_sub, dt = substeps(controller.policy.control_period, sim.physics_dt)
    return Rollout(
        dt=controller.policy.control_period,
        qpos=rows["qpos"],
        qvel=rows["qvel"],
        torque=rows["torque"],
        torque_limit=sim.torque_limit,
        site_pos=sites,
        link_pos=links,
        ref_qpos=controller.q_ref[frames],
        ref_qvel=controller.dq_ref[frames],
        ref_site_pos=ref_sites[frames],
        ref_link_pos=ref_links[frames],
        meta={
            "sim": sim.name,
            "physics_dt_s": dt,
            "physics_steps_per_control_step": n_sub,
            "deploy": cfg.to_dict(),
            "start_frame": 0,
            "deterministic": True,
            "frames": [int(frames[0]), int(frames[-1])],
            **(meta or {}),
        },
    )
