"""Grasp evaluation on held-out object placements: success, drops, placement and tracking.

:func:`evaluate` runs ``num_episodes`` deterministic episodes of a controller in the grasp
env with evaluation starts (``eval_lead_frames`` control steps before each clip's grasp
frame) and objects drawn from a seed the training never uses (sizes, masses, frictions and
placement offsets from the config's randomisation ranges), spread evenly over the clips.

Per episode (alive = before the env's ``done``; carry window = alive steps from the first
grasp on while the reference hand is closed):

* ``grasped``: the object was held (both fingers on it, off the table) at some step;
* ``dropped``: the env's drop rule fired (held before, hand still closed, object farther
  than ``termination.drop_distance_m`` from the grasp site);
* ``success`` (grasp-and-carry): grasped, never dropped, and still held at the last step
  of the carry window;
* ``carry_ee_error_m``: mean flange error [m] over the steps the object is held;
* ``ee_error_m``: mean flange error [m] over all alive steps;
* ``place_error_m``: object-to-place-target distance [m] at the episode end, for episodes
  whose reference opens the hand inside the episode (else NaN).

Controllers: a trained policy (``policy_fn(obs, rng)``) and ``replay`` (zero residual: the
reference angles to the servos, the gripper following the reference hand state).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from ml_collections import ConfigDict

EVAL_SEED = 1_000_003  # training keys come from train.seed (small integers)


def eval_config(env_cfg: ConfigDict) -> ConfigDict:
    """The env config for evaluation: every episode starts eval_lead_frames before the grasp."""
    cfg = ConfigDict(env_cfg.to_dict())
    cfg.reference.random_start = False
    return cfg


def _zero_policy(action_size: int):
    import jax.numpy as jnp

    def act(obs, rng):
        return jnp.zeros(obs.shape[:-1] + (action_size,))

    return act


def rollouts(env, policy_fn: Callable, num_episodes: int, seed: int = EVAL_SEED) -> dict:
    """Batched deterministic episodes; returns numpy arrays (E, T, ...) and per-episode info."""
    import jax
    import jax.numpy as jnp

    n_clips = int(env.bank.num_clips)
    clips = jnp.arange(num_episodes, dtype=jnp.int32) % n_clips
    keys = jax.random.split(jax.random.PRNGKey(seed), num_episodes)
    steps = int(env.config.episode_length)

    def episode(key, clip):
        state = env.reset_at(key, clip)

        def body(carry, _):
            s, alive = carry
            a = policy_fn(s.obs, key)
            s2 = env.step(s, a)
            row = {
                "alive": alive,
                "grasped": s2.metrics["grasped"],
                "dropped": s2.metrics["dropped"],
                "ee_error_m": s2.metrics["ee_error_m"],
                "place_error_m": s2.metrics["place_error_m"],
                "object_lift_m": s2.metrics["object_lift_m"],
                "closed_ref": env.closed[
                    clip, jnp.minimum(s.info["frame"], env.bank.lengths[clip] - 1)
                ],
                "frame": s.info["frame"],
                "qpos": s2.pipeline_state.qpos,
            }
            return (s2, alive * (1.0 - s2.done)), row

        _, rows = jax.lax.scan(body, (state, jnp.ones(())), None, length=steps)
        info = {
            "clip": clip,
            "qpos0": state.pipeline_state.qpos,
            "obj_size": state.info["obj_size"],
            "obj_mass": state.info["obj_mass"],
            "obj_friction": state.info["obj_friction"],
            "table_z": state.info["table_z"],
            "start_frame": state.info["frame"] - 1,
        }
        return rows, info

    rows, info = jax.jit(jax.vmap(episode))(keys, clips)
    out = {k: np.asarray(v) for k, v in rows.items()}
    out.update({k: np.asarray(v) for k, v in info.items()})
    return out


def episode_metrics(r: dict, release_frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per-episode metrics (see the module docstring) from :func:`rollouts` arrays."""
    alive = r["alive"] > 0.5  # (E, T)
    held = (r["grasped"] > 0.5) & alive
    ever = held.any(axis=1)
    first = np.where(ever, held.argmax(axis=1), alive.shape[1])
    t = np.arange(alive.shape[1])[None]
    window = alive & (t >= first[:, None]) & (r["closed_ref"] > 0.5)
    has_window = window.any(axis=1)
    last = np.where(has_window, alive.shape[1] - 1 - window[:, ::-1].argmax(axis=1), 0)
    held_at_end = held[np.arange(len(last)), last] & has_window
    dropped = ((r["dropped"] > 0.5) & alive).any(axis=1)
    n_alive = np.maximum(alive.sum(axis=1), 1)
    n_held = held.sum(axis=1)
    carry = np.where(
        n_held > 0, (r["ee_error_m"] * held).sum(axis=1) / np.maximum(n_held, 1), np.nan
    )
    last_alive = np.maximum(alive.sum(axis=1) - 1, 0)
    released = r["frame"][np.arange(len(last_alive)), last_alive] > release_frames[r["clip"]]
    place = np.where(released, r["place_error_m"][np.arange(len(last_alive)), last_alive], np.nan)
    return {
        "grasped": ever,
        "dropped": dropped,
        "success": ever & ~dropped & held_at_end,
        "carry_ee_error_m": carry,
        "ee_error_m": (r["ee_error_m"] * alive).sum(axis=1) / n_alive,
        "place_error_m": place,
        "steps": alive.sum(axis=1),
        "max_lift_m": np.where(held, r["object_lift_m"], -np.inf).max(axis=1),
    }


def summarise(m: dict[str, np.ndarray]) -> dict[str, Any]:
    """Rates and means over episodes (NaN-aware; None where no episode qualifies)."""

    def mean(x):
        x = np.asarray(x, float)
        x = x[np.isfinite(x)]
        return float(x.mean()) if x.size else None

    return {
        "episodes": int(len(m["success"])),
        "success_rate": float(np.mean(m["success"])),
        "grasp_rate": float(np.mean(m["grasped"])),
        "drop_rate": float(np.mean(m["dropped"])),
        "carry_ee_error_m": mean(m["carry_ee_error_m"]),
        "ee_error_m": mean(m["ee_error_m"]),
        "place_error_m": mean(m["place_error_m"]),
        "placed_episodes": int(np.isfinite(np.asarray(m["place_error_m"], float)).sum()),
    }


def summary_line(label: str, s: dict[str, Any]) -> str:
    """One printed line of a :func:`summarise` dict (rates in %, errors in cm)."""

    def cm(x):
        return "n/a" if x is None else f"{100 * x:.2f} cm"

    return (
        f"{label}: grasp-and-carry success {100 * s['success_rate']:.0f}% of {s['episodes']} "
        f"held-out placements (grasped {100 * s['grasp_rate']:.0f}%, dropped "
        f"{100 * s['drop_rate']:.0f}%), ee error while carrying {cm(s['carry_ee_error_m'])}, "
        f"overall {cm(s['ee_error_m'])}"
    )


def make_eval_env(env_cfg: ConfigDict, references: Sequence[Any]):
    """The grasp env of ``env_cfg`` in evaluation mode (:func:`eval_config`)."""
    from moim.grasp.env import make_env

    return make_env(eval_config(env_cfg), references)


def evaluate(
    env, policy_fn: Callable | None, num_episodes: int = 100, seed: int = EVAL_SEED
) -> tuple[dict[str, Any], dict, dict]:
    """(summary, per-episode metrics, rollout arrays) of ``policy_fn`` (None: replay) in
    ``env`` (made by :func:`make_eval_env`)."""
    pol = policy_fn or _zero_policy(env.action_size)
    r = rollouts(env, pol, num_episodes, seed)
    m = episode_metrics(r, np.asarray(env.release_frame))
    return summarise(m), m, r


def final_evaluation(env_cfg: ConfigDict, references: Sequence[Any], run_dir: Path) -> dict:
    """What ``moim.train`` writes into final.json for a grasp run: the saved policy and the
    replay baseline on 100 held-out placements."""
    from moim.train.policy_io import load_policy

    policy_fn, _ = load_policy(run_dir)
    env = make_eval_env(env_cfg, references)
    out: dict[str, Any] = {"grasp": {}}
    for label, pol in (("policy", policy_fn), ("replay", None)):
        out["grasp"][label], _, _ = evaluate(env, pol)
    return out
