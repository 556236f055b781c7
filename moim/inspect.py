"""Print a summary of any moim file (HumanMotion, ReferenceMotion, policy, metrics)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from moim.errors import InputError

help = "print a summary of a moim file (.npz motion/reference, run folder, metrics.json)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", type=Path, help="a HumanMotion or ReferenceMotion .npz, or a run folder")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")


def summarize(path: Path) -> dict:
    """A JSON-able summary of a moim file."""
    from moim.io import read_npz

    if path.is_dir() and (path / "config.json").exists():
        return {"kind": "run folder", **json.loads((path / "config.json").read_text())}
    if path.suffix == ".json" and path.exists():
        return {"kind": "json", **json.loads(path.read_text())}
    data = read_npz(path)
    fmt = str(data["format"]) if "format" in data else None
    if fmt == "moim.human_motion":
        from moim.motion.human import HumanMotion

        return {"kind": "HumanMotion", **HumanMotion.load(path).summary()}
    if fmt == "moim.reference_motion":
        from moim.motion.reference import ReferenceMotion

        return {"kind": "ReferenceMotion", **ReferenceMotion.load(path).summary()}
    keys = ", ".join(f"{k} {data[k].shape}" for k in sorted(data))
    raise InputError(path, f"not a moim file (format {fmt!r}); keys: {keys}")


def run(args: argparse.Namespace) -> int:
    s = summarize(args.file)
    if args.json:
        print(json.dumps(s, indent=2))
    else:
        _print(s)
    return 0


def _print(obj, indent: int = 0) -> None:
    pad = "  " * indent
    for k, v in obj.items():
        if isinstance(v, dict):
            print(f"{pad}{k}:")
            _print(v, indent + 1)
        elif isinstance(v, float):
            print(f"{pad}{k}: {v:.6g}")
        else:
            print(f"{pad}{k}: {v}")
