"""Grasp env configuration: one builder + dotted overrides (:mod:`moim.config`).

``default_config(["reward.scales.place=0", "object.shape=cylinder"])`` is an ablation.
Units: times [s], angles [rad], positions and sizes [m], masses [kg].
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from ml_collections import ConfigDict

from moim.config import apply_overrides
from moim.errors import ConfigError
from moim.grasp.prepare import PrepareParams
from moim.grasp.scene import SHAPES, ObjectParams

REWARD_TERMS = ("joint_pos", "ee_pos", "approach", "grasp", "hold", "place")
GRIPPER_MODES = ("policy", "reference")


def _default() -> dict[str, Any]:
    return {
        "task": "grasp",  # what moim.train builds (the imitation presets have no task key)
        "robot": "iiwa14_gripper",
        "physics_dt": 0.004,  # [s]
        "substeps": 5,  # control dt 20 ms
        "episode_length": 250,
        "solver": {"iterations": 20, "ls_iterations": 10},  # MJX Newton solver
        "reference": {
            "resample": False,
            # training: start in [grasp_frame - max_lead_frames, grasp_frame - min_lead_frames]
            # (max_lead_frames 0: from the clip start); evaluation (random_start false):
            # start at grasp_frame - eval_lead_frames
            "random_start": True,
            "min_lead_frames": 10,  # control steps before the grasp frame at least
            "max_lead_frames": 100,
            "eval_lead_frames": 50,
            "min_reach_x": 0.3,  # [m] placement rule without a hand channel
        },
        # grasp preparation of each reference (moim.grasp.prepare): slow down and stand still
        # at the grasp while the gripper closes, gripper pointing down with its jaws across
        # the hand's motion; the flange keeps the reference path. enabled false: the
        # retargeted reference as it is (the hand closes on the move, any orientation)
        "prepare": {
            "enabled": True,
            "orientation": "top_down",
            "dwell_s": 0.4,
            "ramp_s": 0.3,
            "lead_s": 0.4,
            "turn_s": 1.5,
            "carry_s": 1.0,
        },
        "action": {
            "scale": 0.3,  # [rad] residual on the next reference frame's joint angles
            # reference: the gripper follows the reference hand state (the hand channel of a
            # video, or the placement rule's closed window for mocap), action size 7;
            # policy: an 8th action, -1 open .. +1 closed
            "gripper": "reference",
        },
        "object": {
            "shape": "box",
            "size": [0.04, 0.04, 0.05],  # box: x, y, z edges; cylinder: diameter, height
            "mass": 0.2,
            "friction": 1.0,
            "randomize": True,
            "size_scale": [0.8, 1.2],  # uniform factor per size dimension
            "mass_range": [0.1, 0.5],
            "friction_range": [0.6, 1.2],
            "offset_xy": 0.02,  # [m] uniform +- offset of the placement
            # the object's yaw faces its y edge to the fingers at the grasp frame, +- this
            "yaw_noise_rad": 0.2,
        },
        "obs": {"future_frames": [1, 2, 4, 8]},
        "reward": {
            "scales": {
                "joint_pos": 1.0,
                "ee_pos": 1.0,
                "approach": 1.0,
                "grasp": 1.0,
                "hold": 2.0,
                "place": 1.0,
            },
            # exp(-(error / sigma)^2) kernels; ee_pos 2 cm: with 5 cm the policy drifted to
            # 2.15 cm while carrying after 512k CPU steps, with 2 cm 1.39 (BENCHMARKS.md)
            "sigmas": {"joint_pos": 0.3, "ee_pos": 0.02, "approach": 0.05, "place": 0.05},
        },
        "termination": {
            "drop_distance_m": 0.08,  # grasped before, now this far from the grasp site
            "ee_error_m": 0.3,  # flange error (0 = off)
        },
    }


def default_config(overrides: Iterable[str] | dict | None = None) -> ConfigDict:
    """The grasp env config with optional dotted overrides, validated."""
    cfg = ConfigDict(_default())
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    validate(cfg)
    return cfg


def validate(cfg: ConfigDict) -> None:
    """Reject bad values, naming the key (object values via :class:`ObjectParams`)."""
    if cfg.get("task", "grasp") != "grasp":
        raise ConfigError(f"task must be 'grasp' in the grasp env config, got {cfg.task!r}")
    ref = cfg.reference
    if int(ref.min_lead_frames) < 0 or int(ref.get("eval_lead_frames", 0)) < 0:
        raise ConfigError("reference.min_lead_frames and eval_lead_frames must be >= 0")
    if int(ref.get("max_lead_frames", 0)) and int(ref.max_lead_frames) < int(ref.min_lead_frames):
        raise ConfigError(
            "reference.max_lead_frames must be 0 (from the clip start) or >= min_lead_frames"
        )
    if cfg.action.gripper not in GRIPPER_MODES:
        raise ConfigError(
            f"action.gripper must be one of {', '.join(GRIPPER_MODES)}; got {cfg.action.gripper!r}"
        )
    if cfg.object.shape not in SHAPES:
        raise ConfigError(
            f"object.shape must be one of {', '.join(SHAPES)}; got {cfg.object.shape!r}"
        )
    nominal_object(cfg)  # raises on bad size / mass / friction
    prepare_params(cfg)  # raises on a bad orientation or duration
    unknown = sorted(set(cfg.reward.scales) - set(REWARD_TERMS))
    if unknown:
        raise ConfigError(
            f"reward.scales has unknown terms {unknown}; terms: {', '.join(REWARD_TERMS)}"
        )
    if not cfg.physics_dt > 0 or int(cfg.substeps) < 1 or int(cfg.episode_length) < 1:
        raise ConfigError("physics_dt must be > 0 s; substeps and episode_length >= 1")
    for key in ("size_scale", "mass_range", "friction_range"):
        lo, hi = cfg.object[key]
        if not 0 < lo <= hi:
            raise ConfigError(f"object.{key} must be [low, high] with 0 < low <= high")


def prepare_params(cfg: ConfigDict) -> PrepareParams | None:
    """The reference preparation of the config, or None (disabled, or a config saved before
    the ``prepare`` block existed)."""
    block = cfg.get("prepare")
    if block is None or not bool(block.get("enabled", True)):
        return None
    return PrepareParams.from_config(block)


def nominal_object(cfg: ConfigDict) -> ObjectParams:
    """The configured object (before randomisation), validated."""
    return ObjectParams(
        shape=cfg.object.shape,
        size=tuple(cfg.object.size),
        mass=float(cfg.object.mass),
        friction=float(cfg.object.friction),
    )
