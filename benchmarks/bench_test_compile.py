"""How much of a test's tiny training run is XLA compiling, at XLA's default and with flags.

    python benchmarks/bench_test_compile.py
    python benchmarks/bench_test_compile.py --flags= --flags=--xla_backend_optimization_level=0

For each ``--flags`` value (default: XLA's default level, then LLVM's optimisation off, the
test suite's setting in ``tests/conftest.py``) a fresh process trains the configuration of
``tests/test_train.py``'s resume test (its ``TINY`` settings, one segment of 2048 steps with
2 evaluations, on the tests' sinusoid reference) on the CPU with no compilation cache, and
prints the wall time, the seconds XLA spent compiling and the largest programs (training
step ``_fun``, evaluation ``generate_eval_unroll``, ``reset``). A JSON summary goes to --out.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import time
from pathlib import Path

from bench_compile_cache import _Compiles  # JAX's compile log lines as (program, seconds)

from moim.train.runtime import TEST_XLA_FLAG

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_FLAGS = ("", TEST_XLA_FLAG)


def child() -> None:
    """One tiny training run in this process; prints its summary as the last line (JSON)."""
    import tempfile

    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "tests"))
    from moim.train.runtime import configure

    configure("cpu")
    import jax
    from test_train import TINY, _reference

    from moim import compat
    from moim.train.config import default_config
    from moim.train.trainer import train

    compat.install()
    jax.config.update("jax_log_compiles", True)
    handler = _Compiles(min_s=0.0)  # every compile (no cache here, so no hits)
    logging.getLogger("jax").addHandler(handler)
    logging.getLogger("jax").setLevel(logging.DEBUG)
    overrides = [*TINY, "train.checkpoint_every=2048", "train.evals_per_segment=2"]
    cfg = default_config("improved", "cpu", overrides)
    t0 = time.time()
    with tempfile.TemporaryDirectory() as d:
        train(cfg, [_reference()], Path(d) / "run", progress=False)
    wall = time.time() - t0
    compiles = [(e["program"], e["s"]) for e in handler.events]
    largest = sorted(compiles, key=lambda c: -c[1])[:4]
    print(
        json.dumps(
            {
                "xla_flags": os.environ.get("XLA_FLAGS", ""),
                "wall_s": round(wall, 1),
                "compiles": len(compiles),
                "compile_s": round(sum(s for _, s in compiles), 1),
                "largest": [[name, round(s, 1)] for name, s in largest],
            }
        )
    )


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flags", action="append", help="XLA_FLAGS of one run (repeatable)")
    ap.add_argument("--out", type=Path, default=Path("/tmp/moim_bench_test_compile"))
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child()
        return 0
    rows = []
    for flags in args.flags if args.flags is not None else DEFAULT_FLAGS:
        env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
        if flags:
            env["XLA_FLAGS"] = flags
        proc = subprocess.run(
            [sys.executable, __file__, "--child"], env=env, capture_output=True, text=True
        )
        if proc.returncode != 0:
            print(proc.stderr[-3000:], file=sys.stderr)
            return proc.returncode
        row = json.loads(proc.stdout.strip().splitlines()[-1])
        rows.append(row)
        print(
            f"XLA_FLAGS={row['xla_flags']!r}: wall {row['wall_s']} s, {row['compiles']} "
            f"compiles {row['compile_s']} s; largest "
            + ", ".join(f"{name} {s} s" for name, s in row["largest"]),
            flush=True,
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "bench.json").write_text(json.dumps(rows, indent=2))
    print(f"summary -> {args.out / 'bench.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
