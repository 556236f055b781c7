"""The trained policy on disk: ``policy.msgpack`` (flax-serialised parameters) +
``policy.json`` (network, normaliser, observation/action sizes) + ``config.json``.

``load_policy(run_dir)`` works on a run folder and on a shipped policy folder
(``data/policies/<name>/``) alike and returns ``(policy_fn(obs, rng) -> action, config)``.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ml_collections import ConfigDict

from moim.errors import InputError
from moim.io import atomic_write, write_json

POLICY_FORMAT = "moim.policy"
POLICY_VERSION = 1
# Brax PPO action distributions: "tanh_normal" (tanh of a Gaussian, bounded) or "normal"
# (a Gaussian with a learned state-independent std; the envs clip actions to [-1, 1])
DISTRIBUTIONS = ("tanh_normal", "normal")


def network_factory(network: ConfigDict | dict[str, Any]):
    """A ``make_ppo_networks`` partial from the ``ppo.network`` settings."""
    import jax
    from brax.training import networks as brax_networks
    from brax.training.agents.ppo import networks as ppo_networks

    net = dict(network)
    if net["activation"] not in brax_networks.ACTIVATION:
        raise InputError(
            None,
            f"unknown activation {net['activation']!r}; known: "
            f"{', '.join(sorted(brax_networks.ACTIVATION))}",
        )
    dist = net.get("distribution", "tanh_normal")
    if dist not in DISTRIBUTIONS:
        raise InputError(
            None, f"unknown ppo.network.distribution {dist!r}; known: {', '.join(DISTRIBUTIONS)}"
        )
    kwargs: dict[str, Any] = {"distribution_type": dist}
    if dist == "normal":
        # a learned per-action std starting at init_noise_std (log-parametrised: stays > 0)
        kwargs.update(noise_std_type="log", init_noise_std=float(net.get("init_noise_std", 1.0)))
        if float(net.get("mean_init_std", 0.0)) > 0:
            # action mean starts near 0: a residual policy starts as the replay of the reference
            kwargs.update(
                mean_kernel_init_fn=jax.nn.initializers.normal,
                mean_kernel_init_kwargs={"stddev": float(net["mean_init_std"])},
            )
    # "tanh_normal": Brax's plain MLP with loc and a softplus scale per action; it has no
    # initial-std or mean-init settings (configs saved with such keys load unchanged)
    make = ppo_networks.make_ppo_networks
    if "mean_kernel_init_fn" not in kwargs:
        # compiled as one program, a normal init scaled by its stddev rounds differently (1
        # ulp on the CPU); Brax's (lecun) uniform inits stay bitwise the same
        make = _with_jitted_init(make)
    return functools.partial(
        make,
        policy_hidden_layer_sizes=tuple(net["policy_hidden_layer_sizes"]),
        value_hidden_layer_sizes=tuple(net["value_hidden_layer_sizes"]),
        activation=brax_networks.ACTIVATION[net["activation"]],
        **kwargs,
    )


def _with_jitted_init(make_networks: Callable) -> Callable:
    """``make_networks`` whose networks initialise in one compiled program each. Brax's
    ``ppo.train`` calls ``init`` eagerly: each layer's ops then compile one by one (~30
    small programs, 2.9 s on an H200 before the training step could start); the values of
    Brax's uniform inits are the same (checked bitwise on the CPU). The signature stays
    ``make_networks``'s, which Brax's checkpoints record."""
    import dataclasses

    import jax

    @functools.wraps(make_networks)
    def make(*args, **kwargs):
        nets = make_networks(*args, **kwargs)
        return nets.replace(
            policy_network=dataclasses.replace(
                nets.policy_network, init=jax.jit(nets.policy_network.init)
            ),
            value_network=dataclasses.replace(
                nets.value_network, init=jax.jit(nets.value_network.init)
            ),
        )

    return make


def _networks(meta: dict[str, Any]):
    from brax.training.acme import running_statistics
    from brax.training.types import identity_observation_preprocessor

    normalize = (
        running_statistics.normalize
        if meta["normalize_observations"]
        else identity_observation_preprocessor
    )
    return network_factory(meta["network"])(
        meta["observation_size"], meta["action_size"], preprocess_observations_fn=normalize
    )


def save_policy(
    folder: str | Path,
    params: Any,
    *,
    config: ConfigDict,
    observation_size: int,
    action_size: int,
    steps: int,
) -> Path:
    """Write ``policy.msgpack`` and ``policy.json`` (and ``config.json``) into ``folder``."""
    from flax import serialization

    folder = Path(folder)
    meta = {
        "format": POLICY_FORMAT,
        "version": POLICY_VERSION,
        "observation_size": int(observation_size),
        "action_size": int(action_size),
        "normalize_observations": bool(config.ppo.normalize_observations),
        "network": config.ppo.network.to_dict(),
        "env_steps": int(steps),
        "params": "(normalizer RunningStatisticsState, policy params, value params)",
    }
    data = serialization.msgpack_serialize(serialization.to_state_dict(tuple(params)))
    atomic_write(folder / "policy.msgpack", lambda p: p.write_bytes(data))
    write_json(folder / "policy.json", meta)
    if not (folder / "config.json").exists():
        write_json(folder / "config.json", json.loads(config.to_json()))
    return folder


def save_untrained_policy(folder: str | Path, config: ConfigDict, env: Any) -> Path:
    """A policy folder with the network's initial parameters for ``env`` and ``config``
    (what training would start from): for checking evaluation and tooling without training."""
    meta = {
        "observation_size": env.observation_size,
        "action_size": env.action_size,
        "normalize_observations": bool(config.ppo.normalize_observations),
        "network": config.ppo.network.to_dict(),
    }
    _, params = _template(meta)
    return save_policy(
        folder,
        params,
        config=config,
        observation_size=env.observation_size,
        action_size=env.action_size,
        steps=0,
    )


def _template(meta: dict[str, Any]):
    import jax
    import jax.numpy as jnp
    from brax.training.acme import running_statistics, specs

    nets = _networks(meta)
    k1, k2 = jax.random.split(jax.random.PRNGKey(0))
    norm = running_statistics.init_state(
        specs.Array((meta["observation_size"],), jnp.dtype("float32"))
    )
    return nets, (norm, nets.policy_network.init(k1), nets.value_network.init(k2))


def load_params(folder: str | Path) -> tuple[Any, dict[str, Any], ConfigDict]:
    """(params, policy meta, run config) of a policy folder; clear errors for bad folders."""
    folder = Path(folder)
    from flax import serialization

    for name in ("policy.json", "policy.msgpack", "config.json"):
        if not (folder / name).exists():
            raise InputError(folder, f"not a policy folder: {name} is missing")
    try:
        meta = json.loads((folder / "policy.json").read_text())
        config = ConfigDict(json.loads((folder / "config.json").read_text()))
    except json.JSONDecodeError as e:
        raise InputError(folder, f"unreadable policy.json/config.json: {e}") from None
    if meta.get("format") != POLICY_FORMAT or meta.get("version") != POLICY_VERSION:
        raise InputError(
            folder / "policy.json", f"expected {POLICY_FORMAT} version {POLICY_VERSION}"
        )
    _, template = _template(meta)
    try:
        state = serialization.msgpack_restore((folder / "policy.msgpack").read_bytes())
        params = serialization.from_state_dict(template, state)
    except Exception as e:  # msgpack errors, shape/key mismatches
        raise InputError(folder / "policy.msgpack", f"cannot restore parameters: {e}") from None
    return params, meta, config


def load_policy(
    run_dir: str | Path, deterministic: bool = True
) -> tuple[Callable[[Any, Any], Any], ConfigDict]:
    """``(policy_fn(obs, rng) -> action in [-1, 1], run config)`` of a run or policy folder.

    ``policy_fn`` is jitted; ``deterministic`` uses the mean action (tanh of the mean).
    """
    import jax
    from brax.training.agents.ppo import networks as ppo_networks

    params, meta, config = load_params(run_dir)
    nets = _networks(meta)
    inference = ppo_networks.make_inference_fn(nets)(params, deterministic=deterministic)

    @jax.jit
    def policy_fn(obs, rng):
        return inference(obs, rng)[0]

    return policy_fn, config
