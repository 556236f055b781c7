"""MediaPipe Pose 0.10.14 (legacy ``solutions`` API) run over a video, landmarks as arrays.

Output per frame (:class:`PoseTrack`): the 33 BlazePose **world** landmarks in metres in
MediaPipe's own frame (origin at the hip midpoint *of that frame*; x toward image right,
y toward image bottom, z away from the camera), their visibility in [0, 1], and the
normalised image landmarks (x, y in [0, 1] of width/height) used for person tracking and
overlays. Frames without a detection are NaN with visibility 0.

Only the model files bundled in the wheel are used (nothing is downloaded): 0.10.14 ships
``pose_landmark_full.tflite`` (model_complexity=1) only; complexities 0 (lite) and 2 (heavy)
would be fetched from the internet by MediaPipe, so they are refused unless the file is
already installed next to the full model.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from moim.errors import ConfigError

NUM_LANDMARKS = 33
MODEL_FILES = {
    0: "pose_landmark_lite.tflite",
    1: "pose_landmark_full.tflite",
    2: "pose_landmark_heavy.tflite",
}


@dataclass
class PoseTrack:
    """Raw MediaPipe output for T frames (see module docstring for frames and units)."""

    world: np.ndarray  # (T, 33, 3) [m], MediaPipe world frame (y down), NaN = not detected
    visibility: np.ndarray  # (T, 33) in [0, 1]; 0 where not detected
    image: np.ndarray  # (T, 33, 2) normalised image x, y; NaN where not detected
    fps: float
    width: int  # [px] of the image the landmarks are normalised to
    height: int

    @property
    def detected(self) -> np.ndarray:
        """(T,) bool: a pose was found in the frame (and kept by person selection)."""
        return np.asarray(np.isfinite(self.world).all(axis=(1, 2)))

    @property
    def num_frames(self) -> int:
        return int(self.world.shape[0])


def model_dir() -> Path:
    """Folder of the pose landmark models inside the installed mediapipe package."""
    import mediapipe

    return Path(mediapipe.__file__).parent / "modules" / "pose_landmark"


def check_model_complexity(complexity: int) -> None:
    """Refuse a complexity whose model is not installed (MediaPipe would download it)."""
    if complexity not in MODEL_FILES:
        raise ConfigError(f"model_complexity must be 0, 1 or 2, got {complexity!r}")
    if not (model_dir() / MODEL_FILES[complexity]).exists():
        bundled = [c for c, f in MODEL_FILES.items() if (model_dir() / f).exists()]
        raise ConfigError(
            f"model_complexity={complexity} needs {MODEL_FILES[complexity]}, which the installed "
            f"mediapipe wheel does not bundle (MediaPipe would download it at run time, which "
            f"moim never does); bundled complexities: {bundled}"
        )


class PoseEstimator:
    """One MediaPipe Pose graph in video mode (tracking between frames); use as a context."""

    def __init__(
        self,
        model_complexity: int = 1,
        min_detection_confidence: float = 0.5,
        min_tracking_confidence: float = 0.5,
        smooth_landmarks: bool = False,
    ):
        check_model_complexity(model_complexity)
        import mediapipe as mp

        self._pose = mp.solutions.pose.Pose(  # pyright: ignore[reportAttributeAccessIssue]
            static_image_mode=False,
            model_complexity=model_complexity,
            smooth_landmarks=smooth_landmarks,
            enable_segmentation=False,
            min_detection_confidence=min_detection_confidence,
            min_tracking_confidence=min_tracking_confidence,
        )

    def __enter__(self) -> PoseEstimator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._pose.close()

    def process(self, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """Landmarks of one RGB frame: (world (33, 3) [m], visibility (33,), image (33, 2)).

        ``None`` when no person is detected.
        """
        res = self._pose.process(rgb)
        if res.pose_world_landmarks is None or res.pose_landmarks is None:
            return None
        wl = res.pose_world_landmarks.landmark
        il = res.pose_landmarks.landmark
        world = np.array([(p.x, p.y, p.z) for p in wl], dtype=np.float64)
        vis = np.array([p.visibility for p in wl], dtype=np.float64)
        img = np.array([(p.x, p.y) for p in il], dtype=np.float64)
        return world, np.clip(vis, 0.0, 1.0), img


def estimate(
    frames: Iterable[np.ndarray],
    *,
    fps: float,
    size: tuple[int, int],
    estimator: PoseEstimator,
) -> PoseTrack:
    """Run ``estimator`` on every RGB frame of ``frames`` (in order) -> :class:`PoseTrack`."""
    world, vis, img = [], [], []
    for rgb in frames:
        out = estimator.process(rgb)
        if out is None:
            world.append(np.full((NUM_LANDMARKS, 3), np.nan))
            vis.append(np.zeros(NUM_LANDMARKS))
            img.append(np.full((NUM_LANDMARKS, 2), np.nan))
        else:
            world.append(out[0])
            vis.append(out[1])
            img.append(out[2])
    t = len(world)
    return PoseTrack(
        world=np.reshape(np.array(world), (t, NUM_LANDMARKS, 3)),
        visibility=np.reshape(np.array(vis), (t, NUM_LANDMARKS)),
        image=np.reshape(np.array(img), (t, NUM_LANDMARKS, 2)),
        fps=float(fps),
        width=int(size[0]),
        height=int(size[1]),
    )
