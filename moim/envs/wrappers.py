"""Training wrappers: Brax's vmap + episode wrappers, and a reset that samples a new episode.

Brax's ``AutoResetWrapper`` restores the *first* state of each env slot when it is done, so
every slot would replay one start frame forever and ``State.info`` (frame index, smoothed
targets) would not be reset at all. :class:`ResampleOnDone` instead calls the env's
``reset`` with a fresh key from ``info["rng"]`` and swaps in the whole new state.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper
from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

# Keys that Brax's EpisodeWrapper keeps in State.info across resets.
_EPISODE_KEYS = ("steps", "truncation", "episode_done", "episode_metrics")


class ResampleOnDone(Wrapper):
    """On ``done``, replace the batched state by a fresh ``reset`` (new clip, start frame)."""

    def __init__(self, env: Env, base_env: Env):
        super().__init__(env)
        self._base = base_env

    def reset(self, rng: jax.Array) -> State:
        return self.env.reset(rng)

    def step(self, state: State, action: jax.Array) -> State:
        if "steps" in state.info:
            state.info["steps"] = jnp.where(state.done, 0.0, state.info["steps"])
        state = state.replace(done=jnp.zeros_like(state.done))
        state = self.env.step(state, action)
        keys = jax.vmap(jax.random.split)(state.info["rng"])  # (B, 2, 2)
        fresh = jax.vmap(self._base.reset)(keys[:, 1])
        fresh.info["rng"] = keys[:, 0]
        done = state.done

        def pick(new, old):
            d = jnp.reshape(done, done.shape + (1,) * (old.ndim - done.ndim)).astype(bool)
            return jnp.where(d, new, old)

        info = dict(state.info)
        for k, v in fresh.info.items():
            info[k] = jax.tree.map(pick, v, state.info[k])
        return state.replace(
            pipeline_state=jax.tree.map(pick, fresh.pipeline_state, state.pipeline_state),
            obs=pick(fresh.obs, state.obs),
            info=info,
        )


def wrap_for_training(
    env: Env, episode_length: int = 1000, action_repeat: int = 1, randomization_fn=None
) -> Wrapper:
    """Drop-in for ``brax.envs.training.wrap`` (``wrap_env_fn`` of ``ppo.train``)."""
    if randomization_fn is not None:
        raise ValueError("use the env's own randomize.* settings, not a randomization_fn")
    return ResampleOnDone(EpisodeWrapper(VmapWrapper(env), episode_length, action_repeat), env)
