"""``--overlay OUT.mp4``: the input video with the detected landmarks drawn (cv2 only).

Grey: the body skeleton; orange: the tracked arm (shoulder-elbow-wrist); a red frame border
marks frames without a kept detection. The text shows the frame index and the hand state.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from moim.errors import InputError
from moim.io import atomic_write
from moim.pose.mapping import MP
from moim.pose.video import VideoInfo, iter_frames_bgr

_BODY = [
    ("l_shoulder", "r_shoulder"),
    ("l_shoulder", "l_hip"),
    ("r_shoulder", "r_hip"),
    ("l_hip", "r_hip"),
    ("l_hip", "l_knee"),
    ("l_knee", "l_ankle"),
    ("r_hip", "r_knee"),
    ("r_knee", "r_ankle"),
    ("l_shoulder", "l_elbow"),
    ("l_elbow", "l_wrist"),
    ("r_shoulder", "r_elbow"),
    ("r_elbow", "r_wrist"),
    ("l_wrist", "l_index"),
    ("r_wrist", "r_index"),
    ("l_wrist", "l_pinky"),
    ("r_wrist", "r_pinky"),
]
GREY, ORANGE, RED, WHITE = (200, 200, 200), (0, 140, 255), (0, 0, 255), (255, 255, 255)


def draw_frame(frame: np.ndarray, image_xy: np.ndarray, arm: str, label: str = "") -> np.ndarray:
    """Draw (33, 2) normalised landmarks on a BGR frame (in place); NaN = none."""
    import cv2

    h, w = frame.shape[:2]
    thick = max(1, round(max(h, w) / 300))
    if not np.isfinite(image_xy).all():
        cv2.rectangle(frame, (0, 0), (w - 1, h - 1), RED, 2 * thick)
    else:
        px = np.round(image_xy * [w, h]).astype(int)
        s = "r_" if arm == "right" else "l_"
        for a, b in _BODY:
            cv2.line(frame, tuple(px[MP[a]]), tuple(px[MP[b]]), GREY, thick, cv2.LINE_AA)
        for a, b in ((s + "shoulder", s + "elbow"), (s + "elbow", s + "wrist")):
            cv2.line(frame, tuple(px[MP[a]]), tuple(px[MP[b]]), ORANGE, 2 * thick, cv2.LINE_AA)
        for p in px:
            cv2.circle(frame, tuple(p), 2 * thick, WHITE, -1, cv2.LINE_AA)
    if label:
        cv2.putText(
            frame,
            label,
            (8, 12 + 12 * thick),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.4 * thick,
            WHITE,
            thick,
            cv2.LINE_AA,
        )
    return frame


def write_overlay(
    out: str | Path,
    info: VideoInfo,
    image_xy: np.ndarray,
    arm: str,
    hand_closed: np.ndarray | None = None,
) -> Path:
    """Write ``out`` (.mp4, mp4v codec) atomically: every frame of the video with landmarks."""
    import cv2

    out = Path(out)
    if out.suffix.lower() not in (".mp4", ".avi"):
        raise InputError(out, "overlay must be an .mp4 or .avi file")

    def _write(tmp: Path) -> None:
        fourcc = cv2.VideoWriter.fourcc(*("mp4v" if out.suffix.lower() == ".mp4" else "MJPG"))
        writer = cv2.VideoWriter(str(tmp), fourcc, info.fps, (info.width, info.height))
        if not writer.isOpened():
            raise InputError(out, "cannot open a video writer for this file")
        try:
            for i, frame in enumerate(iter_frames_bgr(info)):
                if i >= len(image_xy):
                    break
                label = f"frame {i}"
                if hand_closed is not None and np.isfinite(hand_closed[i]):
                    label += "  hand " + ("closed" if hand_closed[i] > 0.5 else "open")
                writer.write(draw_frame(frame, image_xy[i], arm, label))
        finally:
            writer.release()

    return atomic_write(out, _write)
