"""Video -> 3D human arm motion (MediaPipe Pose 0.10.14): the ``moim extract`` stage.

Modules mirror the steps: ``video`` (frames, fps, bad files), ``mediapipe_pose`` (landmarks),
``person`` (one person kept), ``filtering`` (gaps, zero-phase low-pass, jitter/amplitude),
``mapping`` (MediaPipe frame -> z-up world, H36M-17, arm chain), ``hands`` (open/closed),
``overlay`` (landmarks drawn on the video), ``extract`` (composes them), ``cli``.
Nothing here imports MediaPipe or cv2 at import time.
"""
