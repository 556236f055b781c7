"""Rollout: what the robot did while imitating a reference, row-aligned with the reference.

Produced by the environment's rollout (``moim.envs``), consumed by the metrics
(``moim.eval``). Saved as ``.npz`` (``format = "moim.rollout"``, ``version = 1``) with the
fields below as keys (``reward/<name>`` for reward terms). Row ``t`` holds the robot state
after control step ``t`` and the reference frame it was asked to match at that moment.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from moim.errors import InputError
from moim.io import check_array, check_format, read_npz, require, save_npz

FORMAT = "moim.rollout"
VERSION = 1
FOLLOW_TOLERANCE_RAD = 0.05  # follow_error beyond this: the rollout followed another motion
_ARRAYS = (
    "qpos",
    "qvel",
    "torque",
    "torque_limit",
    "site_pos",
    "link_pos",
    "ref_qpos",
    "ref_qvel",
    "ref_site_pos",
    "ref_link_pos",
)


@dataclass
class Rollout:
    dt: float  # control period [s]
    qpos: np.ndarray  # (T, J) robot joint angles [rad]
    qvel: np.ndarray  # (T, J) robot joint velocities [rad/s]
    torque: np.ndarray  # (T, J) actuator torques [N m]
    torque_limit: np.ndarray  # (J,) [N m]
    site_pos: np.ndarray  # (T, 4, 3) robot shoulder, elbow, wrist, ee [m], base frame
    link_pos: np.ndarray  # (T, L, 3) robot link origins [m], base frame
    ref_qpos: np.ndarray  # (T, J) reference joint angles [rad] for the same rows
    ref_qvel: np.ndarray  # (T, J) [rad/s]
    ref_site_pos: np.ndarray  # (T, 4, 3) [m]
    ref_link_pos: np.ndarray  # (T, L, 3) [m]
    reward_terms: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (T,)
    meta: dict[str, Any] = field(default_factory=dict)  # policy, reference name, config

    def __post_init__(self) -> None:
        p = Path("<Rollout>")
        t, j = np.shape(self.qpos)
        n_links = np.shape(self.link_pos)[1]
        shapes = {
            "qpos": (t, j),
            "qvel": (t, j),
            "torque": (t, j),
            "torque_limit": (j,),
            "site_pos": (t, 4, 3),
            "link_pos": (t, n_links, 3),
            "ref_qpos": (t, j),
            "ref_qvel": (t, j),
            "ref_site_pos": (t, 4, 3),
            "ref_link_pos": (t, n_links, 3),
        }
        for name, shape in shapes.items():
            setattr(
                self, name, check_array(p, name, np.asarray(getattr(self, name), np.float64), shape)
            )

    @property
    def num_steps(self) -> int:
        return int(self.qpos.shape[0])

    def save(self, path: str | Path) -> Path:
        import json

        arrays: dict[str, Any] = {
            "format": FORMAT,
            "version": VERSION,
            "dt": self.dt,
            "meta": json.dumps(self.meta, default=str),
        }
        arrays.update({k: getattr(self, k) for k in _ARRAYS})
        arrays.update({f"reward/{k}": np.asarray(v) for k, v in self.reward_terms.items()})
        return save_npz(path, arrays)

    @classmethod
    def load(cls, path: str | Path) -> Rollout:
        import json

        path = Path(path)
        data = read_npz(path)
        check_format(path, data, FORMAT, (VERSION,))
        kw = {k: require(path, data, k) for k in _ARRAYS}
        terms = {k.split("/", 1)[1]: data[k] for k in data if k.startswith("reward/")}
        try:
            meta = json.loads(str(data.get("meta", "{}")))
        except json.JSONDecodeError as e:
            raise InputError(path, f"'meta' is not valid JSON ({e})") from None
        if np.ndim(kw["qpos"]) != 2 or np.ndim(kw["link_pos"]) != 3:
            raise InputError(
                path,
                f"'qpos' has shape {np.shape(kw['qpos'])}, expected (T, J); 'link_pos' has "
                f"shape {np.shape(kw['link_pos'])}, expected (T, L, 3)",
            )
        try:
            return cls(dt=float(require(path, data, "dt")), reward_terms=terms, meta=meta, **kw)
        except InputError as e:  # shape checks of __post_init__: name this file
            raise InputError(path, e.problem) from None


def reference_times(rollout: Rollout, ref) -> np.ndarray:
    """Time [s] (T,) on ``ref``'s own clock (row ``i`` at ``i * ref.dt``) of each rollout row.

    Row ``t`` shows reference frame ``meta["frames"][0] + t`` at the rollout's dt (the env's
    rollouts record it); otherwise the first row is located in ``ref`` (a
    :class:`moim.motion.reference.ReferenceMotion`) near ``meta["start_frame"]`` (the scored
    frame may be one or two later), by the joint angles.
    """
    t_ref = np.arange(ref.num_frames) * ref.dt
    frames = rollout.meta.get("frames")
    if frames:
        t0 = float(frames[0]) * rollout.dt
    else:
        start = float(rollout.meta.get("start_frame", 0)) * rollout.dt

        def q_at(t: float) -> np.ndarray:
            return np.array([np.interp(t, t_ref, col) for col in ref.qpos.T])

        nj = rollout.ref_qpos.shape[1]
        t0 = min(
            (start + k * rollout.dt for k in range(3)),
            key=lambda t: float(np.abs(q_at(t)[:nj] - rollout.ref_qpos[0]).sum()),
        )
    return t0 + np.arange(rollout.num_steps) * rollout.dt


def follow_error(rollout: Rollout, ref) -> float:
    """Mean |q| difference [rad] between the rollout's ``ref_qpos`` and ``ref``'s joint angles
    at the rows' times (:func:`reference_times`, linear between rows): ~0 for the reference
    the rollout followed (up to a resampling's rounding), large for another motion; inf when
    ``ref`` has fewer joints."""
    nj = rollout.ref_qpos.shape[1]
    if ref.qpos.shape[1] < nj:
        return float("inf")
    t = reference_times(rollout, ref)
    t_ref = np.arange(ref.num_frames) * ref.dt
    q = np.stack([np.interp(t, t_ref, col) for col in ref.qpos[:, :nj].T], axis=1)
    return float(np.abs(q - rollout.ref_qpos).mean())
