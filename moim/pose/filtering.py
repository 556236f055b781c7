"""Gaps and temporal smoothing of landmark trajectories, and the numbers that judge them.

* Gaps: runs of frames without a detection. Runs of at most ``max_gap`` frames with a
  detection on both sides are filled by cubic-spline interpolation through all valid
  frames (SciPy ``CubicSpline``: smooth motion keeps its curvature across the gap); longer runs and runs at the start/end stay NaN and
  are reported.
* Smoothing: a zero-phase Butterworth low-pass (``scipy.signal.butter`` second-order
  sections run forward and backward with ``sosfiltfilt``), applied per coordinate to each
  contiguous run of valid frames. Zero phase means no lag; the effective order is twice the
  design order. Runs too short for the filter's padding are left as they are.
* Judging: jitter = RMS over frames of the norm of the second difference of a 3D point
  [m/frame^2]; amplitude = RMS distance of a path from its mean [m]. "Amplitude kept" is the
  ratio filtered / raw.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open ``[start, stop)`` runs of True in a 1-D bool array."""
    m = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


@dataclass
class GapReport:
    """Which frames were missing, filled, or left missing."""

    filled: list[tuple[int, int]]  # [start, stop) runs interpolated
    long: list[tuple[int, int]]  # [start, stop) runs left NaN (too long or at an edge)

    def to_dict(self) -> dict:
        return {
            "interpolated_runs": [list(r) for r in self.filled],
            "interpolated_frames": sum(b - a for a, b in self.filled),
            "long_gaps": [list(r) for r in self.long],
            "long_gap_frames": sum(b - a for a, b in self.long),
        }


def fill_short_gaps(x: np.ndarray, valid: np.ndarray, max_gap: int) -> tuple[np.ndarray, GapReport]:
    """Interpolate runs of ``~valid`` frames no longer than ``max_gap`` in ``x`` (T, ...).

    Returns a copy of ``x`` with the short interior gaps filled and the report.
    """
    from scipy.interpolate import CubicSpline

    x = np.array(x, dtype=np.float64, copy=True)
    valid = np.asarray(valid, bool)
    t = x.shape[0]
    gaps = runs(~valid)
    filled, long = [], []
    for a, b in gaps:
        interior = a > 0 and b < t
        (filled if interior and b - a <= max_gap else long).append((a, b))
    if filled and valid.sum() >= 2:
        idx = np.flatnonzero(valid)
        interp = CubicSpline(idx, x[idx], axis=0, extrapolate=False)
        for a, b in filled:
            x[a:b] = interp(np.arange(a, b))
    elif filled:  # fewer than two valid frames: nothing to interpolate from
        long, filled = sorted(long + filled), []
    return x, GapReport(filled, long)


def butterworth_sos(fps: float, cutoff_hz: float, order: int) -> np.ndarray | None:
    """Second-order sections of a low-pass Butterworth; ``None`` if cutoff >= Nyquist."""
    from scipy.signal import butter

    if cutoff_hz <= 0 or cutoff_hz >= 0.5 * fps:
        return None
    return np.asarray(butter(order, cutoff_hz, btype="low", fs=fps, output="sos"))


def smooth(
    x: np.ndarray, valid: np.ndarray, *, fps: float, cutoff_hz: float, order: int = 2
) -> tuple[np.ndarray, dict]:
    """Zero-phase low-pass of ``x`` (T, ...) along time, per contiguous run of ``valid``.

    Returns the filtered copy and a dict of what was done (for the motion's notes).
    """
    from scipy.signal import sosfiltfilt

    x = np.array(x, dtype=np.float64, copy=True)
    info: dict = {
        "filter": "butterworth_zero_phase",
        "cutoff_hz": cutoff_hz,
        "order": order,
        "fps": fps,
        "unfiltered_runs": [],
    }
    sos = butterworth_sos(fps, cutoff_hz, order)
    if sos is None:
        info["filter"] = "none"
        info["reason"] = f"cutoff {cutoff_hz} Hz is not below the Nyquist rate {fps / 2:g} Hz"
        return x, info
    padlen = 3 * (2 * len(sos) + 1)  # sosfiltfilt's default
    for a, b in runs(valid):
        n = b - a
        if n < 4:  # too short to filter meaningfully
            info["unfiltered_runs"].append([a, b])
            continue
        x[a:b] = sosfiltfilt(sos, x[a:b], axis=0, padtype="odd", padlen=min(padlen, n - 1))
    return x, info


def jitter(path: np.ndarray) -> float:
    """RMS norm of the second difference of a (T, 3) path [m/frame^2], NaN frames skipped."""
    acc = np.linalg.norm(np.diff(np.asarray(path, np.float64), n=2, axis=0), axis=-1)
    acc = acc[np.isfinite(acc)]
    return float(np.sqrt(np.mean(acc**2))) if acc.size else float("nan")


def amplitude(path: np.ndarray) -> float:
    """RMS distance of a (T, 3) path from its mean point [m], NaN frames skipped."""
    p = np.asarray(path, np.float64)
    p = p[np.isfinite(p).all(axis=-1)]
    if not len(p):
        return float("nan")
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=-1))))
