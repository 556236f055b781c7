"""Link rescaling: each segment of a chain keeps its unit direction, its length is set.

Used by both modes: the study's (FACTS.md step 4) applies it to the base-matched chain
[thorax, shoulder, elbow, wrist] with lengths (thorax-shoulder, upper arm, forearm);
improved mode applies it to [shoulder, elbow, wrist] in the robot frame.

Two variants. ``sequential=False`` keeps every segment's own direction
``points[i+1] - points[i]``. ``sequential=True`` is what the study's code computes (it
updates the chain in place): segment ``i`` points from the **already rescaled** point ``i``
to the **original** point ``i + 1``, so when segment ``i-1`` changed length, segment ``i``
changes direction too. Only the sequential variant reproduces the study's retargeted sample
(``sample_video_arm4_retargeted.npz``); FACTS.md's "each segment keeps its unit direction"
does not (0.55 m off on the elbow).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from moim.errors import ConfigError
from moim.robots import RobotSpec

LENGTH_SETS = ("study", "model")


def chain_lengths(spec: RobotSpec, which: str) -> tuple[float, float, float]:
    """(base-to-shoulder, upper arm, forearm) [m]: the study's numbers or the model's own."""
    if which == "study":
        src = spec.study.get("link_lengths_m")
        if not src:
            raise ConfigError(f"robot {spec.name!r} has no 'study' link lengths in robot.json")
    elif which == "model":
        src = spec.link_lengths
    else:
        raise ConfigError(f"rescale.lengths must be one of {LENGTH_SETS}, got {which!r}")
    return (float(src["base_to_shoulder"]), float(src["upper_arm"]), float(src["forearm"]))


def rescale_chain(
    points: np.ndarray, lengths: Sequence[float], *, sequential: bool = False
) -> np.ndarray:
    """(T, N, 3) chain [m] -> same shape: point 0 kept, segment i set to ``lengths[i]`` [m].

    Each new point is the previous *new* point plus ``lengths[i]`` times a unit direction:
    that of ``points[i + 1] - points[i]`` (default), or with ``sequential=True`` that of
    ``points[i + 1] - new[i]`` (the study's in-place update; see the module docstring).
    """
    points = np.asarray(points, np.float64)
    if points.shape[-2] != len(lengths) + 1:
        raise ValueError(f"{points.shape[-2]} points need {points.shape[-2] - 1} lengths")
    out = np.empty_like(points)
    out[..., 0, :] = points[..., 0, :]
    for i, length in enumerate(lengths):
        start = out[..., i, :] if sequential else points[..., i, :]
        seg = points[..., i + 1, :] - start
        out[..., i + 1, :] = out[..., i, :] + length * _unit(seg)
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)
