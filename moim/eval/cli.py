"""``python -m moim.eval`` / ``moim eval``: how well does a policy imitate?

Rolls the policy out deterministically over each whole reference, beside the baselines
(``replay``: the reference angles sent straight to the servos; ``study_run=PATH``: a policy
trained with the study-faithful configuration), and writes to ``--out``:

- ``metrics.json``: every metric per reference and overall, per controller, the thresholds,
  the definitions, and whether the policy beats each baseline;
- ``rollouts/<controller>/<reference>.npz``: the rollouts (``moim.rollout`` files);
- ``plots/``: learning curve, deviation curves, joint and link differences, 3D ee path;
- ``videos/<reference>.mp4``: the robot in colour with the reference as a ghost;
- ``report.html``: all of it on one page a person opens, with a 3D replay of each rollout
  beside its reference and the person (:mod:`moim.eval.report_page`; ``moim view`` serves it).

``--rollout CONTROLLER=FILE.npz`` (repeatable) evaluates saved rollouts instead of running.
Everything is checked before anything is written; files are written atomically.

``--sim mujoco`` / ``--sim pybullet`` run the policy (exported to ONNX, through
:class:`moim.deploy.Controller`) and PD replay in MuJoCo C (the robot's MJCF at 1 kHz) or in
PyBullet (the study's iiwa URDF) instead of MJX, with the same metrics;
``--set deploy.latency_s=0.02``, ``deploy.kp_scale=0.8``, ``deploy.noise_q_rad=...`` add
control latency, actuator gain errors and sensor noise (:mod:`moim.sim.config`; in MJX:
latency of one control step and gain errors only).

A grasp policy (``moim train --config grasp``) is evaluated on ``--episodes`` held-out object
placements instead (grasp-and-carry success, drops, tracking error while carrying,
placement error, an MP4 of a carried object): :mod:`moim.eval.grasp_report`.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from dataclasses import fields, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from moim.errors import ConfigError, InputError, UnknownNameError
from moim.paths import SAMPLES_DIR

help = "evaluate a policy on reference motions against baselines (metrics.json, plots, video)"

SAMPLE_REFERENCE = SAMPLES_DIR / "seed" / "sample_video_reference_improved.npz"
POLICY = "policy"
STUDY_RUN = "study_run"
MAX_VIDEO_SIDE = 8192  # offscreen framebuffers beyond this fail on common GL drivers
ROLLOUT_ROBOT = "iiwa14"  # robot of --rollout files when --robot is not given
SIMS = ("mjx", "mujoco", "pybullet")
DEPLOY_PREFIX = "deploy."


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--run",
        type=Path,
        default=None,
        metavar="RUN_OR_POLICY",
        help="run folder or policy to evaluate (default: the shipped tracking policy "
        "data/policies/iiwa14_improved_general; the shipped grasp policy: "
        "data/policies/iiwa14_gripper_grasp_box_lift)",
    )
    p.add_argument(
        "--reference",
        type=Path,
        nargs="+",
        default=None,
        metavar="REF.npz",
        help="reference motions (moim.reference_motion .npz, or the study's qpos "
        "(T, 6) .npz); default: the bundled sample, "
        "data/samples/seed/sample_video_reference_improved.npz (moim retarget of the study video)",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="output folder (default: runs/eval/<run name>)"
    )
    p.add_argument(
        "--baselines",
        default="replay",
        metavar="LIST",
        help="comma-separated: replay, study_run=RUN_DIR; 'none' for none (default: replay)",
    )
    p.add_argument(
        "--rollout",
        action="append",
        default=None,
        metavar="CONTROLLER=FILE.npz",
        help="evaluate a saved rollout instead of running a policy (repeatable; "
        "the policy under test is named 'policy')",
    )
    p.add_argument(
        "--video",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="render an MP4 per reference of the policy (default: on)",
    )
    p.add_argument(
        "--html",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="write report.html: verdict, tables, plots and a 3D replay (default: on)",
    )
    p.add_argument(
        "--source-video",
        type=Path,
        default=None,
        help="put this source video beside the render (rows mapped by the reference's source_time)",
    )
    p.add_argument("--video-size", default="640x480", metavar="WxH")
    p.add_argument("--video-fps", type=float, default=30.0, help="max frames per second")
    p.add_argument(
        "--video-seconds",
        type=float,
        default=None,
        help="render only the first seconds of each rollout",
    )
    p.add_argument(
        "--video-hq",
        action="store_true",
        help="shadows and anti-aliasing (~4x slower on software GL)",
    )
    p.add_argument(
        "--resample",
        action="store_true",
        help="resample references whose dt differs from a policy's control period (cubic "
        "spline) instead of stopping with an error",
    )
    p.add_argument(
        "--robot",
        default=None,
        help=f"robot of the --rollout files (default {ROLLOUT_ROBOT}); a policy is evaluated "
        "on the robot of its own run config, so without --rollout this is ignored",
    )
    p.add_argument(
        "--episodes",
        type=int,
        default=100,
        help="grasp policies: held-out object placements to evaluate (default 100)",
    )
    p.add_argument(
        "--sim",
        choices=SIMS,
        default="mjx",
        help="simulator of the rollouts: mjx (the training env, default), mujoco (MuJoCo C, "
        "the robot MJCF at 1 kHz) or pybullet (the study's iiwa URDF); the last two run the "
        "exported ONNX policy through moim.deploy",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="threshold override, e.g. success_ee_m=0.03 (keys: "
        "success_ee_m, success_joint_sum_rad, saturation_frac, lag_max_shift_s, "
        "chatter_jitter_ratio), or deploy.KEY=VALUE (keys: latency_s, noise_q_rad, "
        "noise_qd_rad_s, kp_scale, kv_scale, gain_error, physics_dt, pybullet_servo, seed)",
    )


# ---- inputs -----------------------------------------------------------------------------


def parse_baselines(text: str) -> dict[str, Path | None]:
    """``"replay,study_run=PATH"`` -> ``{"pd_replay": None, "study_run": Path(PATH)}``."""
    from moim.eval.report import PD_REPLAY

    out: dict[str, Path | None] = {}
    items = [s.strip() for s in text.split(",")]
    if "" in items:  # "," or "replay," read as fewer baselines than meant, without a word
        raise ConfigError(
            f"--baselines {text!r} has an empty item; give replay, {STUDY_RUN}=RUN_DIR or none, "
            "separated by single commas"
        )
    if "none" in items and len(items) > 1:
        raise ConfigError(f"--baselines {text!r}: 'none' cannot be combined with other baselines")
    for item in items:
        if item == "none":
            continue
        if item in ("replay", PD_REPLAY):
            out[PD_REPLAY] = None
        elif item.startswith(f"{STUDY_RUN}="):
            out[STUDY_RUN] = Path(item.split("=", 1)[1])
        else:
            raise ConfigError(f"unknown baseline {item!r}; use replay, {STUDY_RUN}=RUN_DIR or none")
    return out


def parse_thresholds(items: list[str]):
    """The thresholds of the ``--set`` items that are not ``deploy.*``."""
    from moim.config import parse_value
    from moim.eval.report import Thresholds

    th = Thresholds()
    known = [f.name for f in fields(Thresholds)]
    for item in items:
        if item.startswith(DEPLOY_PREFIX):
            continue
        key, _, value = item.partition("=")
        if key not in known or not value:
            raise ConfigError(f"--set {item!r}: use KEY=VALUE with KEY one of {', '.join(known)}")
        v = parse_value(value)
        if not isinstance(v, (int, float)) or isinstance(v, bool) or v <= 0:
            raise ConfigError(f"--set {item!r}: the value must be a positive number")
        th = replace(th, **{key: float(v)})
    return th


def parse_deploy(items: list[str]):
    """The deploy config (:mod:`moim.sim.config`) of the ``--set deploy.KEY=VALUE`` items."""
    from moim.sim.config import deploy_config

    return deploy_config([i[len(DEPLOY_PREFIX) :] for i in items if i.startswith(DEPLOY_PREFIX)])


def rollout_robot(args: argparse.Namespace) -> str:
    """The robot of the ``--rollout`` files: ``--robot``, else the default."""
    return args.robot or ROLLOUT_ROBOT


def check_robot_arg(args: argparse.Namespace) -> None:
    """An unknown ``--robot`` is an error before anything runs (with or without --rollout)."""
    from moim.robots import get_robot

    if args.robot is not None:
        try:
            get_robot(args.robot)
        except UnknownNameError as e:
            raise ConfigError(f"--robot: {e}") from None


def note_ignored_robot(args: argparse.Namespace, robot: str) -> None:
    """Say so when ``--robot`` names another robot than the policy's (it is then unused)."""
    if args.robot is not None and args.robot != robot:
        print(
            f"moim eval: --robot {args.robot} ignored: the policy runs on its config's robot "
            f"{robot} (--robot is for --rollout files)",
            file=sys.stderr,
        )


def check_reference_dts(run_path: Path, env_config, refs, paths) -> None:
    """The references fit the policy at ``run_path`` (robot, joints, limits, dt), before any
    env is built; a dt other than its control period names eval's own remedy
    (``--resample``), unless the env config resamples."""
    try:
        from moim.train.trainer import check_references
    except ModuleNotFoundError:
        return  # no training stage: building the env says so
    try:
        dt = float(env_config.substeps) * float(env_config.physics_dt)
    except (AttributeError, KeyError, TypeError, ValueError):
        return  # a config this moim cannot read: the env build names the run
    remedy = (
        f"the policy {run_path} runs at that dt; pass --resample to resample the reference "
        f"(cubic spline), or use a reference made at dt {dt:.6g} s"
    )
    check_references(env_config, refs, paths, dt_remedy=remedy)


def load_reference(path: Path, robot: str | None):
    """A ReferenceMotion from a moim reference file or the study's qpos (T, 6) file."""
    from moim.sources.study_reference import load_any_reference

    return load_any_reference(path, robot)


def default_policy() -> Path:
    """The shipped tracking policy, ``data/policies/<DEFAULT_POLICY>`` (the others there are
    named with ``--run``)."""
    from moim.paths import DEFAULT_POLICY, POLICIES_DIR

    path = POLICIES_DIR / DEFAULT_POLICY
    if not (path / "policy.json").is_file():
        raise InputError(path, "the shipped policy is missing; pass --run RUN_DIR")
    return path


def run_task(run_path: Path) -> str:
    """The task ("imitate" or "grasp") of a run or policy folder (from its config.json)."""
    import json

    from moim.train.tasks import task_of

    cfg_path = run_path / "config.json"
    if not cfg_path.is_file():
        return "imitate"  # load_run names what is missing
    try:
        return task_of(json.loads(cfg_path.read_text()).get("env", {}))
    except (json.JSONDecodeError, AttributeError) as e:
        raise InputError(cfg_path, f"unreadable run config: {e}") from None


def _names(paths: list[Path]) -> list[str]:
    names: list[str] = []
    for p in paths:
        name, k = p.stem, 2
        while name in names:
            name, k = f"{p.stem}_{k}", k + 1
        names.append(name)
    return names


# ---- the two ways of getting rollouts -----------------------------------------------------


def rollouts_from_policies(args, baselines, deploy=None) -> tuple[dict, dict, dict]:
    """Run the policy and baselines: ``(controllers, references, info)``; ``deploy``: the
    deploy config (latency, noise, gain errors), run in ``args.sim``."""
    from moim.eval import controllers as C

    run_path = args.run if args.run is not None else default_policy()
    runs = {POLICY: C.load_run(run_path)}
    if STUDY_RUN in baselines:
        runs[STUDY_RUN] = C.load_run(baselines[STUDY_RUN])
    robot = str(runs[POLICY].env_config["robot"])
    note_ignored_robot(args, robot)
    ref_paths = list(args.reference or [SAMPLE_REFERENCE])
    refs = [load_reference(p, robot) for p in ref_paths]
    names = _names(ref_paths)
    for r in runs.values():  # before any env is built: eval's own advice
        check_reference_dts(r.path, C.env_config(r, resample=args.resample), refs, ref_paths)
    if args.sim == "mjx":
        controllers, sim = _rollouts_in_mjx(args, runs, refs, ref_paths, names, baselines, deploy)
    else:
        controllers, sim = _rollouts_in_sim(args, runs, refs, ref_paths, names, baselines, deploy)
    info = {c: {"path": str(r.path)} for c, r in runs.items()}
    logs = {c: r.path / "metrics.jsonl" for c, r in runs.items() if r.path.is_dir()}
    return (
        controllers,
        dict(zip(names, zip(ref_paths, refs, strict=True), strict=True)),
        {"runs": info, "logs": logs, "run_name": run_path.name, "sim": sim},
    )


def _rollouts_in_mjx(args, runs, refs, ref_paths, names, baselines, deploy):
    """The policies and PD replay in the MJX env of each run's config (with the deploy
    settings MJX has: one step of latency, gain errors)."""
    from moim.config import apply_overrides
    from moim.eval import controllers as C
    from moim.eval.report import PD_REPLAY
    from moim.sim.config import default_config
    from moim.sim.evaluate import mjx_overrides

    deploy = deploy if deploy is not None else default_config()
    envs = {}
    for c, r in runs.items():
        cfg = C.env_config(r, resample=args.resample)
        period = float(cfg.substeps) * float(cfg.physics_dt)
        cfg = apply_overrides(cfg, mjx_overrides(deploy, period))
        envs[c] = C.make_env(r, cfg, refs, ref_paths)  # checks dt
    controllers = {c: C.rollouts(envs[c], r.policy_fn, names, c) for c, r in runs.items()}
    if PD_REPLAY in baselines:  # under the policy's own physics
        env = envs[POLICY]
        controllers[PD_REPLAY] = C.rollouts(env, C.replay_fn(env), names, PD_REPLAY)
    return controllers, {"sim": "mjx", "deploy": deploy.to_dict()}


def _rollouts_in_sim(args, runs, refs, ref_paths, names, baselines, deploy):
    """The policies (exported to a temporary folder) and PD replay in MuJoCo C or PyBullet
    (:mod:`moim.sim.evaluate`)."""
    import tempfile

    from moim.eval.report import PD_REPLAY
    from moim.sim.config import default_config
    from moim.sim.evaluate import sim_rollouts

    with tempfile.TemporaryDirectory(prefix="moim-export-") as tmp:
        return sim_rollouts(
            args.sim,
            {c: r.path for c, r in runs.items()},
            refs,
            ref_paths,
            names,
            deploy if deploy is not None else default_config(),
            Path(tmp),
            args.resample,
            replay=POLICY if PD_REPLAY in baselines else None,
        )


def rollouts_from_files(args) -> tuple[dict, dict, dict]:
    """Load ``--rollout CONTROLLER=FILE`` rollouts: ``(controllers, references, info)``."""
    from moim.motion.rollout import Rollout

    controllers: dict[str, dict[str, Rollout]] = {}
    for item in args.rollout:
        name, sep, file = item.partition("=")
        if not sep:
            name, file = POLICY, item
        path = Path(file)
        if sep and not name.strip():
            raise InputError(path, f"--rollout {item!r} names no controller (CONTROLLER=FILE.npz)")
        if not sep and not path.exists():
            raise InputError(
                path, "file does not exist (--rollout takes CONTROLLER=FILE.npz or FILE.npz)"
            )
        r = Rollout.load(path)
        ref_name = r.meta.get("reference_name") or Path(str(r.meta.get("reference", path))).stem
        controllers.setdefault(name, {})
        if ref_name in controllers[name]:
            raise InputError(path, f"a second {name!r} rollout for reference {ref_name!r}")
        if r.num_steps < 2:
            raise InputError(path, f"rollout has {r.num_steps} rows; at least 2 are needed")
        controllers[name][ref_name] = r
    refs: dict[str, Any] = {}
    for p, n in zip(args.reference or [], _names(list(args.reference or [])), strict=True):
        refs[n] = (p, load_reference(p, rollout_robot(args)))
    return controllers, refs, {"run_name": "rollouts", "logs": {}}


# ---- outputs ------------------------------------------------------------------------------


def make_plots(controllers: dict, out: Path, logs: dict, spec) -> list[str]:
    from moim.eval import plots

    written: list[str] = []
    refs = sorted({n for per in controllers.values() for n in per})
    for ref in refs:
        group = {c: per[ref] for c, per in controllers.items() if ref in per}
        d = out / "plots" / ref
        written += [
            str(plots.deviation_curves(group, d / "deviation.png", f"{ref}: deviation over time")),
            str(
                plots.joint_differences(
                    group, d / "joints.png", spec.joints, f"{ref}: joint-angle difference q_ref - q"
                )
            ),
            str(
                plots.link_differences(
                    group, d / "links.png", spec.link_bodies, f"{ref}: link position difference"
                )
            ),
            str(plots.ee_path_3d(group, d / "ee_path_3d.png", f"{ref}: end-effector path")),
        ]
    for c, log in logs.items():
        if Path(log).is_file():
            try:
                written.append(
                    str(plots.learning_curve(log, out / "plots" / f"learning_curve_{c}.png"))
                )
            except InputError as e:
                print(f"moim eval: learning curve of {c} skipped: {e}", file=sys.stderr)
    return written


def make_videos(args, rollouts: dict, refs: dict, out: Path, spec) -> dict[str, Any]:
    from moim.eval.render import RenderUnavailable, VideoConfig, render_rollout

    w, h = (int(v) for v in args.video_size.lower().split("x"))  # checked in run()
    cfg = VideoConfig(
        width=w,
        height=h,
        max_fps=args.video_fps,
        high_quality=args.video_hq,
        max_seconds=args.video_seconds,
    )
    done: dict[str, Any] = {}
    for name, r in rollouts.items():
        src_time = None
        if args.source_video is not None:
            if name not in refs:
                raise InputError(
                    args.source_video,
                    f"needs --reference for {name!r} (its source_time maps rows to video frames)",
                )
            src_time = source_times(r, refs[name][1])
        try:
            done[name] = render_rollout(
                r, out / "videos" / f"{name}.mp4", spec, cfg, args.source_video, src_time
            )
        except RenderUnavailable as e:
            return {"status": "skipped", "reason": str(e), "videos": done}
    return {"status": "written", "videos": done}


EVAL_OUTPUTS = ("metrics.json", "plots", "videos", "rollouts", "report.html")  # what eval writes


def clear_earlier_evaluation(out: Path, keep: tuple[str, ...] = ()) -> None:
    """An ``--out`` folder reused for another evaluation would keep the plots, videos and
    rollouts of references no longer evaluated beside the new ones: remove what an earlier
    evaluation wrote there (only where its metrics.json marks it as one; other files stay;
    ``keep``: names not to remove, e.g. rollouts this evaluation reads)."""
    import shutil

    if not (out / "metrics.json").is_file():
        return
    print(f"moim eval: replacing the earlier evaluation in {out}", file=sys.stderr)
    for name in EVAL_OUTPUTS:
        p = out / name
        if name in keep or not os.path.lexists(p):
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def check_video_args(args: argparse.Namespace) -> None:
    """Reject bad video options before anything runs or is written."""
    try:
        w, h = (int(v) for v in args.video_size.lower().split("x"))
    except ValueError:
        w = h = 0
    if w < 16 or h < 16:
        raise ConfigError(f"--video-size must look like 640x480, got {args.video_size!r}")
    if w > MAX_VIDEO_SIDE or h > MAX_VIDEO_SIDE:
        raise ConfigError(
            f"--video-size {args.video_size} is larger than offscreen rendering allows "
            f"(at most {MAX_VIDEO_SIDE} pixels a side)"
        )
    for flag, value in (("--video-fps", args.video_fps), ("--video-seconds", args.video_seconds)):
        if value is not None and not 0 < value < math.inf:  # nan fails this too
            raise ConfigError(f"{flag} must be a positive number, got {value}")
    if args.source_video is not None:
        if not args.source_video.is_file():
            raise InputError(args.source_video, "source video does not exist")
        if len(args.reference or []) != 1:
            raise ConfigError(
                "--source-video needs exactly one --reference (the motion the video shows)"
            )
        check_source_video(args.source_video)


def check_source_video(path: Path) -> None:
    """The source video opens and yields a frame (a corrupt file fails here, not after the
    rollouts)."""
    import cv2

    cap = cv2.VideoCapture(str(path))
    try:
        opened = cap.isOpened()
        ok = opened and cap.read()[0]
    finally:
        cap.release()
    if not ok:
        raise InputError(
            path,
            "cannot open the source video"
            + ("" if not opened else " (no frame could be decoded)")
            + ": a file with no video frames, not a video file OpenCV can read, or corrupt",
        )


def source_times(rollout, ref):
    """Source-motion time [s] (T,) shown by each rollout row (see
    :func:`moim.motion.rollout.reference_times` for how rows are placed on the reference)."""
    import numpy as np

    from moim.motion.rollout import reference_times

    t_ref = np.arange(ref.num_frames) * ref.dt
    return np.interp(reference_times(rollout, ref), t_ref, ref.source_time)


def person_on_rollouts(controllers: dict, refs: dict) -> dict:
    """``{controller: {reference: PersonRows}}`` for the references that store the person."""
    import numpy as np

    from moim.eval.imitation import person_rows
    from moim.motion.rollout import reference_times

    out: dict = {}
    for c, per in controllers.items():
        for name, r in per.items():
            ref = refs.get(name, (None, None))[1]
            if ref is None or ref.human_points is None or ref.source_time is None:
                continue
            if not np.isfinite(ref.human_points).all():
                continue
            first = float(reference_times(r, ref)[0]) / ref.dt
            out.setdefault(c, {})[name] = person_rows(
                ref.human_points, ref.source_time, ref.dt, first, r.num_steps, r.dt
            )
    return out


def run(args: argparse.Namespace) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is imported
    from moim import __version__
    from moim.eval.report import build_report
    from moim.io import check_distinct_inputs, check_output_dir, check_output_file, write_json
    from moim.paths import RUNS_DIR
    from moim.robots import get_robot

    thresholds = parse_thresholds(args.set)
    deploy = parse_deploy(args.set)
    if args.rollout and args.sim != "mjx":
        raise ConfigError("--sim runs policies; --rollout evaluates saved rollouts (drop one)")
    check_distinct_inputs(args.reference or [], "--reference")
    if args.episodes < 1:  # grasp policies use it; a typo for a tracking policy is refused too
        raise ConfigError(f"--episodes must be >= 1, got {args.episodes}")
    check_video_args(args)
    check_robot_arg(args)
    run_path = None if args.rollout else (args.run if args.run is not None else default_policy())
    name = "rollouts" if run_path is None else run_path.name
    out = args.out or RUNS_DIR / "eval" / (name if args.sim == "mjx" else f"{name}-{args.sim}")
    check_output_dir(out)  # before any rollout
    if args.html:
        from moim.eval.report_page import PAGE

        check_output_file(out / PAGE)  # e.g. a folder of that name: refused now, not at the end
    if args.rollout:
        controllers, refs, info = rollouts_from_files(args)
    else:
        from moim.eval.controllers import prepare_runtime

        prepare_runtime()
        if run_task(run_path) == "grasp":
            if args.sim != "mjx" or any(i.startswith(DEPLOY_PREFIX) for i in args.set):
                raise ConfigError("grasp policies are evaluated in MJX only (no --sim, deploy.*)")
            from moim.eval.grasp_report import run_grasp

            return run_grasp(args, run_path)
        controllers, refs, info = rollouts_from_policies(
            args, parse_baselines(args.baselines), deploy
        )
    policy = POLICY if POLICY in controllers else next(iter(controllers))
    spec = get_robot(next((ref.robot for _, ref in refs.values()), rollout_robot(args)))

    meta = {
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "moim_version": __version__,
        "command": " ".join(sys.argv),
        "robot": spec.name,
        "references": {
            n: {
                "path": str(p),
                "frames": ref.num_frames,
                "dt_s": ref.dt,
                "mode": ref.mode,
                "source": ref.source,
            }
            for n, (p, ref) in refs.items()
        },
        "runs": info.get("runs", {}),
        "deterministic": True,
        "sim": info.get("sim"),
    }
    report = build_report(
        controllers,
        policy,
        thresholds,
        spec.joints,
        meta,
        spec.link_bodies,
        person_on_rollouts(controllers, refs),
    )
    clear_earlier_evaluation(out, keep=("rollouts",) if args.rollout else ())
    if not args.rollout:  # keep what was run, to re-evaluate with --rollout
        for c, per in controllers.items():
            for ref, r in per.items():
                r.save(out / "rollouts" / c / f"{ref}.npz")
    write_json(out / "metrics.json", report)  # metrics first: plots/video cannot lose them
    plot_files = make_plots(controllers, out, info["logs"], spec)
    video: dict[str, Any] = (
        make_videos(args, controllers[policy], refs, out, spec)
        if args.video
        else {"status": "skipped", "reason": "--no-video"}
    )
    for v in video.get("videos", {}).values():
        v["path"] = str(Path(v["path"]).relative_to(out))
    # paths relative to the out folder
    report["artifacts"] = {
        "plots": [str(Path(p).relative_to(out)) for p in plot_files],
        "video": video,
    }
    write_json(out / "metrics.json", report)
    for line in report["summary"]:
        print(line)
    if video["status"] != "written" and args.video:
        print(f"video skipped: {video['reason']}", file=sys.stderr)
    print(f"wrote {out / 'metrics.json'}")
    if args.html:
        from moim.eval.report_page import write_report_page

        # --source-video comes with exactly one --reference: the motion every rollout shows
        clips = {n for per in controllers.values() for n in per}
        videos = dict.fromkeys(clips, args.source_video) if args.source_video else {}
        page = write_report_page(
            out, report, controllers, {n: r for n, (_, r) in refs.items()}, spec, videos
        )
        print(f"wrote {page} (open it in a browser, or: moim view {out})")
    return 0


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; before mujoco is imported
    parser = argparse.ArgumentParser(
        prog="python -m moim.eval",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_arguments(parser)
    args = parser.parse_args(argv)
    from moim.cli import run_command

    return run_command("moim eval", run, args)
