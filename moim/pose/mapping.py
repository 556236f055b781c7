"""MediaPipe's 33 BlazePose landmarks -> moim's z-up world, the arm chain and Human3.6M-17.

Frames
------
MediaPipe world landmarks (``pose_world_landmarks``) are in metres with the origin at the
midpoint of the hips, axes along the camera's: x toward image right, y toward image
**bottom**, z away from the camera (the depth convention of the image landmarks: smaller z
is closer to the camera). moim's world is z up; we use the proper rotation
(det = +1) ``R_MP_TO_WORLD``:

    x_world = -z_mp   (toward the camera: the person's forward when facing it)
    y_world =  x_mp   (image right: the person's left when facing the camera)
    z_world = -y_mp   (up)

so a person facing the camera faces +x with their left along +y (x forward, y left, z up, as
the robot's base frame). The origin stays at the hip midpoint of each frame: MediaPipe
world landmarks carry no global translation (walking across the room is not recorded).

Human3.6M-17 from BlazePose (``H36M_FROM_MP``): hips, knees, ankles, shoulders, elbows and
wrists are the same anatomical points; pelvis = hip midpoint; thorax = shoulder midpoint
(H36M's thorax sits between the shoulders, and the retargeting's base is the thorax);
spine = midpoint of pelvis and thorax; neck/nose = nose (landmark 0); head = midpoint of
the ears (BlazePose has no top-of-head point).
"""

from __future__ import annotations

import numpy as np

from moim.sources.h36m import ARM_INDICES, OTHER_SHOULDER

# BlazePose landmark indices (MediaPipe PoseLandmark enum).
MP = {
    "nose": 0,
    "l_ear": 7,
    "r_ear": 8,
    "l_shoulder": 11,
    "r_shoulder": 12,
    "l_elbow": 13,
    "r_elbow": 14,
    "l_wrist": 15,
    "r_wrist": 16,
    "l_pinky": 17,
    "r_pinky": 18,
    "l_index": 19,
    "r_index": 20,
    "l_thumb": 21,
    "r_thumb": 22,
    "l_hip": 23,
    "r_hip": 24,
    "l_knee": 25,
    "r_knee": 26,
    "l_ankle": 27,
    "r_ankle": 28,
}

R_MP_TO_WORLD = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

# H36M-17 joint j = mean of the listed BlazePose landmarks, or derived (spine).
H36M_FROM_MP: tuple[tuple[int, ...], ...] = (
    (MP["l_hip"], MP["r_hip"]),  # 0 pelvis
    (MP["r_hip"],),
    (MP["r_knee"],),
    (MP["r_ankle"],),  # 1-3 right leg
    (MP["l_hip"],),
    (MP["l_knee"],),
    (MP["l_ankle"],),  # 4-6 left leg
    (),  # 7 spine: midpoint of pelvis and thorax (below)
    (MP["l_shoulder"], MP["r_shoulder"]),  # 8 thorax
    (MP["nose"],),  # 9 neck/nose
    (MP["l_ear"], MP["r_ear"]),  # 10 head
    (MP["l_shoulder"],),
    (MP["l_elbow"],),
    (MP["l_wrist"],),  # 11-13 left arm
    (MP["r_shoulder"],),
    (MP["r_elbow"],),
    (MP["r_wrist"],),  # 14-16 right arm
)


def mp_to_world(points: np.ndarray) -> np.ndarray:
    """Rotate MediaPipe world coordinates (..., 3) [m] (y down) into moim's z-up world."""
    return np.asarray(points, dtype=np.float64) @ R_MP_TO_WORLD.T


def to_h36m17(landmarks: np.ndarray, visibility: np.ndarray | None = None):
    """(T, 33, 3) landmarks -> ((T, 17, 3) H36M joints in the same frame, (T, 17) confidence).

    A derived joint's confidence is the minimum of its sources' visibilities.
    """
    lm = np.asarray(landmarks, dtype=np.float64)
    t = lm.shape[0]
    vis = np.ones(lm.shape[:2]) if visibility is None else np.asarray(visibility, np.float64)
    joints = np.empty((t, 17, 3))
    conf = np.empty((t, 17))
    for j, src in enumerate(H36M_FROM_MP):
        if src:
            joints[:, j] = lm[:, list(src)].mean(axis=1)
            conf[:, j] = vis[:, list(src)].min(axis=1)
    joints[:, 7] = 0.5 * (joints[:, 0] + joints[:, 8])
    conf[:, 7] = np.minimum(conf[:, 0], conf[:, 8])
    return joints, conf


def arm_chain(h36m: np.ndarray, arm: str) -> np.ndarray:
    """(T, 17, 3) H36M joints -> (T, 4, 3) [thorax, shoulder, elbow, wrist] of ``arm``."""
    return np.asarray(h36m)[:, list(ARM_INDICES[arm])]


def other_shoulder(h36m: np.ndarray, arm: str) -> np.ndarray:
    """(T, 17, 3) H36M joints -> (T, 3) the shoulder of the other arm."""
    return np.asarray(h36m)[:, OTHER_SHOULDER[arm]]
