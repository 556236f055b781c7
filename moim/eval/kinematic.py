"""A :class:`Rollout` from a joint trajectory by forward kinematics only (no dynamics).

For joint trajectories that were not produced by the moim environment, e.g. logs of
another simulator, or a reference shifted in time to test the metrics. Torques are not
known there: pass them, or they are zeros (never saturated).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from moim.motion.reference import ReferenceMotion, finite_difference
from moim.motion.rollout import Rollout
from moim.robots import get_robot
from moim.robots.kinematics import Kinematics


def kinematic_rollout(
    ref: ReferenceMotion,
    qpos: np.ndarray,
    *,
    start_frame: int = 0,
    torque: np.ndarray | None = None,
    meta: dict[str, Any] | None = None,
    kinematics: Kinematics | None = None,
) -> Rollout:
    """Row ``t`` of ``qpos`` (T, J) [rad] is compared with reference row ``start_frame + t``.

    Site and link positions [m, base frame] of both come from the robot's MJCF by FK.
    """
    kin = kinematics or Kinematics(get_robot(ref.robot))
    qpos = np.asarray(qpos, np.float64)
    t = qpos.shape[0]
    ref_q = ref.qpos[start_frame : start_frame + t]
    if ref_q.shape != qpos.shape:
        raise ValueError(
            f"qpos {qpos.shape} does not fit reference rows {start_frame}.. of {ref.qpos.shape}"
        )
    ref_qv = np.asarray(ref.qvel)[start_frame : start_frame + t]
    spec = kin.spec
    return Rollout(
        dt=ref.dt,
        qpos=qpos,
        qvel=finite_difference(qpos, ref.dt),
        torque=np.zeros_like(qpos) if torque is None else torque,
        torque_limit=spec.torque_limits[: qpos.shape[1]],
        site_pos=kin.sites(qpos),
        link_pos=kin.links(qpos),
        ref_qpos=ref_q,
        ref_qvel=ref_qv,
        ref_site_pos=kin.sites(ref_q),
        ref_link_pos=kin.links(ref_q),
        meta={
            "controller": "kinematic",
            "reference": ref.source,
            "start_frame": start_frame,
            "joint_names": list(ref.joint_names),
            **(meta or {}),
        },
    )
