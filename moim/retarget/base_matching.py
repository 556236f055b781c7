"""The study's base matching (FACTS.md step 3), re-implemented from its description.

Per frame, on the chain ``[thorax, shoulder, elbow, wrist]`` (camera-like frame, z up):

1. translate so the shoulder is the origin;
2. ``v = shoulder - thorax``; rotate **only the thorax point** by the rotation about the axis
   ``z x v`` through ``acos(v_z / |v|)``, written as a quaternion-style matrix with
   ``a = cos(angle / 2)`` and ``(b, c, d) = -axis * sin(angle / 2)``; this puts the thorax
   straight below the shoulder (the shoulder, elbow and wrist keep their camera-frame
   directions);
3. translate so the (rotated) thorax is the origin.

The rotation matrix with ``(b, c, d) = -axis sin`` is the transpose of the usual
axis-angle matrix, i.e. a rotation by ``-angle`` about ``axis``; applied to the thorax
(at ``-v`` from the shoulder) it maps ``-v`` onto ``-|v| z``.
"""

from __future__ import annotations

import numpy as np

_Z = np.array([0.0, 0.0, 1.0])


def study_rotation_matrix(axis: np.ndarray, angle: float) -> np.ndarray:
    """(3, 3) matrix of the study's formula: quaternion ``(a, b, c, d)`` with ``(b, c, d) = -axis sin``."""
    axis = np.asarray(axis, np.float64)
    axis = axis / np.linalg.norm(axis)
    a = np.cos(angle / 2.0)
    b, c, d = -axis * np.sin(angle / 2.0)
    return np.array(
        [
            [a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
            [2 * (b * c + a * d), a * a + c * c - b * b - d * d, 2 * (c * d - a * b)],
            [2 * (b * d - a * c), 2 * (c * d + a * b), a * a + d * d - b * b - c * c],
        ]
    )


def base_match_frame(chain: np.ndarray) -> np.ndarray:
    """(4, 3) chain [m] -> (4, 3) chain with the thorax at the origin, straight below the shoulder."""
    p = np.asarray(chain, np.float64) - chain[1]
    v = p[1] - p[0]
    axis = np.cross(_Z, v)
    angle = float(np.arccos(np.dot(v, _Z) / np.linalg.norm(v)))
    if np.linalg.norm(axis) > 0.0:  # v already along z: nothing to rotate
        p[0] = study_rotation_matrix(axis, angle) @ p[0]
    return p - p[0]


def base_match(points: np.ndarray) -> np.ndarray:
    """(T, 4, 3) [m] -> (T, 4, 3) [m]: :func:`base_match_frame` on every frame."""
    points = np.asarray(points, np.float64)
    return np.stack([base_match_frame(f) for f in points])
