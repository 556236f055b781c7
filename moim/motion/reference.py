"""ReferenceMotion: a robot joint trajectory to imitate, the output of retargeting.

File schema (``.npz``, ``format = "moim.reference_motion"``, ``version = 1``):

=============  ============  ==============================================================
key            shape/dtype   meaning
=============  ============  ==============================================================
format         str           ``"moim.reference_motion"``
version        int           1
robot          str           robot name in the registry (``moim.robots``), e.g. ``iiwa14``
joint_names    (J,) str      MJCF joint names, in the order of ``qpos`` columns
dt             f8            time between rows [s] (the control period it was made for)
qpos           (T, J) f8     joint angles [rad]
qvel           (T, J) f8     joint velocities [rad/s] (finite differences of ``qpos``)
site_names     (S,) str      robot sites whose positions are stored, e.g. shoulder, elbow,
                             wrist, ee
site_pos       (T, S, 3) f8  forward kinematics of ``qpos`` at those sites [m], robot base
                             frame (x forward, z up)
human_points   (T, 4, 3) f8  the retargeted human chain [thorax, shoulder, elbow, wrist] [m],
                             robot base frame: the targets the IK tried to reach
source_time    (T,) f8       time in the source motion [s] that each row shows (non-decreasing;
                             its steps vary with a local time scale, and it stands still
                             where the source holds)
mode           str           ``faithful`` (the study's method) or ``improved``
source         str           the HumanMotion (or other) file it was made from
settings       str (JSON)    every retargeting setting
quality        str (JSON)    the quality report (see ``moim.retarget.quality``)
hand_closed    (T,) f8       optional: hand state 1 closed / 0 open / NaN unknown
=============  ============  ==============================================================
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from moim.errors import InputError
from moim.io import check_array, check_format, read_npz, require, save_npz

FORMAT = "moim.reference_motion"
VERSION = 1
MODES = ("faithful", "improved", "imported")


@dataclass
class ReferenceMotion:
    """A robot reference trajectory (see the module docstring for units and frames)."""

    robot: str
    joint_names: tuple[str, ...]
    dt: float
    qpos: np.ndarray  # (T, J) [rad]
    site_names: tuple[str, ...]
    site_pos: np.ndarray  # (T, S, 3) [m]
    human_points: np.ndarray  # (T, 4, 3) [m]
    mode: str
    source: str
    qvel: np.ndarray | None = None  # (T, J) [rad/s]
    source_time: np.ndarray | None = None  # (T,) [s]
    settings: dict[str, Any] = field(default_factory=dict)
    quality: dict[str, Any] = field(default_factory=dict)
    hand_closed: np.ndarray | None = None  # (T,)

    def __post_init__(self) -> None:
        self.qpos = np.asarray(self.qpos, np.float64)
        self.joint_names = tuple(str(n) for n in self.joint_names)
        self.site_names = tuple(str(n) for n in self.site_names)
        if self.qvel is None:
            self.qvel = finite_difference(self.qpos, self.dt)
        if self.source_time is None:
            self.source_time = np.arange(self.qpos.shape[0]) * self.dt
        self.validate()

    @property
    def num_frames(self) -> int:
        return int(self.qpos.shape[0])

    @property
    def duration(self) -> float:
        """Length [s] at ``dt`` per row."""
        return self.num_frames * self.dt

    def site(self, name: str) -> np.ndarray:
        """Positions (T, 3) [m] of one stored site."""
        if name not in self.site_names:
            raise KeyError(f"site {name!r} not stored; stored: {list(self.site_names)}")
        return self.site_pos[:, self.site_names.index(name)]

    def validate(self, path: Path | None = None) -> None:
        p = path if path is not None else Path(self.source or "<ReferenceMotion>")
        j, s = len(self.joint_names), len(self.site_names)
        check_array(p, "qpos", self.qpos, (None, j))
        t = self.num_frames
        if t < 2:
            raise InputError(p, f"reference needs at least 2 frames, has {t}")
        check_array(p, "qvel", self.qvel, (t, j))
        check_array(p, "site_pos", self.site_pos, (t, s, 3))
        check_array(p, "human_points", self.human_points, (t, 4, 3), allow_nan=True)
        check_array(p, "source_time", self.source_time, (t,))
        if self.hand_closed is not None:
            check_array(p, "hand_closed", self.hand_closed, (t,), allow_nan=True)
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise InputError(p, f"dt must be a positive number of seconds, got {self.dt}")
        if self.mode not in MODES:
            raise InputError(p, f"mode must be one of {MODES}, got {self.mode!r}")

    def save(self, path: str | Path) -> Path:
        arrays: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            "robot": self.robot,
            "joint_names": np.asarray(self.joint_names),
            "dt": float(self.dt),
            "qpos": self.qpos,
            "qvel": np.asarray(self.qvel, np.float64),
            "site_names": np.asarray(self.site_names),
            "site_pos": np.asarray(self.site_pos, np.float64),
            "human_points": np.asarray(self.human_points, np.float64),
            "source_time": np.asarray(self.source_time, np.float64),
            "mode": self.mode,
            "source": self.source,
            "settings": json.dumps(self.settings, default=_jsonable),
            "quality": json.dumps(self.quality, default=_jsonable),
        }
        if self.hand_closed is not None:
            arrays["hand_closed"] = np.asarray(self.hand_closed, np.float64)
        return save_npz(path, arrays)

    @classmethod
    def load(cls, path: str | Path, robot: str | None = None) -> ReferenceMotion:
        """Read and validate; with ``robot``, reject references made for another robot."""
        path = Path(path)
        data = read_npz(path)
        check_format(path, data, FORMAT, (VERSION,))
        got_robot = str(require(path, data, "robot"))
        if robot is not None and got_robot != robot:
            raise InputError(path, f"reference is for robot {got_robot!r}, not {robot!r}")
        try:
            ref = cls(
                robot=got_robot,
                joint_names=tuple(require(path, data, "joint_names").tolist()),
                dt=float(require(path, data, "dt")),
                qpos=require(path, data, "qpos"),
                qvel=require(path, data, "qvel"),
                site_names=tuple(require(path, data, "site_names").tolist()),
                site_pos=require(path, data, "site_pos"),
                human_points=require(path, data, "human_points"),
                source_time=require(path, data, "source_time"),
                mode=str(require(path, data, "mode")),
                source=str(require(path, data, "source")),
                settings=json.loads(str(require(path, data, "settings"))),
                quality=json.loads(str(require(path, data, "quality"))),
                hand_closed=data.get("hand_closed"),
            )
        except InputError as e:  # re-word with the file that was read
            raise InputError(path, e.problem) from None
        return ref

    def summary(self) -> dict[str, Any]:
        return {
            "robot": self.robot,
            "mode": self.mode,
            "frames": self.num_frames,
            "dt_s": self.dt,
            "duration_s": round(self.duration, 3),
            "joints": list(self.joint_names),
            "sites": list(self.site_names),
            "source": self.source,
            "quality": self.quality,
        }


def finite_difference(q: np.ndarray, dt: float) -> np.ndarray:
    """Joint velocities [rad/s] by central differences (one-sided at the ends)."""
    q = np.asarray(q, np.float64)
    if q.shape[0] < 2:
        return np.zeros_like(q)
    return np.gradient(q, dt, axis=0)


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    return str(o)
