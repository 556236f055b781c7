"""Retargeting benchmark: speed of both modes and the quality numbers of issue 2.

    python benchmarks/bench_retarget.py            # everything, prints a table
    python benchmarks/bench_retarget.py --json out.json

Measures, on the bundled real data:

* faithful mode on the study's sample: IK frames/s (2048 wrist-only IK solves), its
  base matching + rescaling vs the study's retargeted sample (max |diff| [m]), and how close
  its reference is to the study's own (``sample_video_reference_qpos6.npz``): row counts and
  per-joint RMS difference after resampling both to the same number of rows (linear in the
  row index, i.e. aligned by progress through the motion);
* improved mode on the study's sample and the DeepMimic clips dance_a, dance_b, walk, jump:
  IK frames/s (every IK solve of every pass: speed probe, main, unsmoothed comparison) and
  the quality report's numbers: limit violation, segment cosines, wrist error overall and on
  reachable rows, reachable fraction, time scale, amplitude kept, elbow flips.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from moim.paths import SAMPLES_DIR
from moim.retarget import retarget
from moim.retarget.base_matching import base_match
from moim.retarget.rescale import rescale_chain
from moim.sources import load_motion

SAMPLE = SAMPLES_DIR / "seed" / "sample_video_h36m17_3d.npz"
CLIPS = {
    "study sample (h36m)": SAMPLE,
    **{
        n: SAMPLES_DIR / "deepmimic" / f"humanoid3d_{n}.txt"
        for n in ("dance_a", "dance_b", "walk", "jump")
    },
}


def faithful() -> dict:
    motion = load_motion(SAMPLE)
    chain = rescale_chain(base_match(motion.points), (0.34, 0.40, 0.40), sequential=True)
    study_chain = np.load(SAMPLES_DIR / "seed" / "sample_video_arm4_retargeted.npz")[
        "reconstruction"
    ]
    stats: dict = {}
    t0 = time.perf_counter()
    ref = retarget(motion, "faithful", stats=stats)
    wall = time.perf_counter() - t0
    study = np.load(SAMPLES_DIR / "seed" / "sample_video_reference_qpos6.npz")["qpos"]
    n = study.shape[0]
    ours = np.stack(
        [
            np.interp(np.linspace(0, 1, n), np.linspace(0, 1, ref.num_frames), ref.qpos[:, j])
            for j in range(6)
        ],
        1,
    )
    rms = np.sqrt(np.mean((ours - study) ** 2, axis=0))
    q = ref.quality
    return {
        "base_matching_max_abs_diff_m": float(np.abs(chain - study_chain).max()),
        "ik_frames": stats["ik_frames"],
        "ik_frames_per_s": stats["ik_frames"] / stats["ik_seconds"],
        "wall_s": wall,
        "rows": ref.num_frames,
        "study_rows": n,
        "joint_rms_diff_vs_study_rad": rms.round(4).tolist(),
        "joint_rms_diff_vs_study_mean_rad": float(rms.mean()),
        "max_limit_violation_rad": q["max_limit_violation_rad"],
        "study_rows_outside_limits": int(
            (np.abs(study) > np.array([2.967, 2.094, 2.967, 2.094, 2.967, 2.094]) + 1e-9)
            .any(1)
            .sum()
        ),
        "ik_residual_m": q["ik_residual_m"],
        "wrist_error_m": q["wrist_error_m"],
        "jumps_interpolated": q["ik_jumps_interpolated"],
    }


def improved(name: str, path) -> dict:
    motion = load_motion(path)
    stats: dict = {}
    t0 = time.perf_counter()
    ref = retarget(motion, "improved", stats=stats)
    wall = time.perf_counter() - t0
    q = ref.quality
    return {
        "clip": name,
        "frames": motion.num_frames,
        "fps": motion.fps,
        "rows": ref.num_frames,
        "time_scale": q["time_scale"],
        "ik_frames": stats["ik_frames"],
        "ik_frames_per_s": stats["ik_frames"] / stats["ik_seconds"],
        "wall_s": wall,
        "max_limit_violation_rad": q["max_limit_violation_rad"],
        "max_speed_ratio": q["max_speed_ratio"],
        "cos_upper_arm": q["segment_cosine"]["upper_arm"]["mean"],
        "cos_forearm": q["segment_cosine"]["forearm"]["mean"],
        "wrist_error_m": q["wrist_error_m"],
        "reachable_fraction": q["reachable_fraction"],
        "wrist_error_reachable_m": q["wrist_error_reachable_m"],
        "amplitude_kept_mean": q["amplitude_kept_mean"],
        "elbow_flips": q["elbow_flips"],
        "jitter_rms_rad_s3": q["jitter_rms_rad_s3"],
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()
    f = faithful()
    print("FAITHFUL (study sample)")
    for k, v in f.items():
        print(f"  {k}: {v}")
    rows = [improved(n, p) for n, p in CLIPS.items()]
    print("\nIMPROVED")
    print(
        f"{'clip':22s} {'rows':>6s} {'scale':>6s} {'IK f/s':>7s} {'viol':>5s} {'cos UA':>7s} {'cos FA':>7s} "
        f"{'wrist mean':>10s} {'reach':>6s} {'wristR mean/p95/max [mm]':>25s} {'amp':>5s} {'flips':>5s}"
    )
    for r in rows:
        w = r["wrist_error_reachable_m"]
        print(
            f"{r['clip']:22s} {r['rows']:6d} {r['time_scale']:6.2f} {r['ik_frames_per_s']:7.0f} "
            f"{r['max_limit_violation_rad']:5.2g} {r['cos_upper_arm']:7.4f} {r['cos_forearm']:7.4f} "
            f"{r['wrist_error_m']['mean']:10.4f} {r['reachable_fraction']:6.3f} "
            f"{1e3 * w['mean']:7.2f}/{1e3 * w['p95']:6.2f}/{1e3 * w['max']:6.2f}       "
            f"{r['amplitude_kept_mean']:5.3f} {r['elbow_flips']:5d}"
        )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"faithful": f, "improved": rows}, fh, indent=2)


if __name__ == "__main__":
    main()
