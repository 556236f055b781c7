"""MP4 video of a rollout: the robot in colour, the reference as a translucent ghost.

Rendered offscreen with ``mujoco.Renderer`` from the robot's ``scene_ghost`` MJCF (robot
joints ``joint1..``, ghost joints ``<ghost_prefix>joint1..``), written with OpenCV (``mp4v``)
at the rollout's real-time rate, rows subsampled so the video has at most ``max_fps``
frames per second. Optionally the source video's frame at each row's ``source_time`` is put
beside it.

Headless rendering needs ``MUJOCO_GL=egl`` (or ``osmesa``) in the environment BEFORE
``mujoco`` is first imported (the command line sets it in ``run``) and, on Debian/Ubuntu,
the packages ``libegl1 libegl-mesa0 libgl1`` (OSMesa: ``libosmesa6``). When no GL context
can be made, :func:`render_rollout` raises :class:`RenderUnavailable` with the reason.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from moim.errors import InputError, MoimError
from moim.io import atomic_write
from moim.motion.rollout import Rollout
from moim.robots import RobotSpec


class RenderUnavailable(MoimError):
    """Offscreen rendering cannot run here (no GL backend); the reason says why."""


@dataclass(frozen=True)
class VideoConfig:
    width: int = 640  # [px]
    height: int = 480  # [px]
    max_fps: float = 30.0  # rows are subsampled to at most this many frames per second
    camera: str = "front"  # a camera of the scene MJCF
    high_quality: bool = False  # shadows + 4x multisampling: ~4x slower on software GL
    max_seconds: float | None = None  # render only the first seconds of the rollout


def frame_plan(num_rows: int, dt: float, max_fps: float, max_seconds: float | None = None):
    """Rows to render and the video's frame rate: ``(rows (N,) int, fps)``.

    Every ``stride``-th row, ``stride = ceil((1 / dt) / max_fps)``, so one second of video
    is one second of motion; ``max_seconds`` [s] keeps only the start.
    """
    stride = max(1, math.ceil((1.0 / dt) / max_fps - 1e-9))
    n = num_rows if max_seconds is None else min(num_rows, int(math.floor(max_seconds / dt)) + 1)
    return np.arange(0, n, stride), 1.0 / (dt * stride)


def _renderer(model, cfg: VideoConfig):
    import mujoco

    try:
        return mujoco.Renderer(model, cfg.height, cfg.width)
    except Exception as e:  # GL backend missing or no display
        gl = os.environ.get("MUJOCO_GL", "(unset)")
        raise RenderUnavailable(
            f"offscreen rendering unavailable (MUJOCO_GL={gl}): {type(e).__name__}: {e}. "
            "Set MUJOCO_GL=egl before mujoco is imported and install libegl1 libegl-mesa0 libgl1"
        ) from None


class _SourceVideo:
    """Random access to the frames of a source video by time [s]."""

    def __init__(self, path: Path):
        import cv2

        self.path = path
        if not path.is_file():
            raise InputError(path, "source video does not exist")
        self.cap = cv2.VideoCapture(str(path))
        if not self.cap.isOpened():
            raise InputError(path, "cannot open the source video")
        self.fps = float(self.cap.get(cv2.CAP_PROP_FPS)) or 30.0
        self.count = int(self.cap.get(cv2.CAP_PROP_FRAME_COUNT))
        self.aspect = (
            self.cap.get(cv2.CAP_PROP_FRAME_WIDTH)
            / max(self.cap.get(cv2.CAP_PROP_FRAME_HEIGHT), 1.0)
        ) or 4 / 3
        self._next = 0
        self._last: np.ndarray | None = None

    def frame_at(self, t: float) -> np.ndarray | None:
        """BGR frame showing time ``t`` [s] (sequential reads; seeks only backwards)."""
        import cv2

        idx = int(np.clip(round(t * self.fps), 0, max(self.count - 1, 0)))
        if idx < self._next - 1:
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, idx)
            self._next = idx
        while self._next <= idx:
            ok, frame = self.cap.read()
            if not ok:
                break
            self._last, self._next = frame, self._next + 1
        return self._last

    def close(self) -> None:
        self.cap.release()


def open_video_writer(path: Path, fps: float, first_frame: np.ndarray):
    """An OpenCV mp4v writer sized for ``first_frame`` (H, W, 3); raises
    :class:`RenderUnavailable` when OpenCV cannot write it."""
    import cv2

    h, w = first_frame.shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise RenderUnavailable(f"OpenCV cannot write mp4v video to {path}")
    return writer


def render_rollout(
    rollout: Rollout,
    path: str | Path,
    spec: RobotSpec,
    cfg: VideoConfig = VideoConfig(),
    source_video: str | Path | None = None,
    source_time: np.ndarray | None = None,
) -> dict[str, Any]:
    """Write the MP4 at ``path`` atomically; return what was rendered and how fast.

    ``source_time`` (T,) [s] gives, per rollout row, the time in ``source_video`` to show
    beside the render (the reference's ``source_time`` for the rows the rollout covers).
    """
    import cv2
    import mujoco

    model = spec.load_model("scene_ghost")
    if not cfg.high_quality:  # the fast look: no shadows, no multisampling
        model.vis.quality.shadowsize = 0
        model.vis.quality.offsamples = 0
    data = mujoco.MjData(model)  # pyright: ignore[reportAttributeAccessIssue]
    nj = rollout.qpos.shape[1]
    robot_adr = [model.jnt_qposadr[model.joint(j).id] for j in spec.joints[:nj]]
    ghost_adr = [model.jnt_qposadr[model.joint(spec.ghost_prefix + j).id] for j in spec.joints[:nj]]
    try:
        model.camera(cfg.camera)
    except KeyError:
        names = [model.camera(i).name for i in range(model.ncam)]
        raise InputError(
            spec.model_path("scene_ghost"), f"no camera {cfg.camera!r}; cameras: {names}"
        ) from None
    src = None
    if source_video is not None:
        if source_time is None or len(source_time) != rollout.num_steps:
            raise ValueError("source_time (one entry per rollout row) is needed with source_video")
        src = _SourceVideo(Path(source_video))
    rows, fps = frame_plan(rollout.num_steps, rollout.dt, cfg.max_fps, cfg.max_seconds)
    renderer = _renderer(model, cfg)
    out_w = cfg.width
    stats: dict[str, Any] = {}

    def _write(tmp: Path) -> None:
        nonlocal out_w
        writer = None
        t0 = time.perf_counter()
        render_s = 0.0
        try:
            for t in rows:
                data.qpos[robot_adr] = rollout.qpos[t]
                data.qpos[ghost_adr] = rollout.ref_qpos[t]
                mujoco.mj_forward(model, data)  # pyright: ignore[reportAttributeAccessIssue]
                t1 = time.perf_counter()
                renderer.update_scene(data, camera=cfg.camera)
                img = renderer.render()
                render_s += time.perf_counter() - t1
                frame = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
                if src is not None and source_time is not None:
                    frame = _beside(frame, src.frame_at(float(source_time[t])), src.aspect)
                _label(frame, f"t = {t * rollout.dt:6.2f} s   robot: colour, reference: ghost")
                if writer is None:
                    out_w = frame.shape[1]
                    writer = open_video_writer(tmp, fps, frame)
                writer.write(frame)
        finally:
            if writer is not None:
                writer.release()
        stats.update(
            render_fps=len(rows) / render_s if render_s > 0 else None,
            total_fps=len(rows) / (time.perf_counter() - t0),
        )

    try:
        atomic_write(path, _write)
    finally:
        renderer.close()
        if src is not None:
            src.close()
    return {
        "path": str(path),
        "frames": int(len(rows)),
        "fps": fps,
        "width": out_w,
        "height": cfg.height,
        "source_video": None if src is None else str(src.path),
        **stats,
    }


def _beside(frame: np.ndarray, other: np.ndarray | None, aspect: float) -> np.ndarray:
    """``other`` resized to ``frame``'s height at ``aspect`` (w / h), put on its left."""
    import cv2

    h = frame.shape[0]
    w = max(2, 2 * round(h * aspect / 2))
    if other is None:
        return np.hstack([np.zeros((h, w, 3), np.uint8), frame])
    return np.hstack([cv2.resize(other, (w, h)), frame])


def _label(frame: np.ndarray, text: str) -> None:
    import cv2

    cv2.putText(
        frame,
        text,
        (10, frame.shape[0] - 12),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.5,
        (255, 255, 255),
        1,
        cv2.LINE_AA,
    )
