"""MJX physics steps/s with and without the gripper grasp scene (contacts on vs off).

    python benchmarks/bench_grasp.py --num-envs 64 --steps 50
    python benchmarks/bench_grasp.py --num-envs 8192 65536 --scenes arm   # raw-physics ceiling

Prints one JSON object: for each scene and batch, batched physics steps per second (steps x
num_envs / wall time, after compilation), compile time [s], device and settings. Scenes:
``arm`` = assets/iiwa_mjcf/iiwa14_mjx.xml (contacts disabled), ``grasp`` = the gripper grasp
scene (10 contact pairs, 22 contact slots). Both at timestep 4 ms.
"""

from __future__ import annotations

import argparse
import json
import time


def measure(model, num_envs: int, steps: int) -> dict:
    import jax
    import jax.numpy as jnp
    from mujoco import mjx

    mx = mjx.put_model(model)
    d0 = mjx.make_data(mx)
    if model.nkey:
        d0 = d0.replace(qpos=jnp.asarray(model.key_qpos[0]), ctrl=jnp.asarray(model.key_ctrl[0]))
    batch = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (num_envs, *x.shape)), d0)
    run = jax.jit(jax.vmap(lambda d: jax.lax.fori_loop(0, steps, lambda _, x: mjx.step(mx, x), d)))
    t = time.perf_counter()
    out = run(batch)
    jax.block_until_ready(out.qpos)
    compile_s = time.perf_counter() - t
    # the outputs' weak types can differ from the broadcast inputs: a second call may
    # compile again, so time the third call
    out = run(out)
    jax.block_until_ready(out.qpos)
    t = time.perf_counter()
    out = run(out)
    jax.block_until_ready(out.qpos)
    wall = time.perf_counter() - t
    return {
        "steps_per_s": num_envs * steps / wall,
        "compile_s": round(compile_s, 2),
        "finite": bool(jnp.isfinite(out.qpos).all()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--num-envs", type=int, nargs="+", default=[64])
    ap.add_argument("--scenes", nargs="+", default=["arm", "grasp"], choices=("arm", "grasp"))
    ap.add_argument("--json", help="also write the result to this JSON file")
    ap.add_argument("--steps", type=int, default=50, help="physics steps per timed call")
    args = ap.parse_args()
    from moim.train.runtime import configure

    configure("auto")  # the CPU XLA flag before JAX starts (no effect on GPU)
    import jax

    from moim.grasp.scene import ObjectParams, build_scene
    from moim.robots import get_robot

    arm = get_robot("iiwa14").load_model("mjx")
    arm.opt.timestep = 0.004
    grasp = build_scene(ObjectParams(), table_height=0.2, mjx=True, timestep=0.004)
    models = {"arm": ("arm_no_contacts", arm), "grasp": ("grasp_scene", grasp)}
    result: dict = {
        "device": str(jax.devices()[0]),
        "steps": args.steps,
        "timestep_s": 0.004,
        "solver_iterations": int(grasp.opt.iterations),
    }
    for scene in args.scenes:
        key, model = models[scene]
        result[key] = {}
        for n in args.num_envs:
            result[key][str(n)] = row = measure(model, n, args.steps)
            print(
                f"{key} num_envs {n}: {row['steps_per_s']:,.0f} physics steps/s, "
                f"compile {row['compile_s']} s",
                flush=True,
            )
    print(json.dumps(result, indent=2))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=2)


if __name__ == "__main__":
    main()
