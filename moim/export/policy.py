"""``moim export RUN -o DIR``: a trained tracking policy as files a control loop can run.

Writes into DIR (read back by :func:`moim.deploy.load_policy`):

- ``policy.onnx``: the policy network, normalised observation (1, N) float32 in, the
  deterministic action (1, A) out (tanh of the Gaussian's mean for Brax's ``tanh_normal``);
  traced from Brax's own network function (:mod:`moim.export.onnx_graph`);
- ``normalizer.json``: the observation normaliser of training, ``(obs - mean) / std``;
- ``policy.json``: robot, joint order, control period, observation layout (name, offset,
  size, unit, frame of each entry), action layout and how actions become servo targets, the
  smoothing, the reference frames the policy sees ahead, the servo gains of training and the
  kinematic chain for the site errors (:mod:`moim.deploy.kinematics`).
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from moim.deploy.policy import FORMAT, NORMALIZER_FORMAT, VERSION
from moim.errors import InputError
from moim.io import atomic_write, write_json
from moim.robots.registry import SITE_ROLES, RobotSpec

ONNX_INPUT, ONNX_OUTPUT = "obs_normalized", "action"


def export_policy(run: str | Path, out: str | Path) -> Path:
    """Export the policy of run or policy folder ``run`` into folder ``out``; returns it."""
    from moim import __version__
    from moim.robots import get_robot
    from moim.train.policy_io import load_params
    from moim.train.tasks import task_of

    run, out = Path(run), Path(out)
    params, meta, config = load_params(run)
    env = config["env"] if "env" in config else config
    if task_of(env) != "imitate":
        raise InputError(
            run,
            f"exporting a {task_of(env)!r} policy is not supported; "
            "moim export takes tracking (imitate) policies",
        )
    spec = get_robot(str(env.robot))
    model = spec.load_model("mjx")  # the model the policy was trained on
    layout = observation_layout(env, spec)
    size = sum(e["size"] for e in layout)
    if size != int(meta["observation_size"]):
        raise InputError(
            run / "policy.json",
            f"the env config gives a {size}-value observation, the network takes "
            f"{meta['observation_size']}; was the run made by another version of moim?",
        )
    model_proto = policy_onnx(params, meta, doc=f"moim policy of {run}")
    mean, std = _normalizer(params, meta)
    na = int(meta["action_size"])
    act = np.array([model.actuator(a).id for a in spec.actuators])
    info: dict[str, Any] = {
        "format": FORMAT,
        "version": VERSION,
        "robot": spec.name,
        "joint_names": list(spec.joints),
        "control_period_s": float(env.substeps) * float(env.physics_dt),
        "onnx": {
            "file": "policy.onnx",
            "input": ONNX_INPUT,
            "output": ONNX_OUTPUT,
            "input_shape": [1, size],
            "output_shape": [1, na],
            "opset": model_proto.opset_import[0].version,
            "meaning": "action = network((obs - mean) / std), mean and std in normalizer.json",
        },
        "observation": {
            "kind": str(env.obs.kind),
            "size": size,
            "future_frames": [int(f) for f in env.obs.future_frames],
            "servo_target": bool(env.obs.get("servo_target", False)),
            "study_normalise": str(env.obs.study_normalise),
            "layout": layout,
        },
        "action": action_layout(env, spec, na),
        "smoothing": {
            "factor": float(env.action.smoothing),
            "on": str(env.action.get("smoothing_on", "target")),
            "meaning": "target_t = s * raw_t + (1 - s) * prev, prev = target_(t-1) "
            "(+ q_ref_t - q_ref_(t-1) when on = residual, so that the reference is not "
            "filtered); the first step uses raw_0",
        },
        "trained_latency_s": int(env.action.latency_steps)
        * float(env.substeps)
        * float(env.physics_dt),
        "reference": {
            "lead_frames": 0 if env.obs.kind == "study" else 1,
            "meaning": "step n aims at reference frame start + lead_frames + n; its "
            "observation shows the frame the previous step aimed at (start at the first)",
        },
        "servo": servo_gains(model, act),
        "kinematics": kinematic_chain(model, spec),
        "source": {
            "run": str(run),
            "env_steps": int(meta.get("env_steps", 0)),
            "network": meta["network"],
            "moim_version": __version__,
            "exported": datetime.now(UTC).isoformat(timespec="seconds"),
        },
    }
    out.mkdir(parents=True, exist_ok=True)
    data = model_proto.SerializeToString()
    atomic_write(out / "policy.onnx", lambda p: p.write_bytes(data))
    write_json(
        out / "normalizer.json",
        {
            "format": NORMALIZER_FORMAT,
            "version": 1,
            "meaning": "obs_normalized = (obs - mean) / std, float32, entry by entry",
            "mean": [float(x) for x in mean],
            "std": [float(x) for x in std],
        },
    )
    write_json(out / "policy.json", info)
    return out


def policy_onnx(params: Any, meta: dict[str, Any], doc: str = ""):
    """The deterministic policy of Brax PPO ``params`` as ONNX: normalised observation in,
    ``parametric_action_distribution.mode(logits)`` out (what ``load_policy`` acts with)."""
    from moim.export.onnx_graph import to_onnx
    from moim.train.policy_io import network_factory

    nets = network_factory(meta["network"])(meta["observation_size"], meta["action_size"])
    policy_params = params[1]

    def act(obs_normalized):
        logits = nets.policy_network.apply(None, policy_params, obs_normalized)
        return nets.parametric_action_distribution.mode(logits)

    example = np.zeros((1, int(meta["observation_size"])), np.float32)
    return to_onnx(act, example, input_name=ONNX_INPUT, output_name=ONNX_OUTPUT, doc=doc)


def _normalizer(params: Any, meta: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
    n = int(meta["observation_size"])
    if not meta["normalize_observations"]:
        return np.zeros(n, np.float32), np.ones(n, np.float32)
    norm = params[0]
    return np.asarray(norm.mean, np.float32), np.asarray(norm.std, np.float32)


def observation_layout(env: Any, spec: RobotSpec) -> list[dict[str, Any]]:
    """Entries of the observation vector in order: name, offset, size, unit, frame, meaning
    (:func:`moim.envs.observation.improved_observation` / ``study_observation``)."""
    j, na = spec.num_joints, int(env.action.num_joints)
    if env.obs.kind == "study":
        entries = [
            ("q_ref", na, "rad", "joint", "reference joint angles of the frame shown"),
            ("q_ref_minus_q", na, "rad", "joint", "reference minus measured joint angles"),
            (
                "step_velocity_error",
                na,
                "rad per control step",
                "joint",
                "(q_ref[k] - q_ref[k-1]) - (q - q_prev): reference minus robot change since the "
                "last step (zero at the first)",
            ),
            ("ee_error", 3, "m", "base", "reference minus robot end-effector position"),
        ]
        note = {
            "whole": "z-scored as one vector",
            "per_part": "each entry z-scored",
            "none": "raw",
        }[str(env.obs.study_normalise)]
        entries = [(*e[:4], f"{e[4]} ({note})") for e in entries]
    else:
        frames = [int(f) for f in env.obs.future_frames]
        entries = [
            ("q", j, "rad", "joint", "measured joint angles"),
            ("dq", j, "rad/s", "joint", "measured joint velocities"),
            (
                "q_ref_ahead_minus_q",
                len(frames) * j,
                "rad",
                "joint",
                f"reference angles {frames} frames after the frame shown, minus q; frame-major "
                "(entry f * J + j); frames past the end repeat the last",
            ),
            ("dq_ref_next", j, "rad/s", "joint", "reference joint velocities one frame ahead"),
            ("ee_error", 3, "m", "base", "reference minus robot end-effector (flange) position"),
            ("elbow_error", 3, "m", "base", "reference minus robot elbow position"),
            ("last_action", na, "1", "action", "the previous action in [-1, 1] (0 at the first)"),
        ]
        if env.obs.get("servo_target", False):
            entries.append(
                (
                    "servo_target_minus_q",
                    j,
                    "rad",
                    "joint",
                    "current (low-passed) servo targets minus q",
                )
            )
    layout, offset = [], 0
    for name, size, unit, frame, meaning in entries:
        layout.append(
            {
                "name": name,
                "offset": offset,
                "size": size,
                "unit": unit,
                "frame": frame,
                "meaning": meaning,
            }
        )
        offset += size
    return layout


def action_layout(env: Any, spec: RobotSpec, size: int) -> dict[str, Any]:
    """How the action (A,) in [-1, 1] becomes servo targets (J,) [rad]."""
    residual = env.action.kind == "residual"
    return {
        "kind": str(env.action.kind),
        "size": size,
        "joints": list(spec.joints[:size]),
        "scale_rad": float(env.action.scale),
        "meaning": (
            "raw target = q_ref[k] + scale * clip(a, -1, 1)"
            if residual
            else "raw target = scale * clip(a, -1, 1)"
        )
        + " for the action's joints; the other joints get q_ref[k]; k = the frame aimed at; "
        "servo targets are clipped to servo.ctrl_range_rad",
    }


def servo_gains(model, actuators: np.ndarray) -> dict[str, Any]:
    """The position servos of the training model: torque = kp (target - q) - kv dq, clipped."""
    return {
        "kp_nm_per_rad": [float(x) for x in model.actuator_gainprm[actuators, 0]],
        "kv_nm_s_per_rad": [float(-x) for x in model.actuator_biasprm[actuators, 2]],
        "torque_limit_nm": [float(x) for x in np.abs(model.actuator_forcerange[actuators]).max(1)],
        "ctrl_range_rad": [[float(a), float(b)] for a, b in model.actuator_ctrlrange[actuators]],
        "meaning": "the MJCF's position servos the policy was trained with (a real arm's "
        "servo differs: see docs/deploy.md)",
    }


def kinematic_chain(model, spec: RobotSpec) -> dict[str, Any]:
    """The bodies from the world to the robot's sites, as :class:`moim.deploy.Chain` reads."""
    import mujoco

    sites = {r: model.site(spec.sites[r]).id for r in SITE_ROLES}
    needed: set[int] = set()
    for sid in sites.values():
        b = int(model.site_bodyid[sid])
        while b != 0:
            needed.add(b)
            b = int(model.body_parentid[b])
    order = sorted(needed)  # MuJoCo numbers bodies parents first
    index = {b: i for i, b in enumerate(order)}
    bodies = []
    for b in order:
        parent = int(model.body_parentid[b])
        entry: dict[str, Any] = {
            "name": model.body(b).name,
            "parent": index.get(parent, -1),
            "pos": [float(x) for x in model.body_pos[b]],
            "quat": [float(x) for x in model.body_quat[b]],
            "joint": None,
        }
        n, adr = int(model.body_jntnum[b]), int(model.body_jntadr[b])
        if n > 1 or (n == 1 and model.jnt_type[adr] != mujoco.mjtJoint.mjJNT_HINGE):
            raise InputError(
                spec.model_path("mjx"),
                f"body {entry['name']}: the exported kinematics take one hinge joint per body",
            )
        if n == 1:
            name = model.joint(adr).name
            if name not in spec.joints:
                raise InputError(spec.model_path("mjx"), f"joint {name} is not a robot joint")
            entry["joint"] = {
                "name": name,
                "index": spec.joints.index(name),
                "axis": [float(x) for x in model.jnt_axis[adr]],
                "pos": [float(x) for x in model.jnt_pos[adr]],
            }
        bodies.append(entry)
    return {
        "frame": "robot base = MJCF world, z up [m]",
        "num_joints": spec.num_joints,
        "bodies": bodies,
        "sites": {
            r: {
                "body": index[int(model.site_bodyid[s])],
                "pos": [float(x) for x in model.site_pos[s]],
            }
            for r, s in sites.items()
        },
        "source": f"{spec.folder.name}/{spec.model_path('mjx').name}",
    }
