"""What the cross-simulator checks change about the world: one config, dotted overrides.

``python -m moim.eval --sim mujoco --set deploy.latency_s=0.02 --set deploy.kp_scale=0.8``
sets the keys below (:func:`moim.config.apply_overrides`). Units: times [s], angles [rad].
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from ml_collections import ConfigDict

from moim.config import apply_overrides
from moim.errors import ConfigError

SIMS = ("mjx", "mujoco", "pybullet")
MAX_LATENCY_S = 0.04  # the range: a servo bus and a network hop, 0-40 ms


def default_config() -> ConfigDict:
    return ConfigDict(
        {
            # [s] from the joint measurement to its servo target taking effect (rounded to
            # physics steps; MJX: 0 or one control period, the env's action.latency_steps)
            "latency_s": 0.0,
            # std of Gaussian noise on the measured joint angles [rad] and velocities [rad/s]
            # the controller sees (not in MJX)
            "noise_q_rad": 0.0,
            "noise_qd_rad_s": 0.0,
            # actuator gain errors: servo stiffness kp and damping kv times these factors
            # (PyBullet's first-order servo runs at rate kp/kv: see moim.sim.pybullet)
            "kp_scale": 1.0,
            "kv_scale": 1.0,
            # and per joint a further factor drawn uniformly in [1 - e, 1 + e] (seeded)
            "gain_error": 0.0,
            "physics_dt": 0.001,  # [s] MuJoCo C and PyBullet (1 kHz); MJX keeps its own
            # PyBullet's motor as the MJCF servo per unit inertia ("pd") or as its stiff
            # position servo ("position"): moim.sim.pybullet_sim
            "pybullet_servo": "pd",
            "seed": 0,  # noise and per-joint gain errors
        }
    )


def deploy_config(overrides: Iterable[str] = ()) -> ConfigDict:
    """The defaults with ``key=value`` overrides (keys without the ``deploy.`` prefix)."""
    cfg = apply_overrides(default_config(), list(overrides))
    validate(cfg)
    return cfg


def validate(cfg: ConfigDict) -> None:
    """Reject values that make no sense, naming the key."""
    if not 0.0 <= cfg.latency_s <= MAX_LATENCY_S:
        raise ConfigError(
            f"deploy.latency_s must be in [0, {MAX_LATENCY_S}] s, got {cfg.latency_s}"
        )
    for key in ("noise_q_rad", "noise_qd_rad_s"):
        if not 0.0 <= cfg[key] < math.inf:
            raise ConfigError(f"deploy.{key} must be >= 0, got {cfg[key]}")
    for key in ("kp_scale", "kv_scale"):
        if not 0.0 < cfg[key] < math.inf:
            raise ConfigError(f"deploy.{key} must be > 0, got {cfg[key]}")
    if not 0.0 <= cfg.gain_error < 1.0:
        raise ConfigError(f"deploy.gain_error must be in [0, 1), got {cfg.gain_error}")
    if cfg.pybullet_servo not in ("pd", "position"):
        raise ConfigError(
            f"deploy.pybullet_servo must be pd or position, got {cfg.pybullet_servo!r}"
        )
    if not 0.0 < cfg.physics_dt <= 0.01:
        raise ConfigError(f"deploy.physics_dt must be in (0, 0.01] s, got {cfg.physics_dt}")
