"""Physical timing: the output's control-rate time grid and the slow-down factor.

Row ``k`` of an improved-mode reference is played at robot time ``k * dt`` and shows the
source at time ``k * dt / time_scale`` (``time_scale >= 1`` slows the motion down). The
automatic time scale is the smallest factor that brings the peak joint speeds of a first,
velocity-unconstrained IK pass within the robot's limits (times a margin).

A local time scale (:func:`local_time_grid`) slows the playback only where the joints need
it: each stretch of the source plays at the slow-down its own joint speeds ask for (eased
in and out over a window), the rest at the base ``time_scale``.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.ndimage import maximum_filter1d, uniform_filter1d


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


def speed_ratios(
    q: np.ndarray, dt: float, velocity_limits: np.ndarray, margin: float
) -> np.ndarray:
    """Per row of ``q`` (N, J) [rad] at spacing ``dt`` [s]: ``margin * max_j(|dq_j/dt| /
    limit_j)`` (N,), the slow-down that row's joint speeds ask for (row 0 takes row 1's)."""
    v = np.abs(np.diff(np.asarray(q, np.float64), axis=0)) / dt
    r = margin * np.max(v / np.asarray(velocity_limits), axis=1)
    return np.concatenate([r[:1], r]) if r.size else np.zeros(len(q))


# A hold's source time advances by this much [s] over the hold (it needs a step to be a
# function the rows can be interpolated from).
HOLD_STEP_S = 1e-6


def warped_time_grid(
    knots: np.ndarray,
    slowdown: np.ndarray,
    duration: float,
    dt: float,
    holds: list[tuple[float, float]] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """Source times [s] of output rows played at a slow-down that varies along the clip.

    ``knots`` (M,) [s], increasing from 0, and ``slowdown`` (M,) (robot seconds per source
    second there, linear in between, the last value on to ``duration``); each ``holds``
    entry (source time [s], robot seconds) pauses the source at that time for that long.
    Row ``k`` shows the source time at which the robot time reaches ``k * dt``. Returns the
    rows' source times (N,) and the slow-down at each (N,).
    """
    grid = np.asarray(knots, np.float64)
    g = np.asarray(slowdown, np.float64)
    if grid[-1] < duration:
        grid, g = np.append(grid, duration), np.append(g, g[-1])
    if len(holds):  # knots at each hold and just after it, where the robot time jumps
        when = np.asarray([h[0] for h in holds], np.float64)
        new = np.concatenate([when, when + HOLD_STEP_S])
        g = np.interp(np.concatenate([grid, new]), grid, g)
        grid = np.concatenate([grid, new])
        order = np.argsort(grid, kind="stable")
        grid, g = grid[order], g[order]
    robot_time = np.concatenate([[0.0], np.cumsum(np.diff(grid) * 0.5 * (g[1:] + g[:-1]))])
    for when, seconds in holds:  # rows in the jump show the source at ``when``
        robot_time[grid > when] += seconds
    rows = int(np.floor(robot_time[-1] / dt + 1e-6)) + 1  # a row within 1e-6 dt of the end
    out = np.interp(np.arange(rows) * dt, robot_time, grid)
    return out, np.interp(out, grid, g)


def local_time_grid(
    source_time: np.ndarray,
    ratio: np.ndarray,
    duration: float,
    dt: float,
    time_scale: float,
    window_s: float,
    max_scale: float,
    holds: list[tuple[float, float]] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """Source times [s] of the output rows with a slow-down where the joints need it.

    ``source_time`` (M,) [s], increasing from 0, are the rows of a first pass played at the
    base ``time_scale``; ``ratio`` (M,) the slow-down each asks for on top of it
    (:func:`speed_ratios`: ``ratio[i]`` for the step from row ``i - 1`` to ``i``). The local
    factor ``f = max(1, ratio)`` is spread over ``window_s`` of source time on either side (a
    running maximum, then a running mean of the same width, so ``f`` never drops below a
    row's own ratio and the playback speed eases in and out) and capped at
    ``max_scale / time_scale``; the rows follow from
    :func:`warped_time_grid` with the slow-down ``time_scale * f`` and ``holds``.
    """
    st = np.asarray(source_time, np.float64)
    f = np.maximum(1.0, np.nan_to_num(np.asarray(ratio, np.float64)))
    f[:-1] = np.maximum(f[:-1], f[1:])  # ratio[i] is the step from row i - 1: both ends
    if st.size > 1:
        half = int(round(window_s / float(np.median(np.diff(st)))))
        if half > 0:
            f = uniform_filter1d(maximum_filter1d(f, 2 * half + 1, mode="nearest"), 2 * half + 1)
    f = np.minimum(np.maximum(f, 1.0), max_scale / time_scale)  # (the running mean rounds)
    return warped_time_grid(st, time_scale * f, duration, dt, holds)
