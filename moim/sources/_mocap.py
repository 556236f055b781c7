"""Helpers shared by the motion-capture loaders (DeepMimic, BVH, C3D).

Axes, gap bookkeeping and plausibility checks; no file reading here.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from moim.errors import InputError

# Proper rotation (+90 deg about x) from a y-up frame to moim's z-up frame:
# (x, y, z)_yup -> (x, -z, y)_zup. Right-handed, det = +1.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

# Human-plausible segment lengths [m] (adult upper arm ~0.26-0.33, forearm ~0.20-0.29;
# generous bounds so children and marker offsets pass, unit mistakes do not).
ARM_SEGMENT_RANGE_M = (0.12, 0.5)


def y_up_to_z_up(points: np.ndarray) -> np.ndarray:
    """Rotate (..., 3) points [m] from a y-up to the z-up world frame."""
    return np.asarray(points, np.float64) @ Y_UP_TO_Z_UP.T


def gap_runs(missing: np.ndarray) -> list[tuple[int, int]]:
    """Runs of ``True`` in a (T,) mask as ``(first_frame, length)`` pairs."""
    m = np.concatenate([[False], np.asarray(missing, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    starts, ends = edges[0::2], edges[1::2]
    return [(int(s), int(e - s)) for s, e in zip(starts, ends, strict=True)]


def gap_report(missing: np.ndarray) -> dict[str, Any]:
    """JSON-ready summary of a (T,) missing mask: frame count, runs, longest run."""
    runs = gap_runs(missing)
    return {
        "frames": int(np.asarray(missing, bool).sum()),
        "runs": len(runs),
        "longest_run": max((n for _, n in runs), default=0),
        "first_runs": [list(r) for r in runs[:10]],
    }


def segment_lengths(points: np.ndarray) -> dict[str, dict[str, float]]:
    """Mean/std [m] of thorax-shoulder, upper arm and forearm over frames (NaN ignored)."""
    seg = np.linalg.norm(np.diff(points, axis=1), axis=-1)  # (T, 3)
    names = ("thorax_shoulder", "upper_arm", "forearm")
    return {
        n: {
            "mean": round(float(np.nanmean(seg[:, i])), 5),
            "std": round(float(np.nanstd(seg[:, i])), 5),
        }
        for i, n in enumerate(names)
    }


def check_arm_lengths(path: Path, points: np.ndarray, hint: str = "") -> None:
    """Raise :class:`InputError` unless upper arm and forearm [m] are human-sized.

    ``points`` is (T, 4, 3) [thorax, shoulder, elbow, wrist] in metres. The median over
    frames must lie in :data:`ARM_SEGMENT_RANGE_M`; a wrong unit scale fails here.
    """
    seg = np.linalg.norm(np.diff(points, axis=1), axis=-1)
    lo, hi = ARM_SEGMENT_RANGE_M
    for i, name in ((1, "upper arm"), (2, "forearm")):
        col = seg[:, i][np.isfinite(seg[:, i])]
        if col.size == 0:
            continue
        med = float(np.median(col))
        if not lo <= med <= hi:
            raise InputError(
                path,
                f"{name} is {med:.3f} m long after unit conversion, expected {lo}-{hi} m for a "
                f"human arm; the length unit is probably wrong{hint}",
            )


def check_finite_frames(path: Path, values: np.ndarray, what: str) -> None:
    """Raise :class:`InputError` listing the frames of a (T, ...) array with NaN/inf."""
    bad = ~np.isfinite(values.reshape(values.shape[0], -1)).all(axis=1)
    if bad.any():
        rows = np.flatnonzero(bad)
        raise InputError(
            path,
            f"{what} has NaN/infinite values in {rows.size} frames (first: {rows[:5].tolist()})",
        )


def snap_fps(fps: float, rel_tol: float = 5e-4) -> float:
    """Round a frame rate printed with few digits (1 / 0.008333 = 120.0048) to the integer.

    Left unchanged unless within ``rel_tol`` of an integer (29.97 stays 29.97).
    """
    near = float(round(fps))
    return near if near > 0 and abs(fps - near) <= rel_tol * fps else float(fps)
