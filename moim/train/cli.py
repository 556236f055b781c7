"""Train a tracking policy with Brax PPO in the MJX imitation env.

With no arguments: the improved config on the bundled sample (the study's own training
video), on the GPU when there is one, into runs/<config>-<date>. Examples:

    python -m moim.train --reference ref.npz --set ppo.num_timesteps=2000000
    python -m moim.train --config study --out runs/study
    python -m moim.train --out runs/study --resume     # continue it from its last checkpoint
    python -m moim.train --out runs/study --resume --set ppo.num_timesteps=40000000  # lengthen
    python -m moim.train --config grasp     # imitate-and-grasp on the bundled box lift
    python -m moim.train --reference panda_ref.npz   # trains on the robot the file was made for

A new imitation run trains on the robot its references were made for (``moim retarget
--robot``), unless ``--set env.robot=NAME`` names one; the grasp preset keeps its gripper robot.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from moim.paths import RUNS_DIR, SAMPLES_DIR

help = "train a tracking policy (Brax PPO over MJX) on reference motions"

STUDY_SAMPLE = SAMPLES_DIR / "seed" / "sample_video_reference_qpos6.npz"
SAMPLE_REFERENCE = SAMPLES_DIR / "seed" / "sample_video_reference_improved.npz"
GRASP_REFERENCE = SAMPLES_DIR / "mocap" / "box_lift_reference_improved.npz"


def add_arguments(p: argparse.ArgumentParser) -> None:
    if Path(sys.argv[0]).parts[-2:] == ("train", "__main__.py"):
        p.prog = "python -m moim.train"  # started that way, not as ``moim train``
    p.add_argument(
        "--reference",
        nargs="+",
        metavar="REF.npz",
        help="reference motion files (moim.reference_motion .npz, or the study's "
        "qpos6 .npz); default: the bundled sample (grasp: the bundled box lift)",
    )
    p.add_argument(
        "--config",
        choices=("improved", "study", "grasp"),
        default=None,
        help="preset: improved (default) or study imitation, or grasp (imitate-and-grasp "
        "with the gripper robot); a --resume takes the run's own",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. ppo.num_timesteps=1000000 or "
        "env.reward.scales.joint_vel=0 (repeatable)",
    )
    p.add_argument("--out", type=Path, help="run folder (default: runs/<config>-<time>)")
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last checkpoint, with its own config (--set "
        "may change only ppo.num_timesteps, train.time_limit_s, train.final_rollout, "
        "train.log_every, train.overlap_eval_compile)",
    )
    p.add_argument(
        "--backend",
        choices=("auto", "cpu", "gpu"),
        default="auto",
        help="pick PPO defaults and XLA flags for this backend (default: auto)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def load_reference(path: str | Path):
    """A ReferenceMotion from a moim reference file or the study's qpos6 file."""
    from moim.sources.study_reference import load_any_reference

    return load_any_reference(path)


def bundled_reference(preset: str = "improved") -> Path:
    """The bundled reference a preset trains on without ``--reference``: moim's improved
    retargeting of the study's training video
    (``data/samples/seed/sample_video_reference_improved.npz``, made by ``moim retarget
    data/samples/seed/sample_video_h36m17_3d.npz``); for the study preset the study's own
    reference of that video at its control rate (``sample_video_reference_qpos6.npz``); for
    the grasp preset the box lift (``data/samples/mocap/box_lift_reference_improved.npz``)."""
    return {"grasp": GRASP_REFERENCE, "study": STUDY_SAMPLE}.get(preset, SAMPLE_REFERENCE)


def default_references(preset: str = "improved") -> tuple[list, list[str]]:
    """The preset's :func:`bundled_reference`, loaded. Returns (references, overrides it
    needs: none, its dt is the control period)."""
    return [load_reference(bundled_reference(preset))], []


def names_env_robot(overrides: list[str]) -> bool:
    """True when ``--set`` overrides name ``env.robot``."""
    return any(o.split("=", 1)[0].strip() == "env.robot" for o in overrides)


def robot_of_references(refs: list, paths: list, overrides: list[str]) -> str | None:
    """The robot a new imitation run trains on when ``overrides`` (``--set``) do not name
    ``env.robot``: the one robot the references were made for. None when ``--set`` names it
    (a reference for another robot is then an error naming its file); a ConfigError naming
    the files when they were made for different robots (one policy drives one robot)."""
    from moim.errors import ConfigError

    if names_env_robot(overrides):
        return None
    robots = {ref.robot for ref in refs}
    if len(robots) > 1:
        made = ", ".join(
            f"{Path(p).name} ({ref.robot})" for ref, p in zip(refs, paths, strict=True)
        )
        raise ConfigError(
            f"--reference: the files were made for different robots: {made}; a policy drives "
            "one robot, so train one run per robot (or retarget them all with the same --robot)"
        )
    return robots.pop()


def _resumed_config(args: argparse.Namespace):
    """The saved config of the run a ``--resume`` continues."""
    import json

    from ml_collections import ConfigDict

    from moim.errors import ConfigError, InputError

    if args.out is None:
        raise ConfigError("--resume needs --out, the run folder to continue")
    if args.config is not None:
        raise ConfigError("--resume continues the run's own config; drop --config")
    path = Path(args.out) / "config.json"
    if not path.is_file():
        raise InputError(path, "nothing to resume: the run folder has no config.json")
    try:
        return ConfigDict(json.loads(path.read_text()))
    except json.JSONDecodeError as e:
        raise InputError(path, f"not a moim run config (invalid JSON: {e})") from None


def _preset_of(cfg) -> str:
    from moim.train.tasks import task_of

    return "grasp" if task_of(cfg.env) == "grasp" else cfg.env.get("preset", "improved")


def run(args: argparse.Namespace) -> int:
    from moim.io import check_distinct_inputs, check_output_dir
    from moim.train.runtime import configure, enable_compile_cache

    if args.out is not None:
        check_output_dir(args.out)  # before any work
    check_distinct_inputs(args.reference or [], "--reference")
    backend = configure(args.backend)  # before JAX initialises
    import jax

    from moim import compat
    from moim.config import apply_overrides
    from moim.train.config import default_config, validate
    from moim.train.runtime import describe_machine
    from moim.train.trainer import train

    compat.install()
    enable_compile_cache()
    if backend == "gpu" and jax.default_backend() == "cpu":
        print("moim train: no GPU visible to JAX; using CPU defaults")
        backend = "cpu"
    saved = _resumed_config(args) if args.resume else None
    preset = _preset_of(saved) if saved is not None else (args.config or "improved")
    out = args.out or RUNS_DIR / f"{preset}-{time.strftime('%Y%m%d-%H%M%S')}"
    check_output_dir(out)
    base = saved if saved is not None else default_config(preset, backend)
    ref_paths = list(args.reference) if args.reference else [bundled_reference(preset)]
    if args.reference:
        refs, extra = [load_reference(r) for r in args.reference], []
        robot = robot_of_references(refs, ref_paths, args.set) if preset != "grasp" else None
        if saved is None and robot is not None:
            extra = [f"env.robot={robot}"]
            if robot != base.env.robot:
                print(f"moim train: env.robot={robot}, the robot the references were made for")
    else:
        refs, extra = default_references(preset)
        print(
            f"moim train: bundled sample {bundled_reference(preset).name} "
            f"({refs[0].num_frames} frames "
            f"at dt {refs[0].dt:.4g} s)"
        )
    cfg = apply_overrides(base, args.set if saved is not None else [*extra, *args.set])
    validate(cfg)
    # moim's defaults follow --backend; JAX may still run elsewhere (--backend cpu on a GPU host)
    defaults = "" if jax.default_backend() == backend else f" with {backend} defaults"
    print(
        f"moim train: {preset} config, {describe_machine()}{defaults}, "
        f"{cfg.ppo.num_timesteps:,} env steps x {cfg.ppo.num_envs} envs -> {out}"
    )
    result = train(
        cfg,
        refs,
        out,
        resume=args.resume,
        progress=not args.quiet,
        reference_paths=[str(r) for r in ref_paths],
    )
    print(f"moim train: {result.env_steps:,} env steps in {result.wall_time_s:.0f} s -> {out}")
    if result.stopped == "time_limit":
        print(
            f"moim train: stopped by train.time_limit_s={cfg.train.time_limit_s:g} s at the "
            f"evaluation after it (of {cfg.ppo.num_timesteps:,} planned steps)"
        )
    if "grasp" in result.final:
        from moim.grasp.evaluate import summary_line

        for label, g in result.final["grasp"].items():
            print(f"  {summary_line(label, g)}")
    for row in result.final.get("references", []):
        pol, rep = row["policy"], row["replay"]
        print(
            f"  {Path(row['reference']).name}: policy ee error {100 * pol['ee_error_m']:.2f} "
            f"cm, MPJPE {100 * pol['mpjpe_m']:.2f} cm (PD replay {100 * rep['ee_error_m']:.2f}"
            f" cm); study Table 5.2 best: 9.1 cm"
        )
    warning = chatter_line(result.final.get("references", []))
    if warning:
        print(warning)
    return 0


def chatter_line(rows: list[dict]) -> str | None:
    """A warning when the policy's joints chatter on final.json's references, else None."""
    from moim.eval.report import Thresholds, chatters

    rows = [r for r in rows if "jerk_rms_rad_s3" in r.get("policy", {})]  # older final.json
    shaky = [
        r
        for r in rows
        if chatters(r["policy"]["jerk_rms_rad_s3"], r["policy"]["ref_jerk_rms_rad_s3"])
    ]
    if not shaky:
        return None
    worst = max(
        shaky, key=lambda r: r["policy"]["jerk_rms_rad_s3"] / r["policy"]["ref_jerk_rms_rad_s3"]
    )
    p = worst["policy"]
    return (
        f"moim train: WARNING: the policy's joints chatter on {len(shaky)} of {len(rows)} "
        f"references (joint jerk more than {Thresholds().chatter_jitter_ratio:g}x the "
        f"reference's; {Path(worst['reference']).name}: {p['jerk_rms_rad_s3']:.0f} vs "
        f"{p['ref_jerk_rms_rad_s3']:.1f} rad/s^3). `python -m moim.eval` reports it per motion; "
        'BENCHMARKS.md, "Jitter of the general policy", lists settings that remove it.'
    )
