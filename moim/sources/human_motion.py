"""Loader for moim's own HumanMotion files."""

from __future__ import annotations

from pathlib import Path

from moim.errors import InputError
from moim.motion.human import HumanMotion


def load_human_motion(path: Path, arm: str) -> HumanMotion:
    motion = HumanMotion.load(path)
    if motion.arm != arm:
        raise InputError(path, f"holds the {motion.arm} arm; asked for the {arm} arm")
    return motion
