"""Environment configuration: one builder, two presets, dotted overrides.

``default_config("improved")`` (the default for users) and ``default_config("study")`` (the
study's RL problem, FACTS.md step 7) return a :class:`ml_collections.ConfigDict`; change any
value with :func:`moim.config.apply_overrides`, e.g.
``apply_overrides(cfg, ["reward.scales.joint_vel=0"])`` for a reward ablation.

Units: times [s], angles [rad], positions [m], velocities [rad/s].
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from ml_collections import ConfigDict

from moim.config import apply_overrides
from moim.errors import ConfigError, UnknownNameError

PRESETS = ("improved", "study")
OBS_KINDS = ("improved", "study")
REWARD_KINDS = ("improved", "study")
ACTION_KINDS = ("residual", "absolute")
SMOOTHING_ON = ("target", "residual")
STUDY_NORMALISE = ("whole", "per_part", "none")

# Names of the reward terms of each reward kind (every one is logged as reward/<name>).
REWARD_TERMS = {
    "study": ("joint_pos", "joint_vel", "ee_pos"),
    "improved": ("joint_pos", "joint_vel", "ee_pos", "links", "action_rate", "joint_acc"),
}


def _study() -> dict[str, Any]:
    return {
        "preset": "study",
        "robot": "iiwa14",
        "physics_dt": 1.0 / 240.0,  # [s] PyBullet's default step, as the study
        "substeps": 20,  # physics steps per action: control dt = 1/12 s
        # MuJoCo joint-limit constraints. Off: the servo targets are clipped to the joint
        # ranges (ctrlrange) instead, and MJX skips its constraint solver (2x faster on CPU)
        "joint_limits": False,
        "episode_length": 1000,  # control steps per episode
        "reference": {
            "resample": False,  # resample references whose dt differs from the control dt
            "random_start": True,  # sample a start frame per episode (else frame 0)
            "min_remaining_frames": 2,  # start frames leave at least this many frames
            "init_noise_q": 0.0,  # [rad] uniform noise on the initial joint angles
            # training-only augmentation: per reference, this many copies shifted by a
            # constant joint offset in +-augment_offset_rad (evaluation turns it off)
            "augment_copies": 0,
            "augment_offset_rad": 0.0,
        },
        "action": {
            "kind": "absolute",  # target = scale * a (joint angles)
            "num_joints": 6,  # joints driven by the policy; the others hold 0 [rad]
            "scale": 2.0 * math.pi,  # tanh output [-1, 1] -> [-2 pi, 2 pi] rad
            "smoothing": 0.03,  # a_hat = s a + (1 - s) a_hat; 1.0 = no smoothing
            # what the low-pass filters: the whole servo target, or (action.kind=residual)
            # only the residual, so that the reference reaches the servos without lag
            "smoothing_on": "target",
            "latency_steps": 0,  # 1: the servos get the previous step's target
        },
        "obs": {
            "kind": "study",
            "study_normalise": "whole",  # z-score the 21 values as one vector (study code)
            "future_frames": [1, 2, 4, 8],  # improved only
            # improved only: also observe the low-passed servo targets minus q (the
            # smoothing filter's state, which last_action alone does not give)
            "servo_target": False,
        },
        "reward": {
            "kind": "study",
            "scales": {"joint_pos": 1.0, "joint_vel": 0.1, "ee_pos": 100.0},
            "joint_weights": [0.1, 10.0, 1.0, 1.0, 10.0, 10.0],
            "sigmas": {},
        },
        "termination": {
            "enabled": True,
            "success_threshold_rad": 0.1,  # success: sum_j |q_ref - q| below this
            "success_fraction": 0.9,  # done after this fraction of clip frames succeeded
            "ee_error_m": 0.0,  # improved only (0 = off)
            "joint_error_rad": 0.0,  # improved only (0 = off)
        },
        "randomize": {
            "enabled": False,
            "kp_scale": [1.0, 1.0],  # uniform range of the servo stiffness factor
            "kv_scale": [1.0, 1.0],
            "mass_scale": [1.0, 1.0],  # link masses and inertias
        },
    }


def _improved() -> dict[str, Any]:
    cfg = _study()
    cfg.update(
        preset="improved",
        physics_dt=0.004,  # [s] 5 x 4 ms = 20 ms control period (50 Hz)
        substeps=5,
        episode_length=500,
    )
    cfg["reference"].update(init_noise_q=0.02, augment_copies=16, augment_offset_rad=1.2)
    cfg["action"] = {
        "kind": "residual",  # target = q_ref[next] + scale * a
        "num_joints": 7,
        "scale": 0.3,  # [rad] largest residual
        # low-pass on the servo targets (a_hat = 0.5 a + 0.5 a_hat): without it the policy
        # chatters (joint jerk 4.9k rad/s^3 vs 27 with it on the sample; BENCHMARKS.md)
        "smoothing": 0.5,
        "smoothing_on": "target",
        "latency_steps": 0,
    }
    cfg["obs"] = {
        "kind": "improved",
        "study_normalise": "none",
        "future_frames": [1, 2, 4, 8],
        "servo_target": False,
    }
    cfg["reward"] = {
        "kind": "improved",
        "scales": {
            "joint_pos": 1.0,
            "joint_vel": 0.2,
            "ee_pos": 1.0,
            "links": 0.5,
            "action_rate": 0.1,
            "joint_acc": 0.0,
        },
        "joint_weights": [1.0] * 7,
        # exp(-(error / sigma)^2) kernels: error at which a term falls to 1/e
        "sigmas": {
            "joint_pos": 0.3,
            "joint_vel": 3.0,
            "ee_pos": 0.05,
            "links": 0.05,
            "action_rate": 0.5,
            "joint_acc": 50.0,  # [rad/s^2]
        },
    }
    cfg["termination"].update(ee_error_m=0.15, joint_error_rad=1.0)
    return cfg


def default_config(
    preset: str = "improved", overrides: Iterable[str] | dict | None = None
) -> ConfigDict:
    """The env config of ``preset`` ("improved" or "study"), with optional overrides."""
    builders = {"improved": _improved, "study": _study}
    if preset not in builders:
        raise UnknownNameError("env preset", preset, list(builders))
    cfg = ConfigDict(builders[preset]())
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    validate(cfg)
    return cfg


def validate(cfg: ConfigDict) -> None:
    """Reject values that would make a broken env, naming the key."""
    _choice(cfg, "preset", PRESETS)
    _choice(cfg, "obs.kind", OBS_KINDS)
    _choice(cfg, "reward.kind", REWARD_KINDS)
    _choice(cfg, "action.kind", ACTION_KINDS)
    _choice(cfg, "obs.study_normalise", STUDY_NORMALISE)
    if not cfg.physics_dt > 0:
        raise ConfigError(f"physics_dt must be > 0 s, got {cfg.physics_dt}")
    ref = cfg.reference  # run configs written before augmentation existed lack its keys
    if int(ref.get("augment_copies", 0)) < 0 or float(ref.get("augment_offset_rad", 0.0)) < 0:
        raise ConfigError("reference.augment_copies and reference.augment_offset_rad must be >= 0")
    for key in ("substeps", "episode_length", "action.num_joints"):
        if int(_get(cfg, key)) < 1:
            raise ConfigError(f"{key} must be >= 1, got {_get(cfg, key)}")
    if not 0.0 < cfg.action.smoothing <= 1.0:
        raise ConfigError(f"action.smoothing must be in (0, 1], got {cfg.action.smoothing}")
    # older run configs lack action.smoothing_on
    smoothing_on = _choice(cfg, "action.smoothing_on", SMOOTHING_ON, default="target")
    if smoothing_on == "residual" and cfg.action.kind != "residual":
        raise ConfigError("action.smoothing_on=residual needs action.kind=residual")
    if cfg.action.latency_steps not in (0, 1):
        raise ConfigError(f"action.latency_steps must be 0 or 1, got {cfg.action.latency_steps}")
    if cfg.obs.kind == "study" and cfg.action.num_joints != 6:
        raise ConfigError("obs.kind=study observes 6 joints: action.num_joints must be 6")
    if cfg.obs.kind == "study" and cfg.obs.get("servo_target", False):
        raise ConfigError(
            "obs.servo_target is for obs.kind=improved; the study observation has 21 values"
        )
    terms = REWARD_TERMS[cfg.reward.kind]
    # terms of the other reward kind may stay in reward.scales with weight 0 (so switching
    # reward.kind is a config override); any other name is a typo
    unknown = sorted(k for k, v in cfg.reward.scales.items() if k not in terms and v != 0)
    if unknown:
        raise ConfigError(
            f"reward.scales has unknown terms {unknown} for reward.kind={cfg.reward.kind}; "
            f"its terms: {', '.join(terms)} (others must have scale 0)"
        )
    if len(cfg.reward.joint_weights) != cfg.action.num_joints:
        raise ConfigError(
            f"reward.joint_weights needs {cfg.action.num_joints} values, "
            f"got {len(cfg.reward.joint_weights)}"
        )
    if any(int(f) < 1 for f in cfg.obs.future_frames) or not cfg.obs.future_frames:
        raise ConfigError(
            f"obs.future_frames must be positive frame offsets, got {list(cfg.obs.future_frames)}"
        )
    for key in ("kp_scale", "kv_scale", "mass_scale"):
        bounds = cfg.randomize[key]
        try:
            lo, hi = (float(b) for b in bounds)
        except (TypeError, ValueError):
            lo = hi = math.nan  # not two numbers: refused below
        if not 0 < lo <= hi < math.inf:
            raise ConfigError(
                f"randomize.{key} must be [low, high] with 0 < low <= high, got {bounds!r}"
            )


def control_dt(cfg: ConfigDict) -> float:
    """Control period [s] = substeps x physics_dt."""
    return float(cfg.substeps) * float(cfg.physics_dt)


def _get(cfg: ConfigDict, dotted: str) -> Any:
    node: Any = cfg
    for part in dotted.split("."):
        node = node[part]
    return node


def _choice(cfg: ConfigDict, key: str, allowed: tuple[str, ...], default: str | None = None) -> str:
    """The value at ``key``, one of ``allowed``; ``default`` where the key may be absent."""
    parent, _, name = key.rpartition(".")
    node = _get(cfg, parent) if parent else cfg
    value = node[name] if default is None else node.get(name, default)
    if value not in allowed:
        raise ConfigError(f"{key} must be one of {', '.join(allowed)}; got {value!r}")
    return value
