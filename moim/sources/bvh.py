"""BVH motion capture (e.g. CMU-skeleton files) -> HumanMotion.

Parsing uses the ``bvh`` package; forward kinematics is ours. Each joint's local rotation
is the product of its Euler channels **in the order the file lists them** (intrinsic, in
degrees): ``Zrotation Yrotation Xrotation`` gives ``R = Rz(a) Ry(b) Rx(c)``. A joint's
translation from its parent is its ``OFFSET``, with any position channels replacing the
offset on their axes (the root's position channels are its world position). Then
``p = p_parent + R_parent @ t`` and ``R = R_parent @ R_local``.

Chain points (joint names matched case-insensitively, without a ``namespace:`` prefix and
``_``/``.`` separators, for ``Right``/``R`` and ``Left``/``L`` sides, see :data:`PART_NAMES`):
thorax = ``Neck`` (base of the neck; in the CMU skeleton it sits where the clavicles start),
shoulder = the glenohumeral joint ``RightArm`` (CMU's ``RightShoulder`` is the clavicle, so
``*Arm``/``*UpperArm`` are preferred to ``*Shoulder``), elbow = ``RightForeArm``, wrist =
``RightHand``. Pass ``joint_names`` to choose others.

Units: BVH has no unit field. ``scale`` [m per file unit] converts lengths; with
``scale=None`` it is guessed from the rest-pose arm length (shoulder -> wrist, ~0.52 m for an
adult) among :data:`UNIT_SCALES`: metres 1, centimetres 0.01, millimetres 0.001, inches
0.0254, and the CMU database's 0.056444 = 0.0254 / 0.45 (its ASF lengths are inches x 0.45).
A user whose BVH is in metres passes ``scale=1.0``, in centimetres ``scale=0.01``, to
:func:`load_bvh` (``load_motion`` and the command line use the guess, recorded in
``notes["units"]``; a wrong guess fails the arm-length check with a message naming
``scale``). Up axis: BVH is conventionally y up; ``up=None`` detects it from
the rest pose (root -> thorax direction), or pass ``"y"`` / ``"z"``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from bvh import Bvh
from scipy.spatial.transform import Rotation

from moim.errors import InputError
from moim.motion.human import HumanMotion
from moim.sources._mocap import (
    check_arm_lengths,
    check_finite_frames,
    segment_lengths,
    snap_fps,
    y_up_to_z_up,
)

# [m] per file unit, by name. The CMU mocap database's BVH conversion uses 0.056444.
UNIT_SCALES: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.056444,
}
TYPICAL_ARM_M = 0.52  # shoulder -> wrist of an adult [m], for guessing the unit

# Names tried, in order, for each chain point (after normalisation, side added).
PART_NAMES: dict[str, tuple[str, ...]] = {
    "shoulder": ("arm", "upperarm", "humerus", "shoulder"),
    "elbow": ("forearm", "lowerarm", "elbow", "radius"),
    "wrist": ("hand", "wrist"),
}
THORAX_NAMES = ("neck", "neck1", "spine3", "spine2", "chest", "upperchest", "thorax")
SIDES = {"right": ("right", "r"), "left": ("left", "l")}


@dataclass(frozen=True)
class Skeleton:
    """BVH hierarchy: joints in file (depth-first) order; offsets in file units."""

    names: tuple[str, ...]
    parents: tuple[int, ...]  # -1 for the root
    offsets: np.ndarray  # (J, 3) file units, parent frame
    channels: tuple[tuple[str, ...], ...]  # per joint, as listed
    first_channel: tuple[int, ...]  # column of each joint's first channel in a frame row


def _normalise(name: str) -> str:
    return name.split(":")[-1].replace("_", "").replace(".", "").replace(" ", "").lower()


def parse_bvh(path: Path) -> tuple[Skeleton, np.ndarray, float]:
    """Read a BVH file: skeleton, (T, C) channel values and frame time [s]."""
    if not path.exists():
        raise InputError(path, "file does not exist")
    if path.stat().st_size == 0:
        raise InputError(path, "file is empty")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(path, "not a BVH file (not text)") from None
    if "HIERARCHY" not in text[:200] or "ROOT" not in text:
        raise InputError(path, "not a BVH file: no HIERARCHY / ROOT section")
    try:
        mocap = Bvh(text)
        nodes = mocap.get_joints()
        nframes, frame_time = mocap.nframes, mocap.frame_time
    except LookupError as e:  # the bvh package's "number of frames / frame time not found"
        raise InputError(
            path, f"malformed BVH: {e} (MOTION section missing or cut short)"
        ) from None
    except (StopIteration, IndexError, ValueError, TypeError) as e:
        raise InputError(path, f"malformed BVH ({type(e).__name__}: {e})") from None
    names, parents, offsets, channels, first = [], [], [], [], []
    index = {id(n): i for i, n in enumerate(nodes)}
    col = 0
    for node in nodes:
        try:
            offset = [float(v) for v in node["OFFSET"][:3]]
            ch = node["CHANNELS"]
            chans = tuple(ch[1 : 1 + int(ch[0])])
        except (IndexError, ValueError, TypeError):
            raise InputError(
                path, f"joint {node.name!r} has a malformed OFFSET or CHANNELS"
            ) from None
        names.append(node.name)
        parents.append(index.get(id(node.parent), -1))
        offsets.append(offset)
        channels.append(chans)
        first.append(col)
        col += len(chans)
    skel = Skeleton(
        tuple(names), tuple(parents), np.asarray(offsets), tuple(channels), tuple(first)
    )
    rows = mocap.frames
    if len(rows) < nframes:
        raise InputError(
            path, f"truncated: the header says {nframes} frames, the file has {len(rows)}"
        )
    rows = rows[:nframes]
    widths = {len(r) for r in rows}
    if widths != {col}:
        raise InputError(
            path,
            f"every frame must have {col} channel values; found rows of length {sorted(widths)}",
        )
    try:
        values = np.asarray(rows, dtype=np.float64)
    except ValueError:
        raise InputError(path, "frame data holds values that are not numbers") from None
    if values.shape[0] < 2:
        raise InputError(path, f"has {values.shape[0]} frames; need at least 2")
    check_finite_frames(path, values, "frame data")
    if not frame_time > 0:
        raise InputError(path, f"Frame Time must be positive, got {frame_time}")
    return skel, values, float(frame_time)


def forward_kinematics(skel: Skeleton, values: np.ndarray | None) -> np.ndarray:
    """World positions (T, J, 3) [file units, file axes] of every joint.

    ``values`` is (T, C) channel data; ``None`` gives the rest pose (T = 1).
    """
    t = 1 if values is None else values.shape[0]
    pos = np.zeros((t, len(skel.names), 3))
    rots: list[Rotation] = []
    for j, (parent, chans) in enumerate(zip(skel.parents, skel.channels, strict=True)):
        trans = np.repeat(skel.offsets[j][None], t, axis=0)
        order, angles = "", []
        for k, ch in enumerate(chans):
            v = np.zeros(t) if values is None else values[:, skel.first_channel[j] + k]
            axis = "XYZ".index(ch[0].upper())
            if ch.lower().endswith("position"):
                if values is not None:
                    trans[:, axis] = v
            elif ch.lower().endswith("rotation"):
                order += ch[0].upper()
                angles.append(v)
        local = (
            Rotation.from_euler(order, np.stack(angles, axis=1), degrees=True)
            if order
            else Rotation.identity(t)
        )
        if parent < 0:
            pos[:, j], rot = trans, local
        else:
            pos[:, j] = pos[:, parent] + rots[parent].apply(trans)
            rot = rots[parent] * local
        rots.append(rot)
    return pos


def find_joint(skel: Skeleton, part: str, side: str | None) -> str | None:
    """Name of the joint for ``part`` (shoulder/elbow/wrist/thorax) on ``side``, or None."""
    by_norm = {_normalise(n): n for n in skel.names}
    if part == "thorax":
        return next((by_norm[c] for c in THORAX_NAMES if c in by_norm), None)
    assert side is not None
    for stem in PART_NAMES[part]:
        for s in SIDES[side]:
            for cand in (s + stem, stem + s):
                if cand in by_norm:
                    return by_norm[cand]
    return None


def arm_joint_names(path: Path, skel: Skeleton, arm: str) -> tuple[str, str, str, str]:
    """[thorax, shoulder, elbow, wrist] joint names for ``arm``; InputError if any is missing."""
    found = {
        "thorax": find_joint(skel, "thorax", None),
        **{p: find_joint(skel, p, arm) for p in ("shoulder", "elbow", "wrist")},
    }
    missing = [p for p, n in found.items() if n is None]
    if missing:
        raise InputError(
            path,
            f"no joint for the {arm} arm's {', '.join(missing)} (joints: {', '.join(skel.names)}); "
            "pass joint_names=(thorax, shoulder, elbow, wrist)",
        )
    return tuple(found.values())  # type: ignore[return-value]


def guess_scale(skel: Skeleton, shoulder: str, wrist: str) -> tuple[str, float]:
    """Pick the unit in :data:`UNIT_SCALES` whose rest-pose arm length is nearest 0.52 m."""
    rest = forward_kinematics(skel, None)[0]
    arm = float(np.linalg.norm(rest[skel.names.index(wrist)] - rest[skel.names.index(shoulder)]))
    if arm <= 0:
        return "m", 1.0
    name = min(UNIT_SCALES, key=lambda u: abs(np.log(arm * UNIT_SCALES[u] / TYPICAL_ARM_M)))
    return name, UNIT_SCALES[name]


def detect_up(path: Path, skel: Skeleton, thorax: str) -> str:
    """``"y"`` or ``"z"``: the axis the rest-pose root -> thorax vector points along."""
    rest = forward_kinematics(skel, None)[0]
    v = rest[skel.names.index(thorax)] - rest[0]
    k = int(np.argmax(np.abs(v)))
    if k == 0 or v[k] <= 0:
        raise InputError(
            path,
            f"cannot tell the up axis from the rest pose (root -> thorax = {v}); pass up='y' or 'z'",
        )
    return "yz"[k - 1]


def load_bvh(
    path: Path,
    arm: str,
    scale: float | None = None,
    up: str | None = None,
    joint_names: tuple[str, str, str, str] | None = None,
) -> HumanMotion:
    """Load one arm of a BVH file as a z-up :class:`HumanMotion` [m].

    ``scale`` [m per file unit] (None: guessed, see module docstring), ``up`` the file's up
    axis (None: detected), ``joint_names`` = (thorax, shoulder, elbow, wrist) to override the
    name matching. fps = 1 / Frame Time.
    """
    path = Path(path)
    skel, values, frame_time = parse_bvh(path)
    if joint_names is None:
        names = arm_joint_names(path, skel, arm)
        other = find_joint(skel, "shoulder", "left" if arm == "right" else "right")
    else:
        names, other = tuple(joint_names), None
        unknown = [n for n in names if n not in skel.names]
        if unknown:
            raise InputError(
                path, f"joints {unknown} not in the file (joints: {', '.join(skel.names)})"
            )
    unit = "given"
    if scale is None:
        unit, scale = guess_scale(skel, names[1], names[3])
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(path, f"scale must be a positive number of metres per unit, got {scale}")
    up = detect_up(path, skel, names[0]) if up is None else up
    if up not in ("y", "z"):
        raise InputError(path, f"up must be 'y' or 'z', got {up!r}")
    world = forward_kinematics(skel, values) * scale
    if up == "y":
        world = y_up_to_z_up(world)
    idx = [skel.names.index(n) for n in names]
    points = world[:, idx]
    check_arm_lengths(path, points, hint=f" (scale {scale} m/unit); pass scale=")
    other_shoulder = (
        world[:, skel.names.index(other)] if other else np.full((len(values), 3), np.nan)
    )
    notes = {
        "units": f"file units x {scale} m ({unit})",
        "scale_m_per_unit": scale,
        "axes": "y-up -> z-up by (x, y, z) -> (x, -z, y)" if up == "y" else "z-up, unchanged",
        "joints": dict(zip(("thorax", "shoulder", "elbow", "wrist"), names, strict=True)),
        "other_shoulder_joint": other,
        "frame_time_s": frame_time,
        "segment_length_m": segment_lengths(points),
    }
    return HumanMotion(
        points=points,
        other_shoulder=other_shoulder,
        fps=snap_fps(1.0 / frame_time),
        arm=arm,
        source=str(path),
        source_format="bvh",
        notes=notes,
    )
