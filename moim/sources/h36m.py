"""Human3.6M 17-joint 3D poses (the study's pose stage output), key ``reconstruction``.

Joint order: 0 pelvis, 1 r_hip, 2 r_knee, 3 r_ankle, 4 l_hip, 5 l_knee, 6 l_ankle, 7 spine,
8 thorax, 9 neck/nose, 10 head, 11 l_shoulder, 12 l_elbow, 13 l_wrist, 14 r_shoulder,
15 r_elbow, 16 r_wrist. The study's lifter writes z up, metre-like units; the frame rate
is not stored, so ``fps`` defaults to 30 (``--fps`` on the command line overrides it).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from moim.errors import InputError
from moim.io import read_npz
from moim.motion.human import HumanMotion

H36M_JOINTS = (
    "pelvis",
    "r_hip",
    "r_knee",
    "r_ankle",
    "l_hip",
    "l_knee",
    "l_ankle",
    "spine",
    "thorax",
    "neck",
    "head",
    "l_shoulder",
    "l_elbow",
    "l_wrist",
    "r_shoulder",
    "r_elbow",
    "r_wrist",
)
# Arm chain [thorax, shoulder, elbow, wrist] per arm (FACTS step 2: [8, 14, 15, 16] for right).
ARM_INDICES = {"right": (8, 14, 15, 16), "left": (8, 11, 12, 13)}
OTHER_SHOULDER = {"right": 11, "left": 14}
DEFAULT_FPS = 30.0


def arm_from_h36m(
    joints: np.ndarray,
    arm: str,
    *,
    fps: float,
    source: str,
    source_format: str = "h36m",
    confidence17: np.ndarray | None = None,
    notes: dict | None = None,
) -> HumanMotion:
    """Build a HumanMotion from (T, 17, 3) Human3.6M joints [m], z up."""
    idx = list(ARM_INDICES[arm])
    conf = None if confidence17 is None else np.asarray(confidence17, float)[:, idx]
    return HumanMotion(
        points=joints[:, idx],
        confidence=conf,
        other_shoulder=joints[:, OTHER_SHOULDER[arm]],
        fps=fps,
        arm=arm,
        source=source,
        source_format=source_format,
        h36m17=joints,
        notes=notes or {},
    )


def load_h36m(path: Path, arm: str, fps: float = DEFAULT_FPS) -> HumanMotion:
    data = read_npz(path)
    if "reconstruction" not in data:
        raise InputError(
            path, f"no key 'reconstruction' (has: {', '.join(sorted(data)) or 'none'})"
        )
    rec = np.asarray(data["reconstruction"])
    if rec.ndim == 4 and rec.shape[0] == 1:  # (1, T, 17, 3) as some lifters write
        rec = rec[0]
    if rec.ndim != 3 or rec.shape[1:] != (17, 3):
        raise InputError(path, f"'reconstruction' has shape {rec.shape}, expected (T, 17, 3)")
    if rec.shape[0] < 2:
        raise InputError(path, f"'reconstruction' has {rec.shape[0]} frames; need at least 2")
    if not np.issubdtype(rec.dtype, np.number):
        raise InputError(path, f"'reconstruction' must be numeric, got {rec.dtype}")
    rec = rec.astype(np.float64)
    bad = ~np.isfinite(rec[:, list(ARM_INDICES[arm])]).all(axis=(1, 2))
    if bad.all():
        raise InputError(path, f"the {arm} arm chain is NaN in every frame")
    conf = np.where(np.isfinite(rec).all(-1), 1.0, 0.0)
    notes = {"nan_frames": np.nonzero(bad)[0].tolist()[:50], "nan_frame_count": int(bad.sum())}
    return arm_from_h36m(rec, arm, fps=fps, source=str(path), confidence17=conf, notes=notes)
