"""The source video beside the replay: small JPEG frames at the times the keyframes show.

The page must play from a plain file in any browser, so the video is not linked as a media
file (OpenCV's ``mp4v`` and many camera codecs do not play in browsers, and seeking a
``<video>`` to every keyframe's source time is slow): the frames the keyframes need are
decoded here, scaled to :data:`HEIGHT` pixels and stored as JPEGs, at most
:data:`MAX_FRAMES` of them (a longer video is shown at a lower frame rate), so the frame
beside the robot is always the one of the person's pose it shows.
"""

from __future__ import annotations

import base64
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from moim.errors import InputError
from moim.viewer.scene import SourceFrames

HEIGHT = 240  # [px] of the stored frames
MAX_FRAMES = 450  # JPEGs per clip, at most (~8 kB each at HEIGHT)
JPEG_QUALITY = 75


def source_frames(path: str | Path, times: Mapping[str, np.ndarray]) -> SourceFrames:
    """Frames of the video at ``path`` for the keyframes of each track; ``times``: track
    name -> source time [s] (N,) of its keyframes (the reference's ``source_time``)."""
    import cv2

    path = Path(path)
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise InputError(path, "cannot open the source video")
    try:
        fps = float(cap.get(cv2.CAP_PROP_FPS)) or 30.0
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) or 1
        wanted = {k: np.clip(np.rint(np.asarray(t) * fps), 0, count - 1) for k, t in times.items()}
        step = 1
        while True:  # the finest frame spacing that keeps at most MAX_FRAMES frames
            snapped = {k: (w // step) * step for k, w in wanted.items()}
            needed = np.unique(np.concatenate(list(snapped.values()))).astype(int)
            if len(needed) <= MAX_FRAMES:
                break
            step += 1
        jpegs: list[str] = []
        got: list[int] = []
        size = (0, 0)
        i, last = 0, None
        for target in needed:
            while i <= target:
                ok, frame = cap.read()
                if not ok:
                    break
                last, i = frame, i + 1
            if last is None:
                break
            h, w = last.shape[:2]
            size = (max(2, round(w * HEIGHT / h)), HEIGHT)
            small = cv2.resize(last, size, interpolation=cv2.INTER_AREA)
            ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
            jpegs.append(base64.b64encode(buf.tobytes()).decode("ascii"))
            got.append(int(target))
    finally:
        cap.release()
    if not jpegs:
        raise InputError(path, "no frame of the source video could be decoded")
    got_arr = np.asarray(got)
    index = {
        k: np.clip(np.searchsorted(got_arr, s, side="right") - 1, 0, len(got) - 1).astype(np.uint16)
        for k, s in snapped.items()
    }
    return SourceFrames(
        path=path,
        jpegs=jpegs,
        width=size[0],
        height=size[1],
        frame_times=got_arr / fps,
        index=index,
    )
