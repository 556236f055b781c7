"""Grasp-and-carry of the replayed reference (no policy) on held-out placements, with grasp-env
config overrides and optional exploration-like action noise.

    python benchmarks/grasp_replay.py                                   # prepared reference
    python benchmarks/grasp_replay.py --set prepare.enabled=false       # as retargeted
    python benchmarks/grasp_replay.py --noise 0.5 0.25 0.1 --episodes 48

``--noise S``: every step the action is tanh(S * N(0, 1)) per joint (x ``action.scale``
rad on the servo targets): what a PPO policy that starts as the replay explores with, for an
initial pre-tanh noise std S. Prints one summary line per setting; ``--json`` writes them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--reference", default=None, help="default: the bundled box lift")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--noise", type=float, nargs="*", default=[], help="pre-tanh noise stds")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_use_fusion_emitters=false")

    import jax
    import jax.numpy as jnp

    from moim.grasp.config import default_config
    from moim.grasp.evaluate import evaluate, make_eval_env, summary_line
    from moim.train.cli import GRASP_REFERENCE

    refs = [args.reference or GRASP_REFERENCE]
    env = make_eval_env(default_config(args.set), refs)
    rows = []
    for sigma in [None, *args.noise]:
        policy = None
        if sigma is not None:

            def policy(obs, key, sigma=sigma):
                # a new draw per step: fold the step's observation into the episode key
                salt = jnp.asarray(obs[0] * 1e6, jnp.int32) ^ jnp.asarray(obs[7] * 1e6, jnp.int32)
                noise = jax.random.normal(jax.random.fold_in(key, salt), (env.action_size,))
                return jnp.tanh(sigma * noise)

        t0 = time.time()
        summary, _, _ = evaluate(env, policy, args.episodes)
        label = "replay" if sigma is None else f"replay + noise {sigma}"
        print(f"{summary_line(label, summary)} ({time.time() - t0:.0f} s)", flush=True)
        rows.append({"noise": sigma, "overrides": args.set, **summary})
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
