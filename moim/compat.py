"""Compatibility shims between pinned libraries, applied explicitly (never at import).

Brax 0.14.2's PPO calls ``jax.device_put_replicated(x, devices)``, which JAX removed (absent
in the CPU's 0.10.2 and the H100's 0.11.2). :func:`install` defines it when missing; the
training entry point calls it before ``ppo.train``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

# The axis name of Brax PPO's pmap (``_PMAP_AXIS_NAME`` in brax/training/agents/ppo/train.py).
# pmap's outputs carry a mesh with this axis name; replicated inputs must carry the same one,
# or the training step and the evaluation compile a second time (~70 s on an H100) when the
# first epoch's outputs come back with a different sharding.
BRAX_PMAP_AXIS = "i"


def device_put_replicated(x: Any, devices: Sequence[Any]) -> Any:
    """Copy every leaf of ``x`` to each device: leaves get a leading axis of
    ``len(devices)``, one copy per device, sharded along it exactly as ``jax.pmap`` with
    axis name :data:`BRAX_PMAP_AXIS` returns its outputs (the copies are made by such a
    pmap, so their types, shardings included, equal those of Brax's later training states)."""
    import jax
    import jax.numpy as jnp

    devices = list(devices)
    if not devices:
        raise ValueError("device_put_replicated needs at least one device")
    stacked = jax.tree_util.tree_map(lambda leaf: jnp.stack([jnp.asarray(leaf)] * len(devices)), x)
    return jax.pmap(lambda t: t, axis_name=BRAX_PMAP_AXIS, devices=devices)(stacked)


def install() -> list[str]:
    """Add the missing JAX functions Brax needs; returns the names that were added."""
    import jax

    added = []
    if not hasattr(jax, "device_put_replicated"):
        jax.device_put_replicated = device_put_replicated  # type: ignore[attr-defined]
        added.append("jax.device_put_replicated")
    return added
