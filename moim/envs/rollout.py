"""Evaluation rollouts: run a policy over a whole reference clip, no early termination.

``rollout(env, policy_fn, reference_index=0)`` steps the env under ``jax.lax.scan`` from a
chosen start frame to the end of the clip and returns a :class:`moim.motion.rollout.Rollout`
whose row ``t`` is the robot after control step ``t`` next to the reference frame it was
scored against. ``replay_policy(env)`` is the "PD replay" baseline: the servos receive the
reference itself (zero residual for residual actions, q_ref / scale for absolute ones).
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from moim.envs.imitation import ImitationEnv
from moim.envs.reference_bank import ReferenceBank
from moim.motion.rollout import Rollout

PolicyFn = Callable[[jax.Array, jax.Array], jax.Array]  # (obs, rng) -> action in [-1, 1]

# Control steps per call of the compiled scan. A rollout runs its clip in chunks of this many
# steps (the last one padded and cut), so one program serves clips of every length: compiled
# per length, each program held its own copy of the env's reference bank, and the final
# evaluation of a fourteen-motion run (16 augmented copies each) ran out of 24 GiB.
CHUNK_STEPS = 128


def _with_bank(env: ImitationEnv, bank: ReferenceBank) -> ImitationEnv:
    """A shallow copy of ``env`` that reads its reference bank from ``bank``.

    The rollout programs take the bank (a pytree) as an argument this way instead of closing
    over it: closed over, JAX embeds it in the program as a constant, so each program and each
    of its persistent-cache entries held a copy (~0.6 GB for the fourteen-motion bank, then
    padded) and XLA spent its compile time folding through it (BENCHMARKS.md, "Evaluation")."""
    local = copy.copy(env)
    local.__dict__["bank"] = bank
    return local


def replay_policy(env: ImitationEnv) -> Callable[[Any, jax.Array], jax.Array]:
    """The PD-replay baseline as a policy of the env state: the servos get the reference
    frame being scored (zero residual, or q_ref / scale for absolute actions). The env's own
    ``action.smoothing`` still applies: build the env with ``action.smoothing=1`` for the
    unsmoothed replay. :func:`rollout` passes it the state (and the bank) instead of the
    observation."""
    na, scale = env.action_size, float(env.config.action.scale)
    residual = env.config.action.kind == "residual"

    def act(state, rng, bank) -> jax.Array:
        if residual:
            return jnp.zeros(na)
        return bank.qpos[bank.row(state.info["clip"], state.info["frame"]), :na] / scale

    act.needs_state = True  # type: ignore[attr-defined]
    return act


def _scan_fn(env: ImitationEnv, policy_fn) -> Callable:
    """``jit(scan(step))`` over :data:`CHUNK_STEPS` steps for (env, policy), built once and
    kept on the env, so rollouts of any clip (and repeated evaluations) do not compile again.
    It takes the env's reference bank as its first argument (:func:`_with_bank`)."""
    cache = env.__dict__.setdefault("_rollout_fns", {})
    key = id(policy_fn)
    if key in cache and cache[key][0] is policy_fn:
        return cache[key][1]
    needs_state = getattr(policy_fn, "needs_state", False)

    def run(bank, state, keys):
        local = _with_bank(env, bank)

        def body(state, rng):
            if needs_state:
                action = policy_fn(state, rng, local.bank)
            else:
                action = policy_fn(state.obs, rng)
            k = jnp.minimum(state.info["frame"], local.bank.lengths[state.info["clip"]] - 1)
            nxt = local.step(state, action)
            row = local.robot_state(nxt.pipeline_state)
            row["frame"] = k
            row["reward_terms"] = {
                n[len("reward/") :]: v for n, v in nxt.metrics.items() if n.startswith("reward/")
            }
            return nxt, row

        return jax.lax.scan(body, state, keys)

    fn = jax.jit(run)
    cache[key] = (policy_fn, fn)  # the policy is kept alive, so its id stays unique
    return fn


def rollout(
    env: ImitationEnv,
    policy_fn,
    reference_index: int = 0,
    start_frame: int = 0,
    num_steps: int | None = None,
    deterministic: bool = True,
    seed: int = 0,
    meta: dict[str, Any] | None = None,
) -> Rollout:
    """Run ``policy_fn(obs, rng) -> action`` (or a :func:`replay_policy`) over one clip.

    ``num_steps`` defaults to the rest of the clip. Early termination is ignored (the env
    never resets here). ``deterministic`` is recorded in ``meta``; pass a deterministic
    policy (e.g. ``load_policy(run)``'s) for reproducible rollouts.
    """
    if not 0 <= reference_index < env.bank.num_clips:
        raise IndexError(f"reference_index {reference_index} not in [0, {env.bank.num_clips})")
    length = int(env.bank.lengths[reference_index])
    if not 0 <= start_frame < length - 1:
        raise IndexError(f"start_frame {start_frame} not in [0, {length - 1})")
    available = length - start_frame - env._lead
    num_steps = available if num_steps is None else min(int(num_steps), available)
    if "_reset_at_jit" not in env.__dict__:
        env.__dict__["_reset_at_jit"] = jax.jit(
            lambda bank, *a, noise: _with_bank(env, bank).reset_at(*a, noise=noise),
            static_argnames=("noise",),
        )
    state0 = env.__dict__["_reset_at_jit"](
        env.bank, reference_index, start_frame, jax.random.PRNGKey(seed), noise=False
    )

    keys = jax.random.split(jax.random.PRNGKey(seed), num_steps)
    chunks = -(-num_steps // CHUNK_STEPS)
    pad = chunks * CHUNK_STEPS - num_steps  # steps past the clip's end, run and then cut
    keys = jnp.concatenate([keys, jnp.repeat(keys[-1:], pad, axis=0)])
    scan = _scan_fn(env, policy_fn)
    state, parts = state0, []
    for c in range(chunks):
        state, part = scan(env.bank, state, keys[c * CHUNK_STEPS : (c + 1) * CHUNK_STEPS])
        parts.append(jax.device_get(part))
    rows = jax.tree.map(lambda *xs: np.concatenate(xs)[:num_steps], *parts)
    frames = rows["frame"]
    clip = reference_index
    bank = env.bank
    rows_of_clip = bank.clip_rows(clip)
    return Rollout(
        dt=env.dt,
        qpos=rows["qpos"],
        qvel=rows["qvel"],
        torque=rows["torque"],
        torque_limit=env.torque_limit,
        site_pos=rows["site_pos"],
        link_pos=rows["link_pos"],
        ref_qpos=np.asarray(bank.qpos[rows_of_clip])[frames],
        ref_qvel=np.asarray(bank.qvel[rows_of_clip])[frames],
        ref_site_pos=np.asarray(bank.site_pos[rows_of_clip])[frames],
        ref_link_pos=np.asarray(bank.link_pos[rows_of_clip])[frames],
        reward_terms={k: np.asarray(v) for k, v in rows["reward_terms"].items()},
        meta={
            "reference": bank.names[clip],
            "reference_index": clip,
            "start_frame": start_frame,
            "preset": env.config.preset,
            "deterministic": deterministic,
            "frames": [int(frames[0]), int(frames[-1])],
            **(meta or {}),
        },
    )
