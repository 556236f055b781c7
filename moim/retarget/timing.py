"""Physical timing: the output's control-rate time grid and the slow-down factor.

Row ``k`` of an improved-mode reference is played at robot time ``k * dt`` and shows the
source at time ``k * dt / time_scale`` (``time_scale >= 1`` slows the motion down). The
automatic time scale is the smallest factor that brings the peak joint speeds of a first,
velocity-unconstrained IK pass within the robot's limits (times a margin).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline


def time_grid(num_source_frames: int, fps: float, dt: float, time_scale: float) -> np.ndarray:
    """Source times [s] of the output rows: ``k * dt / time_scale`` up to the last frame."""
    duration = (num_source_frames - 1) / fps
    rows = int(np.floor(duration * time_scale / dt + 1e-9)) + 1
    return np.arange(rows) * dt / time_scale


def resample(x: np.ndarray, fps: float, source_time: np.ndarray) -> np.ndarray:
    """Cubic-spline ``x`` (T, ...) sampled at ``fps`` to the times ``source_time`` (N,) [s]."""
    x = np.asarray(x, np.float64)
    t = np.arange(x.shape[0]) / fps
    return CubicSpline(t, x, axis=0)(np.clip(source_time, 0.0, t[-1]))


def resample_nearest(x: np.ndarray, fps: float, source_time: np.ndarray) -> np.ndarray:
    """Nearest-frame resampling (for discrete channels such as the hand state)."""
    idx = np.clip(np.round(np.asarray(source_time) * fps).astype(int), 0, len(x) - 1)
    return np.asarray(x)[idx]


def required_time_scale(
    qvel_peak: np.ndarray, velocity_limits: np.ndarray, margin: float, max_scale: float
) -> float:
    """Slow-down factor so that ``qvel_peak`` (J,) [rad/s] fits ``velocity_limits`` (J,).

    ``max(1, margin * max_j(peak_j / limit_j))``, capped at ``max_scale``.
    """
    ratio = float(np.max(np.asarray(qvel_peak) / np.asarray(velocity_limits)))
    return float(min(max(1.0, margin * ratio), max_scale))
