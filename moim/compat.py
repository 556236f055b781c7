"""Compatibility shims between pinned libraries, applied explicitly (never at import).

Brax 0.14.2's PPO calls ``jax.device_put_replicated(x, devices)``, which JAX removed (absent
in the CPU's 0.10.2 and the H100's 0.11.2). :func:`install` defines it when missing; the
training entry point calls it before ``ppo.train``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


def device_put_replicated(x: Any, devices: Sequence[Any]) -> Any:
    """Copy every leaf of ``x`` to each device: leaves get a leading axis of
    ``len(devices)``, one copy per device, sharded along it (what ``jax.pmap`` consumes)."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    devices = list(devices)
    if not devices:
        raise ValueError("device_put_replicated needs at least one device")
    sharding = NamedSharding(Mesh(np.array(devices), ("devices",)), PartitionSpec("devices"))

    def put(leaf: Any) -> Any:
        leaf = jnp.asarray(leaf)
        shards = [jax.device_put(leaf[None], d) for d in devices]
        return jax.make_array_from_single_device_arrays(
            (len(devices), *leaf.shape), sharding, shards
        )

    return jax.tree_util.tree_map(put, x)


def install() -> list[str]:
    """Add the missing JAX functions Brax needs; returns the names that were added."""
    import jax

    added = []
    if not hasattr(jax, "device_put_replicated"):
        jax.device_put_replicated = device_put_replicated  # type: ignore[attr-defined]
        added.append("jax.device_put_replicated")
    return added
