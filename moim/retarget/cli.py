"""``moim retarget INPUT -o OUT.npz``: human arm motion -> robot reference motion.

The input format is detected from the file (``--format`` overrides it). ``--mode faithful``
is the study's method, ``--mode improved`` (default) moim's whole-arm retargeting. Settings
are changed with ``--set key=value`` (repeatable; see ``moim.retarget.settings``), e.g.
``--set smoothing.cutoff_hz=4 --set timing.dt=0.01``; every setting used is stored in the
output, with the quality report, which is also printed. ``--pace fastest|realtime|xF`` sets
how fast the robot plays the person's motion (``timing.pace``). On any error nothing is
written.
"""

from __future__ import annotations

import argparse
from pathlib import Path

help = "retarget human arm motion (video pose, mocap) onto the robot -> reference .npz"


def add_pace_argument(p: argparse.ArgumentParser, flag: str = "--pace") -> None:
    p.add_argument(
        flag,
        default=None,
        metavar="PACE",
        help="how fast the robot plays the person's motion (improved mode): fastest (default: "
        "each stretch as fast as the joint limits allow, never faster than the person), "
        "realtime (the person's clock; the limits leave what error they must), or xF (a fixed "
        "slow-down, e.g. x2.5); the setting timing.pace",
    )


def pace_overrides(pace: str | None, mode: str, overrides: list[str]) -> list[str]:
    """``overrides`` with ``--pace`` as the setting ``timing.pace`` (checked with the rest);
    --pace with the faithful mode, whose timing is the study's, is refused."""
    from moim.errors import ConfigError

    if pace is None:
        return list(overrides)
    if mode != "improved":
        raise ConfigError(
            "--pace applies to --mode improved (the faithful mode keeps the study's timing)"
        )
    if any(o.split("=", 1)[0].strip() == "timing.pace" for o in overrides):
        raise ConfigError("give the pace once: --pace or --set timing.pace, not both")
    return [*overrides, f"timing.pace={pace}"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", type=Path, help="human motion file (.npz, .txt DeepMimic, .bvh, .c3d)")
    p.add_argument("-o", "--output", required=True, help="reference motion .npz to write")
    p.add_argument(
        "--arm", choices=("right", "left"), default="right", help="which arm (default right)"
    )
    p.add_argument(
        "--mode",
        choices=("faithful", "improved"),
        default="improved",
        help="faithful = the study's method; improved = whole arm (default)",
    )
    p.add_argument("--format", default=None, help="input format (default: detected from the file)")
    p.add_argument("--fps", type=float, default=None, help="override the source frame rate [Hz]")
    p.add_argument("--robot", default="iiwa14", help="robot name (default iiwa14)")
    add_pace_argument(p)
    p.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="change a setting (dotted key), repeatable",
    )


def run(args: argparse.Namespace) -> int:
    import dataclasses
    import time

    from moim.errors import ConfigError, InputError
    from moim.io import check_not_input, check_output_file
    from moim.retarget import make_config, retarget
    from moim.retarget.quality import format_report
    from moim.sources import load_motion

    # everything is checked before the (slow) retargeting and before anything is written
    out = check_output_file(args.output)  # the string: a trailing slash is refused
    if out.suffix != ".npz":
        raise InputError(out, "output must be an .npz file")
    check_not_input(out, args.input)
    if args.fps is not None and not args.fps > 0:  # NaN too
        raise ConfigError(f"--fps must be positive, got {args.fps}")
    args.overrides = pace_overrides(args.pace, args.mode, args.overrides)
    make_config(args.mode, args.robot, args.overrides)  # --robot, --pace and every --set
    motion = load_motion(args.input, format=args.format, arm=args.arm)
    if args.fps is not None:
        motion = dataclasses.replace(motion, fps=float(args.fps))
    stats: dict = {}
    t0 = time.perf_counter()
    ref = retarget(motion, mode=args.mode, robot=args.robot, overrides=args.overrides, stats=stats)
    wall = time.perf_counter() - t0
    ref.save(out)
    print(
        f"{args.input} ({motion.source_format}, {motion.num_frames} frames at {motion.fps:g} fps, "
        f"{motion.arm} arm) -> {out} [{ref.mode}]"
    )
    print(format_report(ref.quality))
    rate = stats["ik_frames"] / max(stats["ik_seconds"], 1e-9)
    print(f"time {wall:.2f} s ({stats['ik_frames']} IK frames at {rate:.0f} frames/s)")
    return 0
