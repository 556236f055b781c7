"""Evaluation speed: metrics, plots and offscreen rendering on the study's whole sample.

    MUJOCO_GL=egl python benchmarks/bench_eval.py [--frames 120]

The "robot" is the reference delayed by 3 rows (FK only, no env), so the numbers measure
eval itself. Rendering: frames per second at 640x480 from camera "front", in the default
fast look (no shadows, no multisampling) and with ``high_quality`` (shadows + 4x
multisampling), excluding the GL context start.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path


def main() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    p = argparse.ArgumentParser()
    p.add_argument("--frames", type=int, default=120, help="frames to render per setting")
    args = p.parse_args()

    import numpy as np

    from moim.eval import plots
    from moim.eval.kinematic import kinematic_rollout
    from moim.eval.render import VideoConfig, render_rollout
    from moim.eval.report import build_report
    from moim.paths import SAMPLES_DIR
    from moim.robots import get_robot
    from moim.sources.study_reference import load_study_reference

    ref = load_study_reference(SAMPLES_DIR / "seed" / "sample_video_reference_qpos6.npz")
    q = np.concatenate([ref.qpos[:1].repeat(3, axis=0), ref.qpos[:-3]])
    t0 = time.perf_counter()
    r = kinematic_rollout(ref, q)
    print(f"FK rollout of {r.num_steps} rows: {time.perf_counter() - t0:.2f} s")
    t0 = time.perf_counter()
    rep = build_report({"policy": {"sample": r}})
    m = rep["controllers"]["policy"]["overall"]
    print(
        f"metrics of {r.num_steps} rows: {1000 * (time.perf_counter() - t0):.1f} ms "
        f"(lag found {m['lag_s']:.3f} s, true {3 * ref.dt:.3f} s)"
    )
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        for fn in (
            plots.deviation_curves,
            plots.joint_differences,
            plots.link_differences,
            plots.ee_path_3d,
        ):
            fn({"policy": r}, Path(d) / f"{fn.__name__}.png")
        print(f"4 plots of {r.num_steps} rows: {time.perf_counter() - t0:.2f} s")
        spec = get_robot("iiwa14")
        for hq in (False, True):
            cfg = VideoConfig(high_quality=hq, max_seconds=args.frames * r.dt)
            info = render_rollout(r, Path(d) / "v.mp4", spec, cfg)
            print(
                f"render 640x480 high_quality={hq}: {info['frames']} frames, "
                f"{info['render_fps']:.1f} fps rendering, {info['total_fps']:.1f} fps "
                "with FK + encoding"
            )


if __name__ == "__main__":
    main()
