"""``moim extract VIDEO -o MOTION.npz``: 3D arm motion and hand state from a video.

MediaPipe Pose 0.10.14 (bundled full model, nothing downloaded) finds 33 metric world
landmarks per frame; one person is kept (the most central/largest track); short gaps are
interpolated and the trajectories low-passed with a zero-phase Butterworth filter; the
result is a HumanMotion file (arm chain thorax/shoulder/elbow/wrist, z up, metres, plus the
H36M-17 skeleton and a hand open/closed channel). Settings: ``--set key=value``, keys of
``moim.pose.extract.default_config()`` (e.g. ``filter.cutoff_hz=6``,
``hands.method=mediapipe_hands``).
"""

from __future__ import annotations

import argparse
import json
import os
import warnings
from pathlib import Path

help = "3D arm motion + hand state from a video (MediaPipe Pose) -> HumanMotion .npz"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("video", type=Path, help="input video (.mp4, .avi, .mov, ...)")
    p.add_argument("-o", "--output", required=True, help="output HumanMotion .npz")
    p.add_argument("--arm", choices=("right", "left"), default="right", help="arm to track")
    p.add_argument("--overlay", help="also write the video with landmarks (.mp4)")
    p.add_argument(
        "--model-complexity",
        type=int,
        choices=(0, 1, 2),
        default=None,
        help="MediaPipe pose model (only 1 is bundled in mediapipe 0.10.14)",
    )
    p.add_argument("--fps", type=float, help="override the container's frame rate")
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="config override, e.g. filter.cutoff_hz=6 (repeatable)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    os.environ.setdefault("GLOG_minloglevel", "2")  # quieter MediaPipe/TFLite logging
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    os.environ.setdefault("OPENCV_LOG_LEVEL", "FATAL")  # we report bad files ourselves
    # MediaPipe 0.10.14 calls a protobuf API that protobuf 4.25 deprecates, once per run
    warnings.filterwarnings("ignore", message=r"SymbolDatabase\.GetPrototype", category=UserWarning)
    from moim.config import apply_overrides
    from moim.errors import InputError
    from moim.io import check_not_input, check_output_file
    from moim.pose.extract import default_config, extract_video

    out = check_output_file(args.output)  # the string: a trailing slash is refused
    if out.suffix.lower() != ".npz":
        raise InputError(out, "output must be an .npz file")
    if args.overlay:
        args.overlay = check_output_file(args.overlay)
        if args.overlay.suffix.lower() not in (".mp4", ".avi"):
            raise InputError(args.overlay, "overlay must be an .mp4 or .avi file")
    for o in [out] + ([args.overlay] if args.overlay else []):
        check_not_input(o, args.video, "output would overwrite the input video")
    overrides = list(args.overrides)
    if args.model_complexity is not None:
        overrides.append(f"pose.model_complexity={args.model_complexity}")
    cfg = apply_overrides(default_config(), overrides)
    result = extract_video(
        args.video, arm=args.arm, cfg=cfg, fps=args.fps, progress=not args.no_progress
    )
    motion = result.motion
    if args.overlay:  # first: a failed overlay leaves no motion file behind either
        from moim.pose.overlay import write_overlay

        write_overlay(args.overlay, result.info, result.image, args.arm, motion.hand_closed)
    motion.save(out)
    s = motion.summary()
    seg = s["segment_length_m"]
    n = motion.notes
    print(
        f"wrote {out}: {s['frames']} frames at {motion.fps:.3g} fps, {args.arm} arm, detected in "
        f"{100 * n['detection_rate']:.1f}% of frames; upper arm {seg['upper arm']['mean']:.3f} "
        f"+- {seg['upper arm']['std']:.3f} m, forearm {seg['forearm']['mean']:.3f} +- "
        f"{seg['forearm']['std']:.3f} m; {result.info.size[0]}x{result.info.size[1]} px at "
        f"{s['frames'] / max(result.seconds, 1e-9):.1f} frames/s"
    )
    if n["gaps"]["long_gaps"]:
        print(
            f"long gaps left missing (frames [start, stop)): {json.dumps(n['gaps']['long_gaps'])}"
        )
    if args.overlay:
        print(f"wrote {args.overlay}")
    return 0
