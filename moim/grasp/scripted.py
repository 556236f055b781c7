"""A scripted pick in MuJoCo C: IK to a pre-grasp pose above the object, descend, close,
lift. It checks the gripper and contact settings without a policy (tests, demos).

IK: mink, a :class:`mink.FrameTask` on the grasp site (position and orientation: gripper
pointing down, fingers closing along world y), a small posture task and joint limits, on the
arm+gripper robot model. Motions are linear joint-space ramps tracked by the position servos.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mink
import mujoco
import numpy as np

from moim.grasp.assets import GripperAssets, gripper_assets
from moim.grasp.detection import GraspIds, grasp_state_c
from moim.robots import get_robot

# Gripper z down, finger travel (y) along world y: a half turn about y (wxyz).
TOP_DOWN_WXYZ = np.array([0.0, 0.0, 1.0, 0.0])
IK_SEED = np.array([0.0, 0.5, 0.0, -1.2, 0.0, 0.8, 0.0])  # [rad] elbow up, hand forward


def top_down_ik(
    target: np.ndarray,
    seed: np.ndarray = IK_SEED,
    *,
    iters: int = 200,
    assets: GripperAssets | None = None,
) -> tuple[np.ndarray, float]:
    """Arm angles (7,) [rad] that put the grasp site at ``target`` (3,) [m, base frame]
    pointing down; returns (q, position residual [m])."""
    a = assets or gripper_assets()
    model = mujoco.MjModel.from_xml_path(str(a.robot))
    spec = get_robot(a.name)
    adr = np.array([model.jnt_qposadr[model.joint(j).id] for j in spec.joints])
    cfg = mink.Configuration(model)
    q0 = np.zeros(model.nq)
    q0[adr] = seed
    cfg.update(q0)
    task = mink.FrameTask(a.grasp_site, "site", position_cost=1.0, orientation_cost=1.0)
    task.set_target(
        mink.SE3.from_rotation_and_translation(mink.SO3(TOP_DOWN_WXYZ), np.asarray(target, float))
    )
    posture = mink.PostureTask(model, cost=1e-3)
    posture.set_target(q0)
    limits = [mink.ConfigurationLimit(model)]
    for _ in range(iters):
        v = mink.solve_ik(cfg, [task, posture], 0.1, "daqp", damping=1e-3, limits=limits)
        cfg.integrate_inplace(v, 0.1)
    err = float(np.linalg.norm(task.compute_error(cfg)[:3]))
    return cfg.q[adr].copy(), err


@dataclass
class PickLog:
    """Per-phase snapshots of a scripted pick: object centre (3,) [m], grasp state."""

    phases: list[str] = field(default_factory=list)
    object_pos: list[np.ndarray] = field(default_factory=list)
    grasp_site: list[np.ndarray] = field(default_factory=list)
    state: list[dict[str, bool]] = field(default_factory=list)
    finger_opening: list[float] = field(default_factory=list)
    data: mujoco.MjData | None = None  # the simulation state at the end

    def of(self, phase: str) -> int:
        return self.phases.index(phase)


def scripted_pick(
    model: mujoco.MjModel,
    *,
    above: float = 0.15,
    lift: float = 0.15,
    close_ctrl: float | None = None,
    times=(2.0, 1.0, 0.8, 1.5, 1.0),
    assets: GripperAssets | None = None,
) -> PickLog:
    """Run pre-grasp -> descend -> close -> lift -> hold on ``model`` (a grasp scene from
    :func:`moim.grasp.scene.build_scene`, reset to its ``home`` key). ``above``/``lift`` [m]
    above the object's start; ``times`` [s] per phase; ``close_ctrl`` [m] gripper target
    when closed (fully closed by default)."""
    a = assets or gripper_assets()
    spec = get_robot(a.name)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    ids = GraspIds.from_model(model, a)
    obj0 = data.xpos[ids.obj_body].copy()
    act = np.array([model.actuator(n).id for n in spec.actuators])
    grip = model.actuator(a.actuator).id
    site = model.site(a.grasp_site).id
    fj = [model.jnt_qposadr[model.joint(j).id] for j in a.finger_joints]
    q_above, _ = top_down_ik(obj0 + [0, 0, above], assets=a)
    q_at, _ = top_down_ik(obj0, seed=q_above, assets=a)
    q_lift, _ = top_down_ik(obj0 + [0, 0, lift], seed=q_at, assets=a)
    closed = a.ctrl_closed if close_ctrl is None else close_ctrl
    plan = [
        ("pre_grasp", np.zeros(7), q_above, a.ctrl_open),
        ("descend", q_above, q_at, a.ctrl_open),
        ("close", q_at, q_at, closed),
        ("lift", q_at, q_lift, closed),
        ("hold", q_lift, q_lift, closed),
    ]
    log = PickLog()
    for (name, qs, qe, g), duration in zip(plan, times, strict=True):
        n = max(1, int(round(duration / model.opt.timestep)))
        for i in range(n):
            s = min(1.0, (i + 1) / (0.8 * n))
            data.ctrl[act] = (1 - s) * qs + s * qe
            data.ctrl[grip] = g
            mujoco.mj_step(model, data)
        log.phases.append(name)
        log.object_pos.append(data.xpos[ids.obj_body].copy())
        log.grasp_site.append(data.site_xpos[site].copy())
        log.state.append(grasp_state_c(model, data, ids, rest_z=float(obj0[2])))
        log.finger_opening.append(float(np.mean(data.qpos[fj])))
    log.data = data
    return log
