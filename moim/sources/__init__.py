"""Loaders: human motion from files of many kinds -> :class:`moim.motion.HumanMotion`.

``load_motion(path, format=None, arm="right")`` picks the loader from ``format`` or, when
``None``, from the file (see :func:`detect_format`). Each loader takes
``(path: Path, arm: str) -> HumanMotion`` and raises :class:`moim.errors.InputError` for bad
files. The registry is a plain dict of ``format name -> "module:function"``.
"""

from __future__ import annotations

import importlib
from pathlib import Path

from moim.errors import InputError, UnknownNameError
from moim.motion.human import ARMS, HumanMotion

LOADERS: dict[str, str] = {
    "human_motion": "moim.sources.human_motion:load_human_motion",
    "h36m": "moim.sources.h36m:load_h36m",
    "deepmimic": "moim.sources.deepmimic:load_deepmimic",
    "bvh": "moim.sources.bvh:load_bvh",
    "c3d": "moim.sources.c3d:load_c3d",
    "mediapipe": "moim.sources.mediapipe_landmarks:load_mediapipe_landmarks",
}


def detect_format(path: str | Path) -> str:
    """Guess the loader for ``path`` from its extension and, for ``.npz``/``.txt``, its keys."""
    path = Path(path)
    if not path.exists():
        raise InputError(path, "file does not exist")
    suffix = path.suffix.lower()
    if suffix == ".bvh":
        return "bvh"
    if suffix == ".c3d":
        return "c3d"
    if suffix in (".txt", ".json"):
        return "deepmimic"
    if suffix == ".npz":
        from moim.io import read_npz

        data = read_npz(path)
        fmt = str(data["format"]) if "format" in data else ""
        if fmt == "moim.human_motion":
            return "human_motion"
        if "reconstruction" in data:
            return "h36m"
        if "world_landmarks" in data:
            return "mediapipe"
        raise InputError(
            path,
            f"cannot tell the format of this .npz (keys: {', '.join(sorted(data)) or 'none'}); "
            f"pass --format, one of: {', '.join(LOADERS)}",
        )
    raise InputError(
        path, f"unknown file type {suffix!r}; pass --format, one of: {', '.join(LOADERS)}"
    )


def load_motion(path: str | Path, format: str | None = None, arm: str = "right") -> HumanMotion:
    """Load human arm motion from any supported file."""
    path = Path(path)
    if arm not in ARMS:
        raise UnknownNameError("arm", arm, list(ARMS))
    fmt = format or detect_format(path)
    if fmt not in LOADERS:
        raise UnknownNameError("motion format", fmt, list(LOADERS))
    if not path.exists():
        raise InputError(path, "file does not exist")
    module, func = LOADERS[fmt].split(":")
    loader = getattr(importlib.import_module(module), func)
    return loader(path, arm)
