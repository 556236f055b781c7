"""One command from a video or motion file to an evaluated, imitating robot.

``moim run INPUT [--arm right|left] [--robot NAME] [--out DIR]`` runs the stages into one folder::

    DIR/motion.npz      HumanMotion (moim extract for videos, the loaders otherwise)
    DIR/reference.npz   ReferenceMotion (moim retarget)
    DIR/run/            training run (python -m moim.train): configs, metrics.jsonl, policy
    DIR/eval/           metrics.json, plots/, videos/, report.html (python -m moim.eval;
                        open report.html, or: moim view DIR)

A stage is skipped when its output exists and ``DIR/stages.json`` records the same input
(file size + mtime + SHA-256 of the upstream output) and the same settings; ``--force``
redoes everything. An interrupted training run is resumed from its last checkpoint. Every
output is written atomically, so a failure in a late stage never loses earlier outputs.
Every option and override (``--retarget-set``, ``--train-set``, ``--video-seconds``,
``--out``...) is checked before the first stage runs and before ``DIR`` is created; a run
that fails before writing anything removes the folders it created.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

from moim.errors import InputError

help = "everything: extract (video) -> retarget -> train -> evaluate, into one folder"

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg")
STAGES = ("motion", "reference", "train", "eval")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("input", type=Path, help="a video, or any motion file moim retarget reads")
    p.add_argument("--arm", choices=("right", "left"), default="right")
    p.add_argument("--out", type=Path, help="output folder (default: out/<input name>)")
    p.add_argument("--format", help="motion format for non-video input (default: detected)")
    p.add_argument(
        "--robot",
        default="iiwa14",
        help="robot to retarget onto and train (a folder of assets/, by its robot.json name; "
        "default iiwa14)",
    )
    p.add_argument(
        "--mode",
        choices=("improved", "faithful"),
        default="improved",
        help="retargeting mode (default: improved)",
    )
    from moim.retarget.cli import add_pace_argument

    add_pace_argument(p)
    p.add_argument(
        "--config",
        choices=("improved", "study"),
        default="improved",
        help="training env preset (default: improved)",
    )
    p.add_argument(
        "--retarget-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="retargeting override (repeatable)",
    )
    p.add_argument(
        "--train-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="training override (repeatable), e.g. ppo.num_timesteps=2000000",
    )
    p.add_argument("--backend", choices=("auto", "cpu", "gpu"), default="auto")
    p.add_argument(
        "--video",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="render the evaluation video (default: on)",
    )
    p.add_argument(
        "--video-seconds",
        type=float,
        default=30.0,
        help="render the first seconds of the evaluation (default 30; references "
        "are slowed to the robot's speed limits, so they run for minutes)",
    )
    p.add_argument("--force", action="store_true", help="redo every stage")


def file_digest(path: Path) -> str:
    """SHA-256 of a file's bytes (identifies a stage's input)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


class StageLog:
    """``DIR/stages.json``: per stage, the key (inputs + settings) it was made from."""

    def __init__(self, out: Path, force: bool):
        self.path = out / "stages.json"
        self.force = force
        self.entries: dict[str, Any] = {}
        if self.path.exists() and not force:
            try:
                self.entries = json.loads(self.path.read_text())
            except json.JSONDecodeError:
                self.entries = {}

    def fresh(self, stage: str, key: dict[str, Any], output: Path) -> bool:
        return not self.force and output.exists() and self.entries.get(stage, {}).get("key") == key

    def record(self, stage: str, key: dict[str, Any], **extra: Any) -> None:
        from moim.io import write_json

        self.entries[stage] = {"key": key, **extra}
        write_json(self.path, self.entries)


def check_options(args: argparse.Namespace, backend: str, out: Path) -> None:
    """Every option and override, before any stage runs and before ``out`` is created:
    the input, ``--out``, ``--format``, ``--retarget-set`` (the retargeting config),
    ``--train-set`` (the training config built as the train stage builds it), the
    reference/env agreement (robot, dt) and ``--video-seconds``."""
    from moim.errors import ConfigError, UnknownNameError
    from moim.io import check_output_dir
    from moim.retarget import make_config
    from moim.sources import LOADERS

    src = args.input
    if not src.exists():
        raise InputError(src, "file does not exist")
    if src.is_dir():
        raise InputError(src, "is a folder, expected a video or a motion file")
    check_output_dir(out)
    is_video = src.suffix.lower() in VIDEO_SUFFIXES
    if args.format is not None:
        if is_video:
            raise ConfigError(f"--format is for motion files; {src.name} is a video (extracted)")
        if args.format not in LOADERS:
            raise UnknownNameError("motion format (--format)", args.format, list(LOADERS))
    if not args.video_seconds > 0:  # NaN too
        raise ConfigError(f"--video-seconds must be positive, got {args.video_seconds}")
    try:
        make_config(args.mode, args.robot)
    except UnknownNameError as e:
        raise UnknownNameError("robot (--robot)", e.name, e.known) from None
    except ConfigError as e:
        raise ConfigError(f"--robot: {e}") from None
    from moim.retarget.cli import pace_overrides

    args.retarget_set = pace_overrides(args.pace, args.mode, args.retarget_set)
    try:
        rcfg = make_config(args.mode, args.robot, overrides=args.retarget_set)
    except ConfigError as e:
        raise ConfigError(f"--retarget-set: {e}") from None
    from moim.envs.config import control_dt
    from moim.robots import get_robot
    from moim.train.cli import names_env_robot
    from moim.train.config import default_config

    # the train stage trains on the reference's robot unless --train-set names env.robot
    follow = [] if names_env_robot(args.train_set) else [f"env.robot={rcfg.robot}"]
    try:
        tcfg = default_config(args.config, backend, [*follow, *args.train_set])
    except ConfigError as e:
        raise ConfigError(f"--train-set: {e}") from None
    env = tcfg.env
    try:
        get_robot(env.robot)
    except UnknownNameError as e:
        raise UnknownNameError("robot (--train-set env.robot)", e.name, e.known) from None
    if env.robot != rcfg.robot:
        raise ConfigError(
            f"--train-set env.robot={env.robot} but --robot {rcfg.robot} makes "
            f"{rcfg.robot!r} references"
        )
    dt, ctrl = float(rcfg.timing.dt), control_dt(env)
    if abs(dt - ctrl) > 1e-6 * ctrl and not env.reference.resample:
        raise ConfigError(
            f"--mode {args.mode} makes references at dt {dt:.6g} s (timing.dt) but the "
            f"--config {args.config} env's control dt is {ctrl:.6g} s (env.substeps x "
            "env.physics_dt); pair --mode faithful with --config study and --mode improved "
            f"with --config improved, or pass --retarget-set timing.dt={ctrl:.6g} or "
            "--train-set env.reference.resample=true"
        )


def run(args: argparse.Namespace) -> int:
    from moim.train.runtime import configure

    backend = configure(args.backend)  # XLA flags before anything initialises JAX
    out = args.out or Path("out") / args.input.stem
    check_options(args, backend, out)  # before any work and before out exists
    top = out.absolute()
    created = [p for p in (top, *top.parents) if not p.exists()]  # out first
    try:
        rc = _run_stages(args, backend, out)
    except BaseException:
        _remove_if_empty(created)
        raise
    if rc:
        _remove_if_empty(created)
    return rc


def _remove_if_empty(created: list[Path]) -> None:
    """A run that failed before writing anything leaves no empty folders behind: removes the
    folders this run created (``out`` and any missing parents), innermost first, if empty."""
    for folder in created:
        if not folder.is_dir() or any(folder.iterdir()):
            return
        folder.rmdir()


def _run_stages(args: argparse.Namespace, backend: str, out: Path) -> int:
    src = args.input
    out.mkdir(parents=True, exist_ok=True)
    log = StageLog(out, args.force)
    is_video = src.suffix.lower() in VIDEO_SUFFIXES

    motion_path = out / "motion.npz"
    key = {"input": file_digest(src), "arm": args.arm, "format": args.format, "video": is_video}
    if log.fresh("motion", key, motion_path):
        print(f"[1/4] motion: cached {motion_path}")
    else:
        print(f"[1/4] motion: {'extracting' if is_video else 'loading'} {src}")
        if is_video:
            from moim.pose.extract import extract_video

            motion = extract_video(src, arm=args.arm).motion
        else:
            from moim.sources import load_motion

            motion = load_motion(src, args.format, args.arm)
        motion.save(motion_path)
        log.record("motion", key)

    ref_path = out / "reference.npz"
    key = {
        "motion": file_digest(motion_path),
        "mode": args.mode,
        "robot": args.robot,
        "set": args.retarget_set,
    }
    if log.fresh("reference", key, ref_path):
        print(f"[2/4] reference: cached {ref_path}")
    else:
        print(f"[2/4] reference: retargeting ({args.mode})")
        from moim.motion.human import HumanMotion
        from moim.retarget import retarget
        from moim.retarget.quality import format_report

        ref = retarget(
            HumanMotion.load(motion_path),
            mode=args.mode,
            robot=args.robot,
            overrides=args.retarget_set or None,
        )
        print(format_report(ref.quality))
        ref.save(ref_path)
        log.record("reference", key)

    run_dir = out / "run"
    key = {
        "reference": file_digest(ref_path),
        "config": args.config,
        "set": args.train_set,
        "backend": backend,
    }
    if log.fresh("train", key, run_dir / "policy.json"):
        print(f"[3/4] train: cached {run_dir}")
    else:
        resume = run_dir.exists() and log.entries.get("train", {}).get("key") == key
        if run_dir.exists() and not resume:
            import shutil

            shutil.rmtree(run_dir)  # made from other inputs: start over
        log.record("train", key, complete=False)
        print(f"[3/4] train: {args.config} config{' (resuming)' if resume else ''} -> {run_dir}")
        from moim.cli import main as moim_main

        argv = [
            "--reference",
            str(ref_path),
            *([] if resume else ["--config", args.config]),  # a resume keeps the run's own
            "--out",
            str(run_dir),
            "--backend",
            backend,
            *sum((["--set", s] for s in args.train_set), []),
        ]
        if resume:
            argv.append("--resume")
        rc = moim_main(["train", *argv])
        if rc:
            return rc
        log.record("train", key, complete=True)

    eval_dir = out / "eval"
    key = {
        "run": file_digest(run_dir / "policy.msgpack"),
        "reference": file_digest(ref_path),
        "video": args.video,
        "video_seconds": args.video_seconds,
    }
    if log.fresh("eval", key, eval_dir / "report.html"):  # an evaluation without one is redone
        print(f"[4/4] eval: cached {eval_dir / 'report.html'}")
    else:
        print("[4/4] eval: policy vs PD replay")
        from moim.eval.cli import main as eval_main

        argv = [
            "--run",
            str(run_dir),
            "--reference",
            str(ref_path),
            "--out",
            str(eval_dir),
            "--video" if args.video else "--no-video",
            "--video-seconds",
            str(args.video_seconds),
        ]
        if is_video:
            argv += ["--source-video", str(src)]
        rc = eval_main(argv)
        if rc:
            return rc
        log.record("eval", key)
    print(f"moim run: done -> {out} (the evaluation as a page: {eval_dir / 'report.html'})")
    return 0


def main(argv: list[str] | None = None) -> int:
    from moim.cli import main as cli_main

    return cli_main(["run", *(sys.argv[1:] if argv is None else argv)])
