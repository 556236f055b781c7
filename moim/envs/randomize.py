"""Domain randomisation per episode: servo gains (kp, kv) and link masses/inertias.

Factors are drawn at reset (uniform in the configured ranges, one per actuator or body) and
kept in ``State.info``; every step builds the randomised MJX model from them. With
``randomize.enabled = false`` the factors are 1 and the nominal model is used unchanged.
"""

from __future__ import annotations

import jax
from ml_collections import ConfigDict
from mujoco import mjx


def sample_scales(rng: jax.Array, cfg: ConfigDict, model: mjx.Model) -> dict[str, jax.Array]:
    """``kp_scale``, ``kv_scale`` (nu,) and ``mass_scale`` (nbody,) factors."""
    if not cfg.enabled:
        return {}
    k1, k2, k3 = jax.random.split(rng, 3)

    def draw(key: jax.Array, bounds, n: int) -> jax.Array:
        lo, hi = bounds
        return jax.random.uniform(key, (n,), minval=lo, maxval=hi)

    return {
        "kp_scale": draw(k1, cfg.kp_scale, model.nu),
        "kv_scale": draw(k2, cfg.kv_scale, model.nu),
        "mass_scale": draw(k3, cfg.mass_scale, model.nbody),
    }


def randomized_model(model: mjx.Model, info: dict, cfg: ConfigDict) -> mjx.Model:
    """The model with the episode's factors applied (position servos: force =
    kp (target - q) - kv dq, so gainprm[0] = kp, biasprm[1] = -kp, biasprm[2] = -kv)."""
    if not cfg.enabled:
        return model
    kp, kv, ms = info["kp_scale"], info["kv_scale"], info["mass_scale"]
    gain = model.actuator_gainprm.at[:, 0].multiply(kp)
    bias = model.actuator_biasprm.at[:, 1].multiply(kp).at[:, 2].multiply(kv)
    return model.replace(
        actuator_gainprm=gain,
        actuator_biasprm=bias,
        body_mass=model.body_mass * ms,
        body_inertia=model.body_inertia * ms[:, None],
    )
