"""Improved mode's mapping: the human arm, seen from the human's own torso, onto the robot.

The iiwa is built like a human arm: axes 1-3 meet at the shoulder site (0.36 m above the
base), axis 4 is the elbow, axes 5-7 meet at the wrist. As in the study, thorax <-> robot
base, shoulder <-> joint 2 centre, elbow <-> joint 4 centre, wrist <-> joint 6 centre.

Per frame, a right-handed body frame is built from the human points (world, z up) and
becomes the robot base frame:

* robot +z = unit(shoulder - thorax) (the thorax -> shoulder, i.e. lateral, direction);
* robot +x = the human's forward direction, orthogonalised against +z. Forward is
  ``up x lateral`` for a right arm and ``lateral x up`` for a left arm, with ``up`` = world
  +z and ``lateral`` = shoulder - other shoulder when the other shoulder is known (a steadier
  estimate), else shoulder - thorax;
* robot +y = z x x (human up for a right arm, human down for a left arm).

So a hanging human arm is horizontal for the robot (joint 2 at ~90 deg, inside +-120 deg), an
arm raised sideways is the robot's straight-up pose, and torso turns are removed (the robot
base moves with the thorax). The frame is a proper rotation: a left arm is not mirrored.

Then the chain is rescaled to the robot: shoulder target (0, 0, base_to_shoulder), elbow =
shoulder + upper_arm * unit(upper arm), wrist = elbow + forearm * unit(forearm).

The robot's mounting (setting ``mounting.rotation_deg``, :func:`mounting_matrix`) turns the
robot base in that body frame: the default [0, 0, 0] is the frame above; another mounting
moves the iiwa's shoulder singularity (upper arm along joint 1's axis) and the edges of its
joint ranges to other arm directions.
"""

from __future__ import annotations

import numpy as np

_UP = np.array([0.0, 0.0, 1.0])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def body_rotations(points: np.ndarray, other_shoulder: np.ndarray | None, arm: str) -> np.ndarray:
    """(T, 4, 3) chain [m] (world, z up) -> (T, 3, 3) rotations world -> robot base frame.

    Rows of each matrix are the robot's x, y, z axes written in the world frame.
    """
    thorax, shoulder = points[:, 0], points[:, 1]
    z = _unit(shoulder - thorax)
    lateral = shoulder - thorax
    if other_shoulder is not None:
        ok = np.asarray(np.isfinite(other_shoulder).all(axis=1), bool)
        lateral = np.where(ok[:, None], shoulder - np.nan_to_num(other_shoulder), lateral)
    up = np.broadcast_to(_UP, lateral.shape)
    forward = np.cross(up, lateral) if arm == "right" else np.cross(lateral, up)
    x = forward - np.sum(forward * z, axis=1, keepdims=True) * z
    norm = np.linalg.norm(x, axis=1)
    degenerate = norm < 1e-9  # lateral along world up (lying down): keep the last good frame
    x = x / np.where(degenerate, 1.0, norm)[:, None]
    for t in np.nonzero(degenerate)[0]:
        prev = x[t - 1] if t > 0 else np.array([1.0, 0.0, 0.0])
        x[t] = _unit(prev - np.dot(prev, z[t]) * z[t])
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def mounting_matrix(rotation_deg) -> np.ndarray:
    """(3, 3) orientation of the robot base in the body frame: intrinsic x-y-z Euler angles
    ``rotation_deg`` (3,) [deg]; columns are the robot's axes in body coordinates."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler(
        "XYZ", np.asarray(rotation_deg, np.float64), degrees=True
    ).as_matrix()


def to_robot_frame(
    points: np.ndarray,
    other_shoulder: np.ndarray | None,
    arm: str,
    lengths: tuple[float, float, float],
    mounting: np.ndarray | None = None,
) -> np.ndarray:
    """(T, 4, 3) human chain [m] (world) -> (T, 4, 3) rescaled chain in the robot base frame.

    ``lengths`` = (base_to_shoulder, upper_arm, forearm) [m]; ``mounting`` (3, 3) the robot
    base's orientation in the body frame (:func:`mounting_matrix`; None: the identity).
    Returns [base (origin), shoulder target, elbow target, wrist target].
    """
    rot = body_rotations(points, other_shoulder, arm)
    if mounting is not None:
        rot = np.einsum("ji,tjk->tik", mounting, rot)  # body -> robot base: mounting^T
    local = np.einsum("tij,tkj->tki", rot, points - points[:, :1])
    out = np.zeros_like(local)
    out[:, 1] = np.array([0.0, 0.0, lengths[0]])
    out[:, 2] = out[:, 1] + lengths[1] * _unit(local[:, 2] - local[:, 1])
    out[:, 3] = out[:, 2] + lengths[2] * _unit(local[:, 3] - local[:, 2])
    return out
