"""Training configuration: ``{env: <moim.envs config>, ppo: {...}, train: {...}}``.

``default_config(preset, backend)`` picks the env preset ("improved", "study" or "grasp",
:mod:`moim.train.tasks`) and PPO
sizes for the backend ("cpu": a 2-core laptop-class CPU, ``make train`` in <= 15 min;
"gpu": one H100-class card). Override any value with dotted keys, e.g.
``--set ppo.num_timesteps=2000000 --set env.reward.scales.joint_vel=0``.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from ml_collections import ConfigDict

from moim.config import apply_overrides
from moim.errors import ConfigError, UnknownNameError
from moim.train.policy_io import DISTRIBUTIONS
from moim.train.tasks import env_config, validate_env

BACKENDS = ("cpu", "gpu")

# PPO sizes of a smoke run, a few seconds of training on a CPU once compiled (the tests' and
# the benchmarks' tiny runs): overrides for any preset, with ppo.num_timesteps to add
SMOKE_SIZES = (
    "ppo.num_envs=8",
    "ppo.batch_size=8",
    "ppo.num_minibatches=4",
    "ppo.unroll_length=8",
    "ppo.num_updates_per_batch=1",
    "ppo.num_eval_envs=4",
    "env.episode_length=16",
)


def _ppo(backend: str, preset: str) -> dict[str, Any]:
    common = {
        "learning_rate": 3e-4,
        # a lower rate late in training (0: none): segments (train.checkpoint_every) that
        # start at or after late_learning_rate_from env steps train at late_learning_rate;
        # by env step, not by share of the run, so a lengthened --resume ends as an
        # uninterrupted run of the new length (BENCHMARKS.md, Jitter of the general policy)
        "late_learning_rate": 0.0,
        "late_learning_rate_from": 0,
        "entropy_cost": 1e-3,
        "discounting": 0.99 if preset == "study" else 0.97,
        "gae_lambda": 0.95,
        "clipping_epsilon": 0.2,
        "reward_scaling": 0.01 if preset == "study" else 1.0,
        "normalize_observations": True,
        "max_grad_norm": 1.0,
        "deterministic_eval": True,
        "network": {
            "policy_hidden_layer_sizes": [256, 256],
            "value_hidden_layer_sizes": [256, 256],
            "activation": "swish",
            # Brax's tanh-Gaussian policy: starts with loc ~ +-0.1 and noise std ~0.7
            "distribution": "tanh_normal",
            # used by distribution "normal" only: its learned std starts at init_noise_std,
            # the action mean's last layer is initialised with std mean_init_std (0: Brax's)
            "init_noise_std": 1.0,
            "mean_init_std": 0.0,
        },
    }
    if preset == "grasp":
        # a grasp needs the start to be the replay of the prepared reference (which carries
        # ~88 % of placements) and gentle exploration: a tanh-Gaussian's initial noise
        # (~0.7 x 0.3 rad) shakes a held object loose (BENCHMARKS.md, Grasping), so a
        # Gaussian with a learned std starting at init_noise_std and the action mean's last
        # layer initialised with std mean_init_std (actions clipped to [-1, 1] by the env)
        common["network"].update(distribution="normal", init_noise_std=0.1, mean_init_std=1e-3)
    if backend == "cpu":
        common.update(
            num_timesteps=1_000_000,
            num_envs=128,
            unroll_length=20,
            batch_size=128,
            num_minibatches=8,
            num_updates_per_batch=4,
            num_eval_envs=32,
        )
    elif preset == "grasp":
        # 4x the updates per env step of the imitation sizes (81,920 steps per update): on
        # the GPU the grasp rate rose faster per step (BENCHMARKS.md, Grasping)
        common.update(
            num_timesteps=100_000_000,
            num_envs=4096,
            unroll_length=10,
            batch_size=512,
            num_minibatches=16,
            num_updates_per_batch=4,
            num_eval_envs=512,
        )
    else:
        common.update(
            num_timesteps=20_000_000,
            num_envs=8192,
            unroll_length=20,
            batch_size=1024,
            num_minibatches=16,
            num_updates_per_batch=4,
            num_eval_envs=1024,
        )
    return common


def default_config(
    preset: str = "improved", backend: str = "cpu", overrides: Iterable[str] | dict | None = None
) -> ConfigDict:
    """Full training config for ``preset`` on ``backend``, with optional dotted overrides."""
    if backend not in BACKENDS:
        raise UnknownNameError("backend", backend, list(BACKENDS))
    cfg = ConfigDict(
        {
            "env": env_config(preset).to_dict(),
            "ppo": _ppo(backend, preset),
            "train": {
                "seed": 0,
                "backend": backend,
                "checkpoint_every": 500_000 if backend == "cpu" else 10_000_000,  # env steps
                # env steps between training-metric updates of the progress bar and
                # TensorBoard (episode/...); 0 = none, only the evaluations. Brax reports them
                # from a host callback inside the training step, and XLA's persistent cache
                # keeps no program with one: with 0 the step compiles once and is then reused
                # by every later segment, resume and run (on the GPU ~30 s a segment; see
                # BENCHMARKS.md, Training on a GPU), so the GPU default reports at evaluations
                "log_every": 50_000 if backend == "cpu" else 0,
                # evaluations (metrics.jsonl lines) per segment
                "evals_per_segment": 1 if backend == "cpu" else 5,
                "final_rollout": True,  # full-clip deterministic rollout per reference at the end
                # wall-clock budget [s] of the training (0 = none): past it the run stops at
                # the next evaluation and keeps that evaluation's parameters as its policy
                "time_limit_s": 0.0,
                # run Brax's evaluations from moim's progress callback and compile their
                # program on a second thread while the training step compiles; training does
                # not wait for it: epochs that end before it is ready are evaluated, in order,
                # once it is (the same metrics; moim/train/evaluation.py); false: Brax runs
                # them itself
                "overlap_eval_compile": True,
            },
        }
    )
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    validate(cfg)
    return cfg


def validate(cfg: ConfigDict) -> None:
    validate_env(cfg.env)
    p = cfg.ppo
    for key in (
        "num_timesteps",
        "num_envs",
        "unroll_length",
        "batch_size",
        "num_minibatches",
        "num_updates_per_batch",
        "num_eval_envs",
    ):
        if int(p[key]) < 1:
            raise ConfigError(f"ppo.{key} must be >= 1, got {p[key]}")
    _check_ppo_numbers(p)
    if (p.batch_size * p.num_minibatches) % p.num_envs:
        raise ConfigError(
            f"ppo.batch_size x ppo.num_minibatches ({p.batch_size} x "
            f"{p.num_minibatches}) must be a multiple of ppo.num_envs "
            f"({p.num_envs})"
        )
    net = p.network
    dist = net.get("distribution", "tanh_normal")
    if dist not in DISTRIBUTIONS:
        raise ConfigError(
            f"ppo.network.distribution must be one of {', '.join(DISTRIBUTIONS)}; got {dist!r}"
        )
    if dist == "normal" and not float(net.get("init_noise_std", 1.0)) > 0:
        raise ConfigError("ppo.network.init_noise_std must be > 0")
    if not float(net.get("mean_init_std", 0.0)) >= 0:
        raise ConfigError(f"ppo.network.mean_init_std must be >= 0, got {net.mean_init_std}")
    for key in ("policy_hidden_layer_sizes", "value_hidden_layer_sizes"):
        sizes = list(net[key])
        if not all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in sizes):
            raise ConfigError(f"ppo.network.{key} must be layer sizes >= 1, got {sizes}")
    _check_activation(str(net.activation))
    if cfg.train.evals_per_segment < 1:
        raise ConfigError("train.evals_per_segment must be >= 1")
    if cfg.train.checkpoint_every < 1:
        raise ConfigError("train.checkpoint_every must be >= 1 env step")
    if int(cfg.train.log_every) < 0:
        raise ConfigError(
            f"train.log_every must be >= 1 env step, or 0 for none, got {cfg.train.log_every}"
        )
    if float(cfg.train.get("time_limit_s", 0.0)) < 0:
        raise ConfigError("train.time_limit_s must be >= 0 s (0: no limit)")


# PPO numbers outside these ranges make Brax learn nothing, diverge or fail deep inside JAX:
# key -> (range as printed, test)
_PPO_RANGES = {
    "learning_rate": ("> 0", lambda v: v > 0),
    "late_learning_rate": (">= 0 (0: none)", lambda v: v >= 0),
    "late_learning_rate_from": (">= 0 env steps", lambda v: v >= 0),
    "entropy_cost": (">= 0", lambda v: v >= 0),
    "discounting": ("in (0, 1]", lambda v: 0 < v <= 1),
    "gae_lambda": ("in [0, 1]", lambda v: 0 <= v <= 1),
    "clipping_epsilon": ("> 0", lambda v: v > 0),
    "reward_scaling": ("> 0", lambda v: v > 0),
    "max_grad_norm": ("> 0", lambda v: v > 0),
}


def _check_ppo_numbers(p: ConfigDict) -> None:
    """Reject PPO hyperparameters outside their meaningful range, naming the key."""
    import math

    for key, (text, ok) in _PPO_RANGES.items():
        v = p.get(key)
        if v is None:  # absent, or max_grad_norm=None (no clipping)
            continue
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"ppo.{key} must be a finite number, got {v!r}")
        if not ok(v):
            raise ConfigError(f"ppo.{key} must be {text}, got {v}")


def _check_activation(name: str) -> None:
    from brax.training import networks as brax_networks

    if name not in brax_networks.ACTIVATION:
        raise ConfigError(
            f"ppo.network.activation must be one of "
            f"{', '.join(sorted(brax_networks.ACTIVATION))}; got {name!r}"
        )


def segment_learning_rate(p: ConfigDict, start_step: int) -> float:
    """Learning rate of the segment that starts at ``start_step`` env steps."""
    late = float(p.get("late_learning_rate", 0.0))  # (absent in configs written before it)
    if late > 0 and start_step >= int(p.get("late_learning_rate_from", 0)):
        return late
    return float(p.learning_rate)


def steps_per_update(cfg: ConfigDict) -> int:
    """Env steps collected per PPO update."""
    p = cfg.ppo
    return int(p.batch_size * p.num_minibatches * p.unroll_length)
