"""Observations: pure functions of robot and reference quantities (base frame, SI units)."""

from __future__ import annotations

import jax.numpy as jnp

_EPS = 1e-8


def zscore(x: jnp.ndarray) -> jnp.ndarray:
    """(x - mean(x)) / std(x) over the whole vector (std floored at 1e-8)."""
    return (x - jnp.mean(x)) / jnp.maximum(jnp.std(x), _EPS)


def study_observation(
    q_ref: jnp.ndarray,
    q: jnp.ndarray,
    step_vel_ref: jnp.ndarray,
    step_vel: jnp.ndarray,
    ee_ref: jnp.ndarray,
    ee: jnp.ndarray,
    normalise: str = "whole",
) -> jnp.ndarray:
    """The study's 21 values [q_ref, q_ref - q, dq_ref - dq, x_ee_ref - x_ee].

    q_ref, q (6,) [rad]; step_vel_ref, step_vel (6,) per-step differences
    q[t] - q[t-1] [rad per control step] (the study's "velocity"); ee_ref, ee (3,) [m].
    ``normalise``: "whole" z-scores the 21 values as one vector (what the study's code does),
    "per_part" z-scores each of the four parts by its own mean and std, "none" keeps them.
    """
    parts = [q_ref, q_ref - q, step_vel_ref - step_vel, ee_ref - ee]
    if normalise == "per_part":
        return jnp.concatenate([zscore(p) for p in parts])
    obs = jnp.concatenate(parts)
    return zscore(obs) if normalise == "whole" else obs


def improved_observation(
    q: jnp.ndarray,
    dq: jnp.ndarray,
    q_ref_future: jnp.ndarray,
    dq_ref: jnp.ndarray,
    ee_err: jnp.ndarray,
    elbow_err: jnp.ndarray,
    last_action: jnp.ndarray,
    servo_target: jnp.ndarray | None = None,
) -> jnp.ndarray:
    """Robot state, upcoming reference and tracking errors, as one vector.

    q, dq (J,) [rad], [rad/s]; q_ref_future (F, J) [rad] reference frames ahead (their
    differences to q are observed); dq_ref (J,) [rad/s] reference velocity of the next frame;
    ee_err, elbow_err (3,) [m] reference minus robot; last_action (A,) in [-1, 1];
    servo_target (J,) [rad], optional: the servos' current (low-passed) targets, observed as
    their difference to q. Size J + J + F J + J + 3 + 3 + A (+ J).
    """
    parts = [q, dq, (q_ref_future - q).ravel(), dq_ref, ee_err, elbow_err, last_action]
    if servo_target is not None:
        parts.append(servo_target - q)
    return jnp.concatenate(parts)
