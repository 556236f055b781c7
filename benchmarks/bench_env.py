"""Env steps/s of the MJX imitation env vs batch size and substeps (jit(vmap(step)) loop).

    python benchmarks/bench_env.py                       # CPU flag on (as training sets it)
    python benchmarks/bench_env.py --no-cpu-flag         # JAX/XLA defaults
    python benchmarks/bench_env.py --batch 64 128 256 --substeps 1 5 20 --steps 20

Prints one line per (batch, substeps): compile time [s], env (control) steps/s and physics
steps/s (= env steps/s x substeps). The reference is the study's own sample (``--preset
grasp``: the grasp env on the bundled box lift).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time


def env_throughput(preset: str, batches: list[int], substeps: list[int], steps: int) -> list:
    """jit(vmap(env.step)) at each batch x substeps, zero actions: one dict per setting with
    compile_s, env_steps_per_s and physics_steps_per_s (printed as it goes). Imitation
    presets run on the study's sample; ``grasp`` runs the grasp env (gripper, object, table:
    contacts) on the bundled box lift, without the flange-error termination."""
    import jax
    import jax.numpy as jnp

    from moim.train.cli import GRASP_REFERENCE, STUDY_SAMPLE, load_reference
    from moim.train.tasks import env_config, make_env

    ref = load_reference(GRASP_REFERENCE if preset == "grasp" else STUDY_SAMPLE)
    rows = []
    for n_sub in substeps:
        cfg = env_config(preset)
        cfg.substeps = n_sub
        if preset == "grasp":
            cfg.termination.ee_error_m = 0.0
        else:
            cfg.reference.resample = True
            cfg.termination.enabled = False
        env = make_env(cfg, [ref])
        for batch in batches:
            state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), batch))
            step = jax.jit(jax.vmap(env.step))
            act = jnp.zeros((batch, env.action_size))
            t = time.perf_counter()
            state = step(state, act)
            jax.block_until_ready(state.obs)
            compile_s = time.perf_counter() - t
            t = time.perf_counter()
            for _ in range(steps):
                state = step(state, act)
            jax.block_until_ready(state.obs)
            sps = batch * steps / (time.perf_counter() - t)
            rows.append(
                {
                    "preset": preset,
                    "batch": batch,
                    "substeps": n_sub,
                    "compile_s": round(compile_s, 1),
                    "env_steps_per_s": round(sps),
                    "physics_steps_per_s": round(sps * n_sub),
                }
            )
            print(
                f"batch {batch:6d}  substeps {n_sub:3d}  compile {compile_s:6.1f} s  "
                f"env steps/s {sps:11.0f}  physics steps/s {sps * n_sub:12.0f}",
                flush=True,
            )
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[32, 128, 512])
    ap.add_argument("--substeps", type=int, nargs="+", default=[5, 20])
    ap.add_argument("--steps", type=int, default=20, help="timed env steps per setting")
    ap.add_argument("--preset", default="improved", choices=("improved", "study", "grasp"))
    ap.add_argument(
        "--no-cpu-flag", action="store_true", help="do not set --xla_cpu_use_fusion_emitters=false"
    )
    ap.add_argument("--json", help="also write the results to this JSON file")
    args = ap.parse_args()
    if not args.no_cpu_flag:
        from moim.train.runtime import configure

        configure("cpu")
    import jax

    from moim.train.runtime import describe_machine

    print(
        f"jax {jax.__version__} on {describe_machine()}; "
        f"XLA_FLAGS={os.environ.get('XLA_FLAGS', '')!r}"
    )
    rows = env_throughput(args.preset, args.batch, args.substeps, args.steps)
    for row in rows:
        row["cpu_flag"] = not args.no_cpu_flag
    if args.json:
        with open(args.json, "w") as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
