"""Import the study's own reference trajectory (``qpos`` (T, 6), one row per 20 x 1/240 s).

This is the reference the study's shipped policy was evaluated on
(``data/samples/seed/sample_video_reference_qpos6.npz``), turned into a
:class:`moim.motion.ReferenceMotion` (mode ``imported``) so that moim policies can be
measured on exactly the same motion. Joint 7 (not driven by the study) is 0.

The study's IK did not enforce the iiwa's joint limits: 1180 of its 4298 rows exceed
+-2.09 rad on joints 2 or 4. ``clip_to_limits=True`` (the default) clips them to the
limits and records how many rows were clipped; ``False`` keeps them and the file then
fails the limit check of its quality report.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from moim.errors import InputError
from moim.io import read_npz
from moim.motion.reference import ReferenceMotion
from moim.robots import get_robot
from moim.robots.kinematics import Kinematics

STUDY_CONTROL_DT = 20.0 / 240.0  # [s] 20 PyBullet steps of 1/240 s per action


def load_study_reference(
    path: str | Path, *, clip_to_limits: bool = True, robot: str = "iiwa14"
) -> ReferenceMotion:
    path = Path(path)
    data = read_npz(path)
    if "qpos" not in data:
        raise InputError(path, f"no key 'qpos' (has: {', '.join(sorted(data)) or 'none'})")
    q6 = np.asarray(data["qpos"], np.float64)
    if q6.ndim != 2 or q6.shape[1] != 6 or q6.shape[0] < 2:
        raise InputError(path, f"'qpos' has shape {q6.shape}, expected (T, 6) with T >= 2")
    if not np.isfinite(q6).all():
        raise InputError(path, "'qpos' has NaN/infinite values")
    spec = get_robot(robot)
    dt = float(data["control_dt"]) if "control_dt" in data else STUDY_CONTROL_DT
    q = np.zeros((q6.shape[0], spec.num_joints))
    q[:, :6] = q6
    lo, hi = spec.joint_limits[:, 0], spec.joint_limits[:, 1]
    outside = ((q < lo) | (q > hi)).any(axis=1)
    max_violation = float(np.maximum(q - hi, lo - q).clip(min=0).max())
    if clip_to_limits:
        q = np.clip(q, lo, hi)
    sites = Kinematics(spec).sites(q)
    return ReferenceMotion(
        robot=spec.name,
        joint_names=spec.joints,
        dt=dt,
        qpos=q,
        site_names=tuple(spec.sites[r] for r in ("shoulder", "elbow", "wrist", "ee")),
        site_pos=sites,
        human_points=np.full((q.shape[0], 4, 3), np.nan),
        mode="imported",
        source=str(path),
        settings={"importer": "study_qpos6", "clip_to_limits": clip_to_limits},
        quality={
            "rows_outside_limits_in_source": int(outside.sum()),
            "max_limit_violation_in_source_rad": max_violation,
            "clipped": bool(clip_to_limits),
            "max_limit_violation_rad": 0.0 if clip_to_limits else max_violation,
        },
    )


def load_any_reference(path: str | Path, robot: str | None = None) -> ReferenceMotion:
    """A :class:`ReferenceMotion` from a moim reference file or the study's qpos (T, 6)
    file; anything else is an :class:`InputError` naming the file."""
    from moim.motion.reference import FORMAT

    data = read_npz(path)
    if "format" in data:
        if str(data["format"]) != FORMAT:
            raise InputError(path, f"is a {str(data['format'])!r} file, expected a {FORMAT!r}")
        return ReferenceMotion.load(path, robot=robot)
    if "qpos" in data:
        return load_study_reference(path, robot=robot or "iiwa14")
    raise InputError(path, f"not a reference motion (keys: {', '.join(sorted(data)) or 'none'})")
