"""Resampling in time: gap filling, spline upsampling, and the study's jump interpolation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from moim.errors import InputError


def fill_gaps(
    points: np.ndarray, fps: float, max_gap_s: float, path: Path | None = None
) -> tuple[np.ndarray, int]:
    """Fill NaN frames of ``points`` (T, ...) [m] by cubic interpolation over time.

    A frame is missing when any of its coordinates is NaN. Runs of missing frames up to
    ``max_gap_s`` [s] long are filled (interior gaps by a cubic spline through the valid
    frames, gaps at either end by the nearest valid frame); a longer run is an
    :class:`InputError` naming the frames. Returns ``(filled, number of frames filled)``.
    """
    points = np.asarray(points, np.float64)
    flat = points.reshape(points.shape[0], -1)
    bad = np.asarray(~np.isfinite(flat).all(axis=1), bool)
    if not bad.any():
        return points, 0
    if bad.all():
        raise InputError(path, "every frame has missing (NaN) arm points")
    max_run = int(np.floor(max_gap_s * fps + 1e-9))
    for start, stop in _runs(bad):
        if stop - start > max_run:
            raise InputError(
                path,
                f"arm points missing (NaN) in frames {start}..{stop - 1} "
                f"({(stop - start) / fps:.2f} s); gaps longer than {max_gap_s} s "
                "(setting gaps.max_gap_s) are not filled",
            )
    good = np.nonzero(~bad)[0]
    out = flat.copy()
    if good.size >= 2:
        spline = CubicSpline(good, flat[good], axis=0)
        inner = np.nonzero(
            bad & (np.arange(len(bad)) > good[0]) & (np.arange(len(bad)) < good[-1])
        )[0]
        out[inner] = spline(inner)
    out[: good[0]] = flat[good[0]]
    out[good[-1] + 1 :] = flat[good[-1]]
    return out.reshape(points.shape), int(bad.sum())


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) index ranges where ``mask`` is true."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts, stops = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def upsample(x: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Cubic-spline ``x`` (T, ...) over its frame index to ``n`` evenly spaced samples.

    Returns ``(samples (n, ...), fractional source frame index (n,))``. As the study, only
    when ``T < n``; otherwise ``x`` is returned unchanged.
    """
    x = np.asarray(x, np.float64)
    t = x.shape[0]
    if t >= n:
        return x.copy(), np.arange(t, dtype=np.float64)
    u = np.linspace(0.0, t - 1.0, n)
    return CubicSpline(np.arange(t), x, axis=0)(u), u


def jump_indices(q: np.ndarray, threshold: float) -> np.ndarray:
    """Rows ``t`` where ``|q[t+1] - q[t]|`` (Euclidean norm over joints) exceeds ``threshold``."""
    return np.nonzero(np.linalg.norm(np.diff(q, axis=0), axis=1) > threshold)[0]


def interpolate_jumps(
    q: np.ndarray, threshold: float, points: int
) -> tuple[np.ndarray, np.ndarray]:
    """The study's gap densification (FACTS.md step 6).

    For each jump ``t`` (see :func:`jump_indices`), ``points`` samples of a per-joint cubic
    spline (through all rows, over the row index) at ``linspace(t, t + 1, points)`` are
    inserted between rows ``t`` and ``t + 1`` (so both end rows appear twice, as in the
    study). Returns ``(q_dense (T + points * jumps, J), fractional row index of each row)``.
    """
    q = np.asarray(q, np.float64)
    jumps = set(jump_indices(q, threshold).tolist())
    pieces: list[np.ndarray] = []
    for t in range(q.shape[0]):
        pieces.append(np.array([float(t)]))
        if t in jumps:
            pieces.append(np.linspace(t, t + 1.0, points))
    u = np.concatenate(pieces)
    return CubicSpline(np.arange(q.shape[0]), q, axis=0)(u), u
