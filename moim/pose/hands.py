"""Hand state per frame: open (0) or closed (1), with a confidence in [0, 1].

Two methods (config ``hands.method``):

``"pose"`` (default, free): from BlazePose's three hand points of the arm (pinky, index,
    thumb). Openness ``r`` = mean distance of the pinky and index points from the wrist
    divided by the forearm length (elbow-wrist); ``p_closed = logistic((r0 - r) / width)``.
    The state is ``p_closed > 0.5``; the confidence is ``|2 p_closed - 1|`` times the lowest
    visibility of the points used, times ``pose_confidence_scale`` (0.5 by default: the pose
    model's hand points are coarse, they move only a few centimetres between an open hand and
    a fist).
``"mediapipe_hands"``: MediaPipe Hands (model bundled in the 0.10.14 wheel) on every frame;
    the hand whose wrist lies within ``match_radius`` (fraction of the image diagonal) of the
    pose wrist is the arm's hand. Finger extension ``e`` = mean over index..pinky of
    (wrist-to-tip) / (wrist-to-knuckle) in the hand's metric landmarks (about 1.9 for an open
    hand, about 1 for a fist); ``p_closed = logistic((e0 - e) / width)``; confidence
    ``|2 p_closed - 1|`` times the handedness score. Frames with no matching hand are NaN
    with confidence 0. This roughly halves extraction speed.
"""

from __future__ import annotations

import numpy as np

from moim.pose.mapping import MP

# MediaPipe Hands landmark indices: wrist 0; (tip, knuckle=MCP) of index, middle, ring, pinky.
HAND_FINGERS = ((8, 5), (12, 9), (16, 13), (20, 17))


def _logistic(x):
    return 1.0 / (1.0 + np.exp(-x))


def hand_from_pose(
    landmarks: np.ndarray,
    visibility: np.ndarray,
    arm: str,
    *,
    r0: float = 0.30,
    width: float = 0.04,
    confidence_scale: float = 0.5,
) -> tuple[np.ndarray, np.ndarray]:
    """(T, 33, 3) world landmarks [m] + (T, 33) visibility -> (hand_closed, confidence) (T,).

    ``hand_closed`` is 1 (closed), 0 (open) or NaN where the landmarks are missing.
    """
    s = "r_" if arm == "right" else "l_"
    lm = np.asarray(landmarks, np.float64)
    wrist, elbow = lm[:, MP[s + "wrist"]], lm[:, MP[s + "elbow"]]
    fore = np.linalg.norm(wrist - elbow, axis=-1)
    tips = lm[:, [MP[s + "pinky"], MP[s + "index"]]]
    with np.errstate(invalid="ignore", divide="ignore"):
        r = np.linalg.norm(tips - wrist[:, None], axis=-1).mean(axis=1) / fore
    p = _logistic((r0 - r) / width)
    used = [MP[s + k] for k in ("wrist", "elbow", "pinky", "index")]
    vis = np.asarray(visibility, np.float64)[:, used].min(axis=1)
    ok = np.isfinite(r) & (fore > 1e-6)
    closed = np.where(ok, (p > 0.5).astype(np.float64), np.nan)
    conf = np.where(ok, np.abs(2 * p - 1) * vis * confidence_scale, 0.0)
    return closed, np.clip(np.nan_to_num(conf), 0.0, 1.0)


def finger_extension(hand_world: np.ndarray) -> float:
    """(21, 3) MediaPipe Hands world landmarks [m] -> mean wrist-tip / wrist-knuckle ratio."""
    h = np.asarray(hand_world, np.float64)
    ratios = [
        np.linalg.norm(h[t] - h[0]) / max(np.linalg.norm(h[m] - h[0]), 1e-6)
        for t, m in HAND_FINGERS
    ]
    return float(np.mean(ratios))


class HandsEstimator:
    """MediaPipe Hands in video mode, matched to the pose wrist of one arm."""

    def __init__(
        self,
        *,
        match_radius: float = 0.08,
        e0: float = 1.4,
        width: float = 0.12,
        min_detection_confidence: float = 0.5,
    ):
        import mediapipe as mp

        self._hands = mp.solutions.hands.Hands(  # pyright: ignore[reportAttributeAccessIssue]
            static_image_mode=False,
            max_num_hands=2,
            model_complexity=1,
            min_detection_confidence=min_detection_confidence,
        )
        self.match_radius, self.e0, self.width = match_radius, e0, width

    def close(self) -> None:
        self._hands.close()

    def process(self, rgb: np.ndarray, wrist_xy: np.ndarray | None) -> tuple[float, float]:
        """One RGB frame and the arm's pose wrist (normalised image x, y) -> (closed, conf)."""
        if wrist_xy is None or not np.isfinite(wrist_xy).all():
            return float("nan"), 0.0
        res = self._hands.process(rgb)
        if not res.multi_hand_landmarks:
            return float("nan"), 0.0
        h, w = rgb.shape[:2]
        diag = float(np.hypot(w, h))
        best = None
        for img, world, handed in zip(
            res.multi_hand_landmarks,
            res.multi_hand_world_landmarks,
            res.multi_handedness,
            strict=False,
        ):
            d = (
                np.hypot(
                    (img.landmark[0].x - wrist_xy[0]) * w, (img.landmark[0].y - wrist_xy[1]) * h
                )
                / diag
            )
            if d <= self.match_radius and (best is None or d < best[0]):
                best = (d, world, handed.classification[0].score)
        if best is None:
            return float("nan"), 0.0
        pts = np.array([(q.x, q.y, q.z) for q in best[1].landmark])
        p = float(_logistic((self.e0 - finger_extension(pts)) / self.width))
        return float(p > 0.5), float(np.clip(abs(2 * p - 1) * best[2], 0.0, 1.0))
