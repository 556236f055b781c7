"""Load time and segment lengths of every bundled human-motion sample.

Usage: ``python benchmarks/bench_sources.py [--repeats 5]``. Prints one line per file and arm:
frames, fps, median load time [ms], frames loaded per second, and the mean/std [m] of the
upper arm and forearm over frames (NaN gaps ignored).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from moim.paths import SAMPLES_DIR
from moim.sources import load_motion

FILES = [
    SAMPLES_DIR / "seed" / "sample_video_h36m17_3d.npz",
    *(
        SAMPLES_DIR / "deepmimic" / f"humanoid3d_{n}.txt"
        for n in ("dance_a", "dance_b", "walk", "jump")
    ),
    SAMPLES_DIR / "mocap" / "xia_neutral_16_000.bvh",
    SAMPLES_DIR / "mocap" / "pyomeca_markers_analogs.c3d",
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    print(
        f"{'file':38s} {'arm':5s} {'T':>4s} {'fps':>5s} {'ms':>7s} {'frames/s':>9s}  "
        "thorax-sh / upper arm / forearm mean+-std [m]"
    )
    for path in FILES:
        for arm in ("right", "left"):
            times, motion = [], None
            try:
                for _ in range(args.repeats):
                    t0 = time.perf_counter()
                    motion = load_motion(path, arm=arm)
                    times.append(time.perf_counter() - t0)
            except Exception as e:  # e.g. the C3D file has no left arm
                print(f"{path.name:38s} {arm:5s} -- {type(e).__name__}: {str(e)[-60:]}")
                continue
            assert motion is not None
            seg = np.linalg.norm(np.diff(motion.points, axis=1), axis=-1)
            ms = 1e3 * float(np.median(times))
            lengths = " / ".join(
                f"{np.nanmean(seg[:, i]):.3f}+-{np.nanstd(seg[:, i]):.3f}" for i in range(3)
            )
            print(
                f"{path.name:38s} {arm:5s} {motion.num_frames:4d} {motion.fps:5.0f} {ms:7.1f} "
                f"{motion.num_frames / (ms / 1e3):9.0f}  {lengths}"
            )


if __name__ == "__main__":
    main()
