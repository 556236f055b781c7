"""Every path the code touches, in one place."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
ASSETS_DIR = REPO_ROOT / "assets"
DATA_DIR = REPO_ROOT / "data"
SAMPLES_DIR = DATA_DIR / "samples"
POLICIES_DIR = DATA_DIR / "policies"
DEFAULT_POLICY = "iiwa14_improved_general"  # what `python -m moim.eval` evaluates without --run
RUNS_DIR = REPO_ROOT / "runs"

# The bundled sample: the study's own 3D keypoints of its training video (Human3.6M-17).
SAMPLE_H36M = SAMPLES_DIR / "seed" / "sample_video_h36m17_3d.npz"
