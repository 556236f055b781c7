"""MediaPipe Pose world landmarks made elsewhere -> :class:`moim.motion.HumanMotion`.

File schema (``.npz``, no pickles), format name ``mediapipe``:

===============  ============  ============================================================
key              shape/dtype   meaning
===============  ============  ============================================================
world_landmarks  (T, 33, 3) f  BlazePose ``pose_world_landmarks`` in MediaPipe's world
                               frame: metres, origin at the hip midpoint, x toward image
                               right, y toward image bottom, z away from the camera; a row
                               of NaN = no detection in that frame. (1, T, 33, 3) accepted.
visibility       (T, 33) f     optional: landmark ``visibility`` in [0, 1] (default 1)
fps              scalar f      optional: frames per second (default 30)
===============  ============  ============================================================

Write one from MediaPipe with, per frame,
``[(p.x, p.y, p.z) for p in results.pose_world_landmarks.landmark]``. The arrays go through
the same steps as ``moim extract`` (gap filling, zero-phase low-pass, z-up rotation,
H36M-17 and arm-chain mapping, hand state from the pose hand points); see
:mod:`moim.pose.extract`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from moim.errors import InputError
from moim.io import read_npz
from moim.motion.human import HumanMotion

DEFAULT_FPS = 30.0


def load_mediapipe_landmarks(path: Path, arm: str, fps: float | None = None) -> HumanMotion:
    """Read a ``world_landmarks`` .npz (schema above) and build the arm motion."""
    from moim.pose.extract import landmarks_to_motion

    path = Path(path)
    data = read_npz(path)
    if "world_landmarks" not in data:
        raise InputError(
            path, f"no key 'world_landmarks' (has: {', '.join(sorted(data)) or 'none'})"
        )
    wl = np.asarray(data["world_landmarks"])
    if wl.ndim == 4 and wl.shape[0] == 1:
        wl = wl[0]
    if not np.issubdtype(wl.dtype, np.number):
        raise InputError(path, f"'world_landmarks' must be numeric, got {wl.dtype}")
    if wl.ndim != 3 or wl.shape[1:] != (33, 3):
        raise InputError(path, f"'world_landmarks' has shape {wl.shape}, expected (T, 33, 3)")
    t = wl.shape[0]
    if t < 2:
        raise InputError(path, f"'world_landmarks' has {t} frame(s); need at least 2")
    wl = wl.astype(np.float64)
    if np.isinf(wl).any():
        raise InputError(path, "'world_landmarks' has infinite values")
    wl[~np.isfinite(wl).all(axis=(1, 2))] = np.nan  # a partly-NaN row counts as undetected
    vis = None
    if "visibility" in data:
        vis = np.asarray(data["visibility"])
        if not np.issubdtype(vis.dtype, np.number) or vis.shape != (t, 33):
            raise InputError(path, f"'visibility' has shape {vis.shape}, expected ({t}, 33)")
        vis = np.nan_to_num(vis.astype(np.float64), nan=0.0)
        if (vis < 0).any() or (vis > 1).any():
            raise InputError(path, "'visibility' must be in [0, 1]")
    if fps is None:
        fps = float(data["fps"]) if "fps" in data else DEFAULT_FPS
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(path, f"'fps' must be a positive number, got {fps}")
    if not np.isfinite(wl).any():
        raise InputError(path, "no person detected in any frame ('world_landmarks' is all NaN)")
    return landmarks_to_motion(
        wl, vis, fps=fps, arm=arm, source=str(path), notes={"fps_from_file": "fps" in data}
    )
