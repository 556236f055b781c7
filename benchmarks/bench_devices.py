"""Same total batch on 1 and on several JAX devices: do the policies match?

    python benchmarks/bench_devices.py                              # CPU: 1 vs 2 host devices
    python benchmarks/bench_devices.py --devices 1 2 4 8 --seeds 0 1 2 \
        --set ppo.num_envs=8192 --set ppo.num_timesteps=20000000     # GPUs of one host

Each (device count, seed) is one ``moim train`` process on the bundled sample (improved
preset) with the same config and total batch; on CPU the devices are host devices
(``--xla_force_host_platform_device_count=N``), on a GPU host the first N GPUs
(``CUDA_VISIBLE_DEVICES``). Brax PPO splits the environments and each update's batch over
the devices and averages the gradients, but gives each device its own key for action noise
and minibatch shuffles, so runs on N devices are not bit-identical to one device: they are
compared by their final full-clip end-effector error (``final.json``) over seeds, against
the spread between seeds on one device. Prints a table and writes ``<out>/bench.json``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def one_run(devices: int, seed: int, args) -> dict:
    run = args.out / f"devices{devices}-seed{seed}"
    env = dict(os.environ)
    if args.backend == "cpu":
        env["XLA_FLAGS"] = (
            f"{env.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count={devices}"
        ).strip()
        env["JAX_PLATFORMS"] = "cpu"
    else:
        env["CUDA_VISIBLE_DEVICES"] = ",".join(str(i) for i in range(devices))
    sets = [a for s in [f"train.seed={seed}", *args.set] for a in ("--set", s)]
    cmd = [sys.executable, "-m", "moim.train", "--backend", args.backend, "--quiet"]
    cmd += ["--out", str(run), *sets]
    t0 = time.time()
    proc = subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True)
    wall = time.time() - t0
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed:\n{proc.stderr[-3000:]}")
    final = json.loads((run / "final.json").read_text())
    rows = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    # Brax's training steps/s of each epoch after the first (whose time holds the compile);
    # one epoch per run (evals_per_segment=1): none
    trained = [r for r in rows if r["steps"] > 0]
    sps = [r["steps_per_s"] for r in trained[1:] if r.get("steps_per_s")]
    ref = final["references"][0]
    return {
        "devices": devices,
        "seed": seed,
        "env_steps": final["env_steps"],
        "policy_ee_error_m": ref["policy"]["ee_error_m"],
        "replay_ee_error_m": ref["replay"]["ee_error_m"],
        "train_wall_time_s": final["train_wall_time_s"],
        "process_wall_s": round(wall, 1),
        "steady_env_steps_per_s": round(statistics.mean(sps)) if sps else None,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--devices", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--backend", choices=["cpu", "gpu"], default="cpu")
    ap.add_argument(
        "--set",
        action="append",
        default=None,
        metavar="KEY=VALUE",
        help="config overrides for every run (default: ppo.num_timesteps=300000)",
    )
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "bench_devices")
    args = ap.parse_args()
    args.set = args.set if args.set is not None else ["ppo.num_timesteps=300000"]
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    for d in args.devices:
        for s in args.seeds:
            r = one_run(d, s, args)
            results.append(r)
            print(json.dumps(r), flush=True)
            (args.out / "bench.json").write_text(json.dumps({"runs": results}, indent=2) + "\n")
    print(f"\n{'devices':>7} {'policy ee error [cm], seeds':>30} {'mean':>6} {'env steps/s':>12}")
    summary = {}
    for d in args.devices:
        rs = [r for r in results if r["devices"] == d]
        ee = [100 * r["policy_ee_error_m"] for r in rs]
        sps = [r["steady_env_steps_per_s"] for r in rs if r["steady_env_steps_per_s"]]
        summary[d] = {
            "ee_cm": ee,
            "mean_cm": statistics.mean(ee),
            "stdev_cm": statistics.stdev(ee) if len(ee) > 1 else 0.0,
            "env_steps_per_s": statistics.mean(sps) if sps else None,
        }
        rate = summary[d]["env_steps_per_s"]
        print(
            f"{d:>7} {' '.join(f'{e:.2f}' for e in ee):>30} {summary[d]['mean_cm']:>6.2f} "
            f"{f'{rate:,.0f}' if rate else '-':>12}"
        )
    (args.out / "bench.json").write_text(
        json.dumps({"runs": results, "summary": summary, "sets": args.set}, indent=2) + "\n"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
