"""``moim export``: take a trajectory or a policy out of moim, for a real arm.

    moim export REFERENCE_OR_ROLLOUT.npz -o DIR [--rate 500] [--fit-limits | --force]
    moim export RUN_OR_POLICY_FOLDER -o DIR

A reference motion (``moim retarget``) or a rollout (``moim eval``'s ``rollouts/``) becomes
``DIR/trajectory.csv`` (time, q, qd, qdd per joint), ``DIR/trajectory.yaml`` (a ROS 2
``trajectory_msgs/msg/JointTrajectory``) and ``DIR/limits.json``, at the source's rate or
cubic-resampled (``--rate HZ``). It is checked against the robot's position, velocity,
acceleration and torque limits (torques by MuJoCo inverse dynamics) and refused, naming the
row and joint, when it breaks one, unless ``--force``; ``--fit-limits`` moves it by the least
squares amount that keeps them (2 % margin on speeds and accelerations, 0.01 rad from the
joint ends) and reports how far it moved. The margins are printed and in ``limits.json``.

A run or policy folder (``moim train``) becomes ``DIR/policy.onnx``, ``DIR/normalizer.json``
and ``DIR/policy.json``, which :mod:`moim.deploy` runs without JAX (docs/deploy.md).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from moim.errors import ConfigError, InputError

help = "export a trajectory (CSV, ROS 2 YAML, limit-checked) or a policy (ONNX) for a real arm"


class LimitError(InputError):
    """A trajectory breaks the robot's limits."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "source",
        type=Path,
        metavar="SOURCE",
        help="reference or rollout .npz (a trajectory), or a run/policy folder (a policy)",
    )
    p.add_argument("-o", "--out", type=Path, required=True, help="output folder")
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        metavar="HZ",
        help="resample the trajectory at this rate (cubic spline; default: the source's rate)",
    )
    p.add_argument(
        "--fit-limits",
        action="store_true",
        help="move a trajectory that breaks position/velocity/acceleration limits inside them "
        "(least squares per joint) instead of refusing it",
    )
    p.add_argument(
        "--force", action="store_true", help="write a trajectory even when it breaks a limit"
    )
    p.add_argument(
        "--robot", default=None, help="robot of a rollout file (rollouts do not name it; iiwa14)"
    )
    p.add_argument(
        "--joint-names",
        default=None,
        metavar="A,B,...",
        help="joint names to write instead of the MJCF's (e.g. your driver's A1,...,A7)",
    )


def run(args: argparse.Namespace) -> int:
    from moim.io import check_output_dir

    check_output_dir(args.out)
    if args.source.is_dir():
        return _export_policy(args)
    if not args.source.is_file():
        raise InputError(args.source, "does not exist")
    return _export_trajectory(args)


def _export_policy(args: argparse.Namespace) -> int:
    from moim.export.policy import export_policy

    given = [
        f
        for f, v in (
            ("--rate", args.rate),
            ("--fit-limits", args.fit_limits),
            ("--force", args.force),
            ("--joint-names", args.joint_names),
        )
        if v
    ]
    if given:
        raise ConfigError(f"{', '.join(given)}: for trajectories; {args.source} is a policy folder")
    out = export_policy(args.source, args.out)
    from moim.deploy.policy import load_policy

    policy = load_policy(out)  # read back: what was written runs
    print(
        f"wrote {out}/policy.onnx ({policy.observation_size} observations -> "
        f"{policy.action_size} actions every {policy.control_period:g} s), normalizer.json, "
        "policy.json"
    )
    return 0


def _export_trajectory(args: argparse.Namespace) -> int:
    from moim.export import trajectory as T

    if args.fit_limits and args.force:
        raise ConfigError("--fit-limits and --force: choose one")
    source = T.load_source(args.source, args.robot)
    spec = source.robot
    traj = T.trajectory_of(source, args.rate)
    fit = None
    if args.fit_limits:
        traj, fit = T.fit_to_limits(traj, spec)
    tau = T.inverse_dynamics(traj, spec)
    checks = T.check_limits(traj, spec, tau)
    values = {"position": traj.q, "velocity": traj.qd, "acceleration": traj.qdd, "torque": tau}
    broken = T.describe_violations(traj, checks, values)
    if broken and not args.force:
        remedy = (
            "The fit cannot lower torques; slow the motion down (moim retarget) or pass --force"
            if args.fit_limits
            else "Pass --fit-limits to move it inside them, or --force to write it anyway"
        )
        raise LimitError(
            args.source,
            "the trajectory breaks the robot's limits: " + "; ".join(broken) + f". {remedy}",
        )
    if args.joint_names is not None:
        names = tuple(n.strip() for n in args.joint_names.split(","))
        if len(names) != spec.num_joints or len(set(names)) != len(names) or "" in names:
            raise ConfigError(f"--joint-names needs {spec.num_joints} distinct names, got {names}")
        traj.joint_names = names
    report = {
        "format": "moim.trajectory_export",
        "version": 1,
        "source": {
            "path": str(args.source),
            "kind": source.kind,
            "dt_s": source.dt,
            **{k: source.meta[k] for k in ("mode", "source") if k in source.meta},
        },
        "robot": spec.name,
        "mjcf_joint_names": list(spec.joints),
        "rate_hz": 1.0 / traj.dt,
        "resampled": args.rate is not None,
        "rows": traj.num_rows,
        "duration_s": float(traj.time[-1]),
        "fit": fit,
        "forced": bool(broken),
        "within_limits": not broken,
        "violations": broken,
        "not_checked": [k for k in T.KINDS if k not in checks],
        "limits": T.checks_json(traj, checks),
    }
    files = T.write(args.out, traj, report)
    print(f"{traj.num_rows} rows at {1 / traj.dt:g} Hz ({traj.time[-1]:.2f} s), robot {spec.name}")
    if fit is not None:
        dev = max(fit["max_joint_deviation_rad"])
        print(
            f"fitted inside the limits: joints {', '.join(fit['joints_moved']) or '(none)'} "
            f"moved, at most {dev:.4f} rad, end effector at most "
            f"{100 * fit['max_ee_deviation_m']:.2f} cm (mean {100 * fit['mean_ee_deviation_m']:.3f} cm)"
        )
    for line in T.margins_table(traj, checks):
        print(line)
    for kind in report["not_checked"]:
        print(f"{kind}: not checked ({spec.folder.name}/robot.json gives no {kind} limits)")
    for line in broken:
        print(f"moim export: written with --force, past a limit: {line}", file=sys.stderr)
    print("wrote " + ", ".join(str(f) for f in files))
    return 0
