"""Seconds to build the reference bank of `make train`'s default (CPU, host side).

    python benchmarks/bench_reference_bank.py            # 5 builds
    python benchmarks/bench_reference_bank.py --repeat 3

The bank holds the bundled sample and its offset-augmented copies (improved preset: 17
clips); building it checks each clip and runs MuJoCo forward kinematics on every frame.
This happens before the run's clock starts, on every `moim train`, `moim eval` and test
that makes an env. Prints the frame count and each build's wall time.
"""

from __future__ import annotations

import argparse
import time


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5, help="builds to time (default 5)")
    args = ap.parse_args()

    from moim.envs.imitation import imitation_bank
    from moim.robots import get_robot
    from moim.train.cli import default_references
    from moim.train.config import default_config

    refs, _ = default_references("improved")
    env_cfg = default_config("improved", "cpu").env
    model = get_robot(env_cfg.robot).load_model("mjx")
    for i in range(args.repeat):
        t = time.perf_counter()
        bank = imitation_bank(env_cfg, refs, model)
        took = time.perf_counter() - t
        print(f"build {i + 1}: {bank.num_clips} clips, {len(bank.qpos):,} frames in {took:.2f} s")


if __name__ == "__main__":
    main()
