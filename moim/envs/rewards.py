"""Reward terms: each function returns ``{name: value}``; the env weights them by
``config.reward.scales[name]`` and logs each as ``metrics["reward/<name>"]``.

Study terms are the negative errors of the study (0 at zero error, more negative with
error); improved terms are Gaussian kernels exp(-(error / sigma)^2) in [0, 1], 1 at zero
error. Errors are reference minus robot, in [rad], [rad/s] or [m].
"""

from __future__ import annotations

from collections.abc import Mapping

import jax.numpy as jnp


def study_terms(
    q_err: jnp.ndarray, step_vel_err: jnp.ndarray, ee_err: jnp.ndarray, joint_weights: jnp.ndarray
) -> dict[str, jnp.ndarray]:
    """joint_pos = -sum_j c_j |q_ref - q|; joint_vel = -sum_j c_j |per-step velocity error|;
    ee_pos = -|x_ee_ref - x_ee| [m]. With the study's scales 1, 0.1, 100 their weighted sum
    is the study's reward."""
    return {
        "joint_pos": -jnp.sum(joint_weights * jnp.abs(q_err)),
        "joint_vel": -jnp.sum(joint_weights * jnp.abs(step_vel_err)),
        "ee_pos": -jnp.linalg.norm(ee_err),
    }


def kernel(sq_error: jnp.ndarray, sigma: float) -> jnp.ndarray:
    """exp(-sq_error / sigma^2): 1 at zero error, 1/e at error = sigma."""
    return jnp.exp(-sq_error / (sigma * sigma))


def improved_terms(
    q_err: jnp.ndarray,
    dq_err: jnp.ndarray,
    ee_err: jnp.ndarray,
    link_err: jnp.ndarray,
    action_delta: jnp.ndarray,
    ddq_err: jnp.ndarray,
    joint_weights: jnp.ndarray,
    sigmas: Mapping[str, float],
) -> dict[str, jnp.ndarray]:
    """Bounded terms in [0, 1]. q_err, dq_err (J,); ee_err (3,) [m]; link_err (L, 3) [m] at
    the elbow and wrist sites; action_delta (A,) change of the policy action since the last
    step; ddq_err (J,) [rad/s^2] reference minus robot joint acceleration over the control
    step (a servo that chatters at the control rate has a large one)."""
    return {
        "joint_pos": kernel(jnp.sum(joint_weights * q_err**2), sigmas["joint_pos"]),
        "joint_vel": kernel(jnp.sum(joint_weights * dq_err**2), sigmas["joint_vel"]),
        "ee_pos": kernel(jnp.sum(ee_err**2), sigmas["ee_pos"]),
        "links": kernel(jnp.mean(jnp.sum(link_err**2, axis=-1)), sigmas["links"]),
        "action_rate": kernel(jnp.sum(action_delta**2), sigmas["action_rate"]),
        "joint_acc": kernel(jnp.sum(joint_weights * ddq_err**2), sigmas["joint_acc"]),
    }
