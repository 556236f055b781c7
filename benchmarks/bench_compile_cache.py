"""Does the persistent compilation cache keep the training step? One process, a fresh cache.

    python benchmarks/bench_compile_cache.py                  # CPU, a tiny config
    python benchmarks/bench_compile_cache.py --backend gpu --set ppo.num_envs=8192 ...

Trains the same run twice (two segments each, so every call runs ``ppo.train`` twice) with
``train.log_every`` > 0 (Brax's training metrics, reported from a host callback inside the
training step) and with ``train.log_every=0``, and prints for every ``ppo.train`` program
(training step ``_fun``, evaluation ``generate_eval_unroll``, reset) the seconds XLA spent
compiling it and whether the persistent cache had it. XLA's persistent cache keeps no
program with a host callback, so with log_every > 0 each segment compiles the training step
again. A JSON summary goes to --out.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


_COMPILED = re.compile(r"Finished XLA compilation of jit\((\w+)\) in ([0-9.]+) sec")
_HIT = re.compile(r"Persistent compilation cache hit for 'jit_(\w+)'")


class _Compiles(logging.Handler):
    """Collects JAX's compile log lines as (program, seconds, cache hit): a cache hit is
    logged before the "Finished XLA compilation" line that then times the load. Compiles
    shorter than ``min_s`` are left out."""

    def __init__(self, min_s: float = 1.0):
        super().__init__(logging.DEBUG)
        self.min_s = min_s
        self.events: list[dict] = []

    def emit(self, record):
        msg = record.getMessage()
        if m := _HIT.search(msg):
            self.events.append({"program": m.group(1), "s": 0.0, "cache_hit": True})
        elif m := _COMPILED.search(msg):
            name, secs = m.group(1), float(m.group(2))
            last = self.events[-1] if self.events else None
            if last and last["cache_hit"] and last["program"] == name and last["s"] == 0.0:
                last["s"] = secs
            elif secs >= self.min_s:
                self.events.append({"program": name, "s": secs, "cache_hit": False})


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--backend", default="cpu", choices=("cpu", "gpu"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--log-every", type=int, default=512, help="the log_every > 0 case")
    ap.add_argument("--out", type=Path, default=Path("/tmp/moim_bench_compile_cache"))
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from moim.train.runtime import configure, enable_compile_cache

    configure(args.backend)
    import jax

    from moim import compat
    from moim.paths import SAMPLES_DIR
    from moim.train.config import SMOKE_SIZES, default_config
    from moim.train.trainer import train

    compat.install()
    enable_compile_cache(tempfile.mkdtemp(prefix="moim-cc-bench-"))
    jax.config.update("jax_log_compiles", True)
    handler = _Compiles()
    logging.getLogger("jax").addHandler(handler)
    logging.getLogger("jax").setLevel(logging.DEBUG)
    ref = SAMPLES_DIR / "seed" / "sample_video_reference_improved.npz"
    tiny = [*SMOKE_SIZES, "ppo.num_timesteps=2048", "train.checkpoint_every=1024"]
    sizes = [*tiny, "train.final_rollout=false"] if args.backend == "cpu" else []
    rows = []
    for log_every in (args.log_every, 0):
        cfg = default_config(
            "improved", args.backend, [*sizes, f"train.log_every={log_every}", *args.set]
        )
        for call in (1, 2):
            handler.events.clear()
            t0 = time.time()
            with tempfile.TemporaryDirectory() as d:
                train(cfg, [str(ref)], Path(d) / "run", progress=False)
            row = {
                "log_every": log_every,
                "call": call,
                "wall_s": round(time.time() - t0, 1),
                "compiles": list(handler.events),
            }
            rows.append(row)
            steps = [e for e in row["compiles"] if e["program"] == "_fun" and e["s"] >= 1]
            print(
                f"log_every={log_every} call {call}: {row['wall_s']} s; training-step-sized "
                "compiles: "
                + ", ".join(
                    f"{e['s']:.1f} s{' (cache hit)' if e['cache_hit'] else ''}" for e in steps
                ),
                flush=True,
            )
    args.out.mkdir(parents=True, exist_ok=True)
    from moim.train.runtime import machine

    summary = {**machine(), "rows": rows}  # jax, backend, device, host CPU
    (args.out / "bench.json").write_text(json.dumps(summary, indent=2))
    print(f"summary -> {args.out / 'bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
