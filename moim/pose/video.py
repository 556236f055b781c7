"""Reading a video file: frames (RGB, uint8) and the frame rate from the container.

Every failure a user can cause (missing, empty, corrupt, unsupported codec, a still image,
a resolution too large) is an :class:`moim.errors.InputError` naming the file. Frames
larger than ``max_side`` pixels are downscaled (with a warning) before pose estimation:
MediaPipe resizes to 256 px internally, so nothing is lost but decode/convert time.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from moim.errors import InputError

IMAGE_SUFFIXES = frozenset(
    {".png", ".jpg", ".jpeg", ".bmp", ".gif", ".webp", ".tif", ".tiff", ".ppm", ".pgm"}
)
MAX_FPS = 1000.0  # above this the container's rate is not believable


@dataclass(frozen=True)
class VideoInfo:
    """What the container says about a video, and how frames are scaled for processing."""

    path: Path
    fps: float  # frames per second (container, or the user's override)
    width: int  # [px] as stored
    height: int  # [px] as stored
    frame_count: int  # container's estimate (0 = unknown); the decoded count may differ
    scale: float  # processing scale (<= 1); frames are resized by this factor

    @property
    def size(self) -> tuple[int, int]:
        """Processed frame size (width, height) [px]."""
        return (max(1, round(self.width * self.scale)), max(1, round(self.height * self.scale)))


def _check_file(path: Path) -> None:
    if not path.exists():
        raise InputError(path, "file does not exist")
    if path.is_dir():
        raise InputError(path, "is a folder, expected a video file")
    if path.stat().st_size == 0:
        raise InputError(path, "file is empty")
    if path.suffix.lower() in IMAGE_SUFFIXES:
        raise InputError(
            path,
            f"is a still image ({path.suffix}), not a video; extraction needs a video with at "
            "least 2 frames",
        )


def _open_capture(path: Path):
    import cv2

    cap = cv2.VideoCapture(str(path), cv2.CAP_FFMPEG)  # never the image-sequence backend
    if not cap.isOpened():
        cap.release()
        raise InputError(
            path,
            "cannot be opened as a video (a file with no video frames, a corrupt file, or a "
            "container or codec this OpenCV build cannot decode)",
        )
    return cap


def probe_video(
    path: str | Path,
    *,
    max_side: int = 1280,
    max_pixels: int = 50_000_000,
    fps: float | None = None,
) -> VideoInfo:
    """Open ``path``, decode its first frame and return its :class:`VideoInfo`.

    ``max_side`` [px]: frames whose longer side is larger are downscaled (warning).
    ``max_pixels``: frames with more pixels than this are refused (InputError).
    ``fps``: override the container's frame rate (needed when it stores none).
    """
    import cv2

    path = Path(path)
    _check_file(path)
    cap = _open_capture(path)
    try:
        width = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        height = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        ok, frame = cap.read()
        if not ok or frame is None:
            raise InputError(
                path,
                "the container opened but no frame could be decoded (no frames, an unsupported "
                "codec or a corrupt video stream)",
            )
        height, width = frame.shape[:2]
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        container_fps = float(cap.get(cv2.CAP_PROP_FPS))
    finally:
        cap.release()
    if width * height > max_pixels:
        raise InputError(
            path,
            f"resolution {width}x{height} ({width * height / 1e6:.0f} MP) is above the limit of "
            f"{max_pixels / 1e6:.0f} MP; downscale it first (e.g. ffmpeg -vf scale=1280:-2)",
        )
    if fps is None:
        if not (math.isfinite(container_fps) and 0 < container_fps <= MAX_FPS):
            raise InputError(
                path, f"the container gives no usable frame rate ({container_fps}); pass --fps"
            )
        fps = container_fps
    elif not (math.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise InputError(path, f"fps must be in (0, {MAX_FPS:g}], got {fps}")
    scale = 1.0
    if max(width, height) > max_side:
        scale = max_side / max(width, height)
        warnings.warn(
            f"{path}: frames are {width}x{height}; downscaling by {scale:.3f} to "
            f"{round(width * scale)}x{round(height * scale)} for pose estimation",
            stacklevel=2,
        )
    return VideoInfo(path, float(fps), width, height, max(count, 0), scale)


def iter_frames(info: VideoInfo) -> Iterator[np.ndarray]:
    """Yield every decodable frame as RGB uint8 (H, W, 3) at the processing scale."""
    import cv2

    cap = _open_capture(info.path)
    size = info.size
    try:
        while True:
            ok, frame = cap.read()
            if not ok or frame is None:
                return
            if info.scale != 1.0:
                frame = cv2.resize(frame, size, interpolation=cv2.INTER_AREA)
            yield cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    finally:
        cap.release()


def iter_frames_bgr(info: VideoInfo) -> Iterator[np.ndarray]:
    """Yield every decodable frame as BGR uint8 at the stored size (for overlays)."""
    cap = _open_capture(info.path)
    try:
        while True:
            ok, frame = cap.read()
            if not ok or frame is None:
                return
            yield frame
    finally:
        cap.release()
