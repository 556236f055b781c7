"""HumanMotion: 3D human arm motion, the input of retargeting.

File schema (``.npz``, ``format = "moim.human_motion"``, ``version = 1``):

=================  ===========  ==========================================================
key                shape/dtype  meaning
=================  ===========  ==========================================================
format             str          ``"moim.human_motion"``
version            int          1
points             (T, 4, 3) f8 arm chain in metres, world frame, **z up**:
                                [thorax (base), shoulder, elbow, wrist] (``ARM_CHAIN``)
confidence         (T, 4) f8    per-point confidence in [0, 1]; 0 = missing (then the
                                point is NaN in ``points``)
other_shoulder     (T, 3) f8    the opposite shoulder [m], NaN where unknown
fps                f8           frames per second of ``points``
arm                str          ``"right"`` or ``"left"``
source             str          where it came from (file name)
source_format      str          loader name (``h36m``, ``deepmimic``, ``bvh``, ``c3d``,
                                ``mediapipe``)
hand_closed        (T,) f8      optional: hand state, 1 = closed, 0 = open, NaN = unknown
hand_confidence    (T,) f8      optional: confidence of ``hand_closed`` in [0, 1]
h36m17             (T, 17, 3)   optional: the whole Human3.6M-17 skeleton [m], z up
notes              str          optional: JSON with loader details (gaps, units, axes)
=================  ===========  ==========================================================

The world frame is the source's own, only converted to metres with z up; the facing
direction (yaw) is whatever the source had. Retargeting decides how to map it to a robot.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from moim.errors import InputError
from moim.io import check_array, check_format, read_npz, require, save_npz

FORMAT = "moim.human_motion"
VERSION = 1
ARM_CHAIN = ("thorax", "shoulder", "elbow", "wrist")
ARMS = ("right", "left")


@dataclass
class HumanMotion:
    """Per-frame 3D positions of one human arm chain (see module docstring for units)."""

    points: np.ndarray  # (T, 4, 3) [m], world, z up
    fps: float
    arm: str
    source: str
    source_format: str
    confidence: np.ndarray | None = None  # (T, 4) in [0, 1]
    other_shoulder: np.ndarray | None = None  # (T, 3) [m]
    hand_closed: np.ndarray | None = None  # (T,)
    hand_confidence: np.ndarray | None = None  # (T,)
    h36m17: np.ndarray | None = None  # (T, 17, 3) [m]
    notes: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.points = np.asarray(self.points, dtype=np.float64)
        t = self.points.shape[0] if self.points.ndim == 3 else -1
        if self.confidence is None:
            self.confidence = np.where(np.isfinite(self.points).all(-1), 1.0, 0.0)
        if self.other_shoulder is None:
            self.other_shoulder = np.full((max(t, 0), 3), np.nan)
        self.validate(Path(self.source) if self.source else None)

    @property
    def num_frames(self) -> int:
        return int(self.points.shape[0])

    @property
    def duration(self) -> float:
        """Length of the motion [s]."""
        return self.num_frames / self.fps

    def validate(self, path: Path | None = None) -> None:
        """Raise :class:`InputError` (naming ``path``) if any field is malformed."""
        p = path if path is not None else Path("<HumanMotion>")
        check_array(p, "points", self.points, (None, 4, 3), allow_nan=True)
        t = self.num_frames
        if t < 2:
            raise InputError(p, f"needs at least 2 frames, has {t}")
        check_array(p, "confidence", self.confidence, (t, 4))
        check_array(p, "other_shoulder", self.other_shoulder, (t, 3), allow_nan=True)
        if self.hand_closed is not None:
            check_array(p, "hand_closed", self.hand_closed, (t,), allow_nan=True)
        if self.hand_confidence is not None:
            check_array(p, "hand_confidence", self.hand_confidence, (t,))
        if self.h36m17 is not None:
            check_array(p, "h36m17", self.h36m17, (t, 17, 3), allow_nan=True)
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise InputError(p, f"fps must be a positive number, got {self.fps}")
        if self.arm not in ARMS:
            raise InputError(p, f"arm must be one of {ARMS}, got {self.arm!r}")
        missing = ~np.isfinite(self.points).all(-1)
        if missing.all(axis=0).any():
            names = [ARM_CHAIN[i] for i in np.nonzero(missing.all(axis=0))[0]]
            raise InputError(p, f"arm chain point(s) {names} are missing in every frame")

    def save(self, path: str | Path) -> Path:
        """Write the documented ``.npz`` (atomically)."""
        arrays: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            "points": self.points,
            "confidence": np.asarray(self.confidence, np.float64),
            "other_shoulder": np.asarray(self.other_shoulder, np.float64),
            "fps": float(self.fps),
            "arm": self.arm,
            "source": self.source,
            "source_format": self.source_format,
            "notes": json.dumps(self.notes),
        }
        for key in ("hand_closed", "hand_confidence", "h36m17"):
            val = getattr(self, key)
            if val is not None:
                arrays[key] = np.asarray(val, np.float64)
        return save_npz(path, arrays)

    @classmethod
    def load(cls, path: str | Path) -> HumanMotion:
        """Read and validate a HumanMotion file."""
        path = Path(path)
        data = read_npz(path)
        check_format(path, data, FORMAT, (VERSION,))
        opt = {k: data[k] for k in ("hand_closed", "hand_confidence", "h36m17") if k in data}
        try:
            motion = cls(
                points=require(path, data, "points"),
                confidence=require(path, data, "confidence"),
                other_shoulder=require(path, data, "other_shoulder"),
                fps=float(require(path, data, "fps")),
                arm=str(require(path, data, "arm")),
                source=str(require(path, data, "source")),
                source_format=str(require(path, data, "source_format")),
                notes=json.loads(str(data["notes"])) if "notes" in data else {},
                **opt,
            )
        except InputError as e:  # re-word with the file that was read
            raise InputError(path, e.problem) from None
        return motion

    def summary(self) -> dict[str, Any]:
        """A few numbers for ``moim inspect``: segment lengths [m], gaps, duration."""
        seg = np.linalg.norm(np.diff(self.points, axis=1), axis=-1)  # (T, 3)
        names = ("thorax-shoulder", "upper arm", "forearm")
        return {
            "frames": self.num_frames,
            "fps": self.fps,
            "duration_s": round(self.duration, 3),
            "arm": self.arm,
            "source": self.source,
            "source_format": self.source_format,
            "missing_points": int((self.confidence == 0).sum()),
            "segment_length_m": {
                n: {"mean": float(np.nanmean(seg[:, i])), "std": float(np.nanstd(seg[:, i]))}
                for i, n in enumerate(names)
            },
            "hand_channel": self.hand_closed is not None,
        }
