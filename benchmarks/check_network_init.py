"""Whether moim's jitted network init gives Brax's values on this machine's default device.

    python benchmarks/check_network_init.py          # on the GPU machine: after gpu_session.sh

moim's network factory (``moim.train.policy_io.network_factory``) compiles each network's
``init`` as one program; Brax's ``make_ppo_networks`` runs it op by op. For the presets whose
policy keeps Brax's uniform inits (improved, study), both initialise the policy and value
networks from one key; the script prints, per preset, the device, whether every parameter is
bitwise equal, and the largest difference, and exits 1 if any differs. The CPU case is a test
(``tests/test_train.py::test_initial_policy_matches_its_network_settings``).
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def main() -> int:
    import jax
    import numpy as np
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import networks as ppo_networks

    from moim.train.config import default_config
    from moim.train.policy_io import network_factory

    differs = False
    for preset in ("improved", "study"):
        factory = network_factory(default_config(preset, "gpu").ppo.network)
        brax_factory = functools.partial(ppo_networks.make_ppo_networks, **factory.keywords)
        key = jax.random.PRNGKey(3)
        leaves = []
        for make in (factory, brax_factory):
            nets = make(40, 7, preprocess_observations_fn=running_statistics.normalize)
            params = (nets.policy_network.init(key), nets.value_network.init(key))
            leaves.append([np.asarray(x) for x in jax.tree_util.tree_leaves(params)])
        equal = all(np.array_equal(a, b) for a, b in zip(*leaves, strict=True))
        largest = max(float(np.max(np.abs(a - b))) for a, b in zip(*leaves, strict=True))
        differs |= not equal
        print(f"init_bitwise {preset} {jax.devices()[0].device_kind}: {equal} (largest {largest})")
    return 1 if differs else 0


if __name__ == "__main__":
    raise SystemExit(main())
