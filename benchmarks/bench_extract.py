"""Benchmark of ``moim extract`` on the bundled real videos.

Measures, per video: detection rate; upper-arm and forearm length (mean, std) [m]; wrist
jitter before/after filtering (RMS norm of the second difference [m/frame^2]); amplitude
kept (wrist RMS distance from its mean, and its per-axis range, filtered / raw); a sweep of
the filter cutoff; MediaPipe's own ``smooth_landmarks`` filter for comparison. Then the
extraction speed [frames/s] at 640x480 (a real video resized), pose only and end to end.

    python benchmarks/bench_extract.py [--quick] [--speed-only] [--json OUT.json]

Speeds are wall-clock on whatever else the machine runs: the load average is printed with
them; compare runs made at a low load only.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("GLOG_minloglevel", "2")

from moim.config import apply_overrides  # noqa: E402
from moim.paths import SAMPLES_DIR  # noqa: E402
from moim.pose import filtering, mapping  # noqa: E402
from moim.pose.extract import default_config, extract_video, landmarks_to_motion  # noqa: E402
from moim.train.runtime import cpu_model  # noqa: E402

VIDEOS = ("slp_pose_test_video.mp4", "bodypose3d_cam0_test.mp4")
WRIST = {"right": mapping.MP["r_wrist"], "left": mapping.MP["l_wrist"]}


def seg_lengths(points: np.ndarray) -> dict:
    seg = np.linalg.norm(np.diff(points, axis=1), axis=-1)
    out = {}
    for i, name in ((1, "upper_arm"), (2, "forearm")):
        out[name] = {"mean": round(float(np.nanmean(seg[:, i])), 4),
                     "std": round(float(np.nanstd(seg[:, i])), 4)}  # fmt: skip
    return out


def quality(path: Path, arm: str = "right") -> dict:
    """Detection, bone lengths, jitter and amplitude for one video (default settings)."""
    ex = extract_video(path, arm=arm, progress=False)
    m = ex.motion
    raw_cfg = apply_overrides(default_config(), ["filter.method=off"])
    raw = landmarks_to_motion(ex.raw_world, ex.visibility, fps=m.fps, arm=arm,
                              source=str(path), cfg=raw_cfg)  # fmt: skip
    w_raw, w_f = raw.points[:, 3], m.points[:, 3]
    rng = lambda p: np.nanmax(p, 0) - np.nanmin(p, 0)  # noqa: E731
    sweep = {}
    for fc in (2.0, 3.0, 4.0, 6.0, 8.0):
        cfg = apply_overrides(default_config(), [f"filter.cutoff_hz={fc}"])
        mm = landmarks_to_motion(ex.raw_world, ex.visibility, fps=m.fps, arm=arm,
                                 source=str(path), cfg=cfg)  # fmt: skip
        sweep[str(fc)] = {
            "jitter": round(filtering.jitter(mm.points[:, 3]), 5),
            "amplitude_kept": round(filtering.amplitude(mm.points[:, 3]) / filtering.amplitude(w_raw), 4),
            "forearm_std": seg_lengths(mm.points)["forearm"]["std"],
        }  # fmt: skip
    # MediaPipe's built-in landmark smoothing (its own filter), no moim filter, for comparison.
    mp_cfg = apply_overrides(default_config(), ["pose.smooth_landmarks=true", "filter.method=off"])
    mp_s = extract_video(path, arm=arm, cfg=mp_cfg, progress=False).motion
    return {
        "video": path.name,
        "frames": m.num_frames,
        "fps": round(m.fps, 3),
        "detection_rate": m.notes["detection_rate"],
        "segments_filtered": seg_lengths(m.points),
        "segments_raw": seg_lengths(raw.points),
        "wrist_jitter_raw": round(filtering.jitter(w_raw), 5),
        "wrist_jitter_filtered": round(filtering.jitter(w_f), 5),
        "wrist_jitter_mediapipe_smoothing": round(filtering.jitter(mp_s.points[:, 3]), 5),
        "wrist_rms_amplitude_raw_m": round(filtering.amplitude(w_raw), 4),
        "amplitude_kept_rms": round(filtering.amplitude(w_f) / filtering.amplitude(w_raw), 4),
        "amplitude_kept_range_xyz": np.round(rng(w_f) / rng(w_raw), 4).tolist(),
        "amplitude_kept_mediapipe_smoothing": round(
            filtering.amplitude(mp_s.points[:, 3]) / filtering.amplitude(w_raw), 4
        ),
        "filter": m.notes["filter"],
        "hand_closed_fraction": round(float(np.nanmean(m.hand_closed)), 3),
        "cutoff_sweep": sweep,
    }


def resize_video(src: Path, dst: Path, size=(640, 480)) -> int:
    import cv2

    cap = cv2.VideoCapture(str(src))
    fps = cap.get(cv2.CAP_PROP_FPS)
    w = cv2.VideoWriter(str(dst), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
    n = 0
    while True:
        ok, f = cap.read()
        if not ok:
            break
        w.write(cv2.resize(f, size, interpolation=cv2.INTER_AREA))
        n += 1
    w.release()
    cap.release()
    return n


def speed(video: Path, repeats: int, hands: bool = False) -> dict:
    """frames/s: pose only (decoded frames in memory, graph already built) and end to end."""
    from moim.pose.mediapipe_pose import PoseEstimator
    from moim.pose.video import iter_frames, probe_video

    info = probe_video(video)
    frames = list(iter_frames(info))
    pose_fps, cpu_ms = [], []
    for _ in range(repeats):
        with PoseEstimator() as est:
            est.process(frames[0])  # graph start-up not counted
            t, c = time.perf_counter(), time.process_time()
            for f in frames:
                est.process(f)
            pose_fps.append(len(frames) / (time.perf_counter() - t))
            cpu_ms.append(1000 * (time.process_time() - c) / len(frames))
    e2e = []
    cfg = apply_overrides(default_config(), ["hands.method=mediapipe_hands"] if hands else [])
    for _ in range(repeats):
        t = time.perf_counter()
        ex = extract_video(video, cfg=cfg, progress=False)
        e2e.append(ex.motion.num_frames / (time.perf_counter() - t))
    t = time.perf_counter()
    n = sum(1 for _ in iter_frames(info))
    decode = n / (time.perf_counter() - t)
    return {
        "load_average_1min": round(os.getloadavg()[0], 2),  # other work on the machine
        "size": f"{info.width}x{info.height}",
        "frames": len(frames),
        "pose_only_fps": [round(x, 1) for x in pose_fps],
        "end_to_end_fps": [round(x, 1) for x in e2e],
        "pose_cpu_ms_per_frame": [round(x, 1) for x in cpu_ms],  # all threads, user + sys
        "decode_only_fps": round(decode, 1),
        "hands": "mediapipe_hands" if hands else "pose",
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="one repeat, no hands timing")
    ap.add_argument("--speed-only", action="store_true", help="skip the quality part")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    machine = f"{cpu_model()}, {os.cpu_count()} cores"
    out: dict = {"machine": machine, "quality": [], "speed": []}
    for name in () if args.speed_only else VIDEOS:
        out["quality"].append(quality(SAMPLES_DIR / "videos" / name))
        print(json.dumps(out["quality"][-1]), flush=True)
    with tempfile.TemporaryDirectory() as d:
        vid = Path(d) / "bodypose3d_640x480.mp4"
        resize_video(SAMPLES_DIR / "videos" / "bodypose3d_cam0_test.mp4", vid)
        repeats = 1 if args.quick else 3
        out["speed"].append(speed(vid, repeats))
        print(json.dumps(out["speed"][-1]), flush=True)
        if not args.quick:
            out["speed"].append(speed(vid, 1, hands=True))
            print(json.dumps(out["speed"][-1]), flush=True)
    if args.json:
        args.json.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
