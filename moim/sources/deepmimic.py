"""DeepMimic motion clips (``humanoid3d_*.txt`` from pybullet_data) -> HumanMotion.

A clip is JSON ``{"Loop": ..., "Frames": [[...44 numbers...], ...]}``; each row is
:data:`FRAME_LAYOUT`: frame duration [s], root position [m] (y up), root orientation and the
local rotation of every spherical joint as quaternions **w, x, y, z** (not always unit length:
normalised here), and knee/elbow angles [rad] about the joint's z axis.

Positions come from forward kinematics of the DeepMimic humanoid (``humanoid.urdf``, the copy
bundled in ``data/samples/deepmimic``): joint origins are read from the URDF and multiplied
by :data:`URDF_SCALE` = 0.25, the ``globalScaling`` pybullet loads it with (upper arm
1.099 * 0.25 = 0.275 m, forearm 1.036 * 0.25 = 0.259 m). The root position is already in
metres and is not scaled. Each link frame is ``T_parent @ origin(xyz, rpy) @ R_joint(q)``.

Points: thorax = the ``neck`` joint (base of the neck, between the shoulders, like the
Human3.6M "thorax"), shoulder = the ``*_shoulder`` joint, elbow = the ``*_elbow`` joint,
wrist = the ``*_wrist`` link origin (end of the forearm). The clip's y-up world is turned
z up by :data:`moim.sources._mocap.Y_UP_TO_Z_UP`; the humanoid faces +x, its right is -y.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from moim.errors import InputError
from moim.motion.human import HumanMotion
from moim.paths import SAMPLES_DIR
from moim.sources._mocap import (
    check_arm_lengths,
    check_finite_frames,
    segment_lengths,
    snap_fps,
    y_up_to_z_up,
)

HUMANOID_URDF = SAMPLES_DIR / "deepmimic" / "humanoid.urdf"
URDF_SCALE = 0.25  # pybullet's globalScaling for humanoid.urdf in its DeepMimic envs

# (name, width) of each field of a frame row, in order.
FRAME_LAYOUT: tuple[tuple[str, int], ...] = (
    ("duration", 1), ("root_pos", 3), ("root", 4), ("chest", 4), ("neck", 4),
    ("right_hip", 4), ("right_knee", 1), ("right_ankle", 4), ("right_shoulder", 4),
    ("right_elbow", 1), ("left_hip", 4), ("left_knee", 1), ("left_ankle", 4),
    ("left_shoulder", 4), ("left_elbow", 1),
)  # fmt: skip
FRAME_WIDTH = sum(w for _, w in FRAME_LAYOUT)  # 44

# URDF joint whose child link origin is each chain point.
ARM_JOINTS = {
    "right": ("neck", "right_shoulder", "right_elbow", "right_wrist"),
    "left": ("neck", "left_shoulder", "left_elbow", "left_wrist"),
}
OTHER_SHOULDER = {"right": "left_shoulder", "left": "right_shoulder"}


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: origin [m] (already scaled) and rpy [rad] in the parent link frame."""

    name: str
    type: str
    parent: str
    child: str
    xyz: np.ndarray  # (3,) [m]
    rpy: np.ndarray  # (3,) [rad]
    axis: np.ndarray  # (3,) unit


def parse_urdf_joints(path: Path, scale: float = URDF_SCALE) -> dict[str, UrdfJoint]:
    """Read every ``<joint>`` of a URDF; origins multiplied by ``scale``.

    Trailing NUL bytes (pybullet_data's ``humanoid.urdf`` ends with one) are ignored.
    """
    try:
        root = ET.fromstring(path.read_bytes().rstrip(b"\x00 \t\r\n"))
    except (OSError, ET.ParseError) as e:
        raise InputError(path, f"cannot read the humanoid URDF ({e})") from None
    joints: dict[str, UrdfJoint] = {}
    for j in root.iter("joint"):
        origin, axis = j.find("origin"), j.find("axis")
        parent, child = j.find("parent"), j.find("child")
        if parent is None or child is None:
            raise InputError(path, f"joint {j.get('name')!r} lacks <parent> or <child>")
        xyz = (
            [0.0] * 3 if origin is None else [float(v) for v in origin.get("xyz", "0 0 0").split()]
        )
        rpy = (
            [0.0] * 3 if origin is None else [float(v) for v in origin.get("rpy", "0 0 0").split()]
        )
        ax = (
            [1.0, 0.0, 0.0]
            if axis is None
            else [float(v) for v in axis.get("xyz", "1 0 0").split()]
        )
        name = str(j.get("name"))
        joints[name] = UrdfJoint(
            name=name,
            type=str(j.get("type")),
            parent=str(parent.get("link")),
            child=str(child.get("link")),
            xyz=np.asarray(xyz) * scale,
            rpy=np.asarray(rpy),
            axis=np.asarray(ax) / np.linalg.norm(ax),
        )
    return joints


def read_clip(path: Path) -> tuple[np.ndarray, object]:
    """Read a DeepMimic clip: ``Frames`` as a (T, 44) float array and its ``Loop`` value."""
    if not path.exists():
        raise InputError(path, "file does not exist")
    if path.stat().st_size == 0:
        raise InputError(path, "file is empty")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(path, f"not a DeepMimic clip: not valid JSON ({e})") from None
    if not isinstance(data, dict) or "Frames" not in data:
        got = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise InputError(
            path, f"not a DeepMimic clip: expected a JSON object with 'Frames', got {got}"
        )
    rows = data["Frames"]
    if not isinstance(rows, list) or len(rows) < 2:
        raise InputError(path, "'Frames' must be a list of at least 2 frames")
    widths = {len(r) if isinstance(r, list) else -1 for r in rows}
    if widths != {FRAME_WIDTH}:
        raise InputError(
            path,
            f"every frame must have {FRAME_WIDTH} numbers (duration, root pos, quaternions, "
            f"angles); found rows of length {sorted(widths)}",
        )
    try:
        frames = np.asarray(rows, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(path, "'Frames' holds values that are not numbers") from None
    check_finite_frames(path, frames, "'Frames'")
    return frames, data.get("Loop")


def split_frames(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Split (T, 44) rows into named fields per :data:`FRAME_LAYOUT`."""
    out, i = {}, 0
    for name, width in FRAME_LAYOUT:
        out[name] = frames[:, i : i + width]
        i += width
    return out


def _quat_wxyz(path: Path, name: str, q: np.ndarray) -> Rotation:
    norm = np.linalg.norm(q, axis=1)
    if (norm < 1e-6).any():
        raise InputError(path, f"{name} quaternion has zero length in frame {int(np.argmin(norm))}")
    q = q / norm[:, None]
    return Rotation.from_quat(q[:, [1, 2, 3, 0]])


def humanoid_fk(
    path: Path, fields: dict[str, np.ndarray], joints: dict[str, UrdfJoint]
) -> dict[str, np.ndarray]:
    """World (y-up) origin [m] of every URDF joint's child link, each (T, 3).

    ``fields`` from :func:`split_frames`; spherical joints take the clip's quaternion of the
    same name, revolute joints its angle about the URDF axis, fixed joints none.
    """
    t = fields["root_pos"].shape[0]
    pose: dict[str, tuple[np.ndarray, Rotation]] = {}
    base = {j.parent for j in joints.values()} - {j.child for j in joints.values()}
    for link in base:
        pose[link] = (fields["root_pos"], _quat_wxyz(path, "root", fields["root"]))
    pending = dict(joints)
    while pending:
        ready = [j for j in pending.values() if j.parent in pose]
        if not ready:
            raise InputError(path, f"URDF joints {sorted(pending)} are not connected to the root")
        for j in ready:
            p_parent, r_parent = pose[j.parent]
            r_origin = Rotation.from_euler("xyz", j.rpy)  # URDF rpy: fixed-axis roll, pitch, yaw
            if j.type == "spherical" and j.name in fields:
                r_joint = _quat_wxyz(path, j.name, fields[j.name])
            elif j.type in ("revolute", "continuous") and j.name in fields:
                r_joint = Rotation.from_rotvec(fields[j.name][:, :1] * j.axis[None])
            else:
                r_joint = Rotation.identity(t)
            pose[j.child] = (p_parent + r_parent.apply(j.xyz), r_parent * r_origin * r_joint)
            del pending[j.name]
    return {name: pose[j.child][0] for name, j in joints.items()}


def load_deepmimic(path: Path, arm: str, urdf: Path | None = None) -> HumanMotion:
    """Load one arm of a DeepMimic clip as a z-up :class:`HumanMotion` [m].

    ``urdf`` defaults to the bundled ``humanoid.urdf`` (:data:`HUMANOID_URDF`).
    ``fps`` = 1 / the frame duration (median of the positive ones: the last row's duration is 0
    in looping clips), rounded to an integer when within 0.05 % of one (0.033332 s -> 30).
    """
    path = Path(path)
    frames, loop = read_clip(path)
    urdf = HUMANOID_URDF if urdf is None else Path(urdf)
    joints = parse_urdf_joints(urdf)
    needed = (*ARM_JOINTS[arm], OTHER_SHOULDER[arm])
    missing = [n for n in needed if n not in joints]
    if missing:
        raise InputError(urdf, f"humanoid URDF lacks joints {missing} (has: {sorted(joints)})")
    durations = frames[:, 0]
    positive = durations[durations > 0]
    if positive.size == 0:
        raise InputError(path, "every frame duration is 0 or negative; cannot tell the fps")
    dt = float(np.median(positive))
    fields = split_frames(frames)
    world = humanoid_fk(path, fields, joints)
    points = y_up_to_z_up(np.stack([world[n] for n in ARM_JOINTS[arm]], axis=1))
    check_arm_lengths(path, points)
    notes = {
        "units": "m (URDF offsets x 0.25, root position as stored)",
        "axes": "clip y-up -> z-up by (x, y, z) -> (x, -z, y); humanoid faces +x",
        "urdf": str(urdf),
        "urdf_scale": URDF_SCALE,
        "points_from": dict(
            zip(("thorax", "shoulder", "elbow", "wrist"), ARM_JOINTS[arm], strict=True)
        ),
        "frame_duration_s": dt,
        "loop": loop if isinstance(loop, str | int | float | bool) else None,
        "segment_length_m": segment_lengths(points),
    }
    return HumanMotion(
        points=points,
        other_shoulder=y_up_to_z_up(world[OTHER_SHOULDER[arm]]),
        fps=snap_fps(1.0 / dt),
        arm=arm,
        source=str(path),
        source_format="deepmimic",
        notes=notes,
    )
