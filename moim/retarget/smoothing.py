"""Smoothing: the study's LOWESS on joint angles, and moim's zero-phase low-pass on points."""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, sosfiltfilt
from statsmodels.nonparametric.smoothers_lowess import lowess


def lowess_columns(q: np.ndarray, frac: float) -> np.ndarray:
    """LOWESS (statsmodels, default 3 robustifying iterations) on each column of ``q`` (T, J)
    against the row index, with window ``frac`` of the rows (the study: 0.05)."""
    q = np.asarray(q, np.float64)
    x = np.arange(q.shape[0], dtype=np.float64)
    return np.stack(
        [lowess(q[:, j], x, frac=frac, return_sorted=False) for j in range(q.shape[1])], axis=1
    )


def lowpass(x: np.ndarray, fps: float, cutoff_hz: float, order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth low-pass of ``x`` (T, ...) along time, cutoff ``cutoff_hz`` [Hz].

    Forward-backward filtering (``scipy.signal.sosfiltfilt``, odd padding): no phase lag, and
    slow motion passes with gain ~1, so amplitude is kept below the cutoff. Returns ``x``
    unchanged when ``cutoff_hz <= 0``, when it is at or above the Nyquist rate
    ``fps / 2``, or when the clip is too short to pad.
    """
    x = np.asarray(x, np.float64)
    nyquist = 0.5 * fps
    if cutoff_hz <= 0 or cutoff_hz >= nyquist or x.shape[0] < 4:
        return x.copy()
    sos = np.asarray(butter(order, cutoff_hz / nyquist, btype="low", output="sos"))
    padlen = min(3 * (2 * len(sos) + 1), x.shape[0] - 1)
    return sosfiltfilt(sos, x, axis=0, padlen=padlen)
