"""Print a summary of any moim file (HumanMotion, ReferenceMotion, Rollout, run folder,
policy.json, metrics.json / metrics.jsonl and other JSON files)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from moim.errors import InputError

help = "print a summary of a moim file (.npz motion/reference/rollout, run folder, .json)"

# ``format`` of the JSON files moim writes -> the kind inspect reports
JSON_KINDS = {"moim.eval_report": "eval report", "moim.policy": "policy"}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "file",
        type=Path,
        help="a HumanMotion, ReferenceMotion or Rollout .npz, a run folder, or a .json/.jsonl",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of text")


def summarize(path: Path) -> dict:
    """A JSON-able summary of a moim file."""
    from moim.io import read_npz

    if path.is_dir() and (path / "config.json").exists():
        return {"kind": "run folder", **_read_json_object(path / "config.json")}
    if path.suffix == ".json" and path.is_file():
        obj = _read_json_object(path)
        return {"kind": JSON_KINDS.get(str(obj.get("format")), "json"), **obj}
    if path.suffix == ".jsonl" and path.is_file():
        return _jsonl_summary(path)
    data = read_npz(path)
    fmt = str(data["format"]) if "format" in data else None
    if fmt == "moim.human_motion":
        from moim.motion.human import HumanMotion

        return {"kind": "HumanMotion", **HumanMotion.load(path).summary()}
    if fmt == "moim.reference_motion":
        from moim.motion.reference import ReferenceMotion

        return {"kind": "ReferenceMotion", **ReferenceMotion.load(path).summary()}
    if fmt == "moim.rollout":
        from moim.motion.rollout import Rollout

        return {"kind": "Rollout", **_rollout_summary(Rollout.load(path))}
    keys = ", ".join(f"{k} {data[k].shape}" for k in sorted(data))
    raise InputError(path, f"not a moim file (format {fmt!r}); keys: {keys}")


def _read_json(path: Path) -> Any:
    try:
        text = path.read_text()
    except UnicodeDecodeError:
        raise InputError(path, "not a JSON file (not UTF-8 text)") from None
    except OSError as e:
        raise InputError(path, f"cannot read: {e.strerror or e}") from None
    if not text.strip():
        raise InputError(path, "file is empty (expected JSON)")
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(path, f"not valid JSON: {e}") from None


def _read_json_object(path: Path) -> dict:
    obj = _read_json(path)
    if not isinstance(obj, dict):
        raise InputError(
            path, f"expected a JSON object (a moim config/metrics file), got a {type(obj).__name__}"
        )
    return obj


def _jsonl_summary(path: Path) -> dict:
    """``metrics.jsonl`` (one JSON object per evaluation of a training run)."""
    rows = []
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(path, f"cannot read as JSON lines: {e}") from None
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as e:
            raise InputError(path, f"line {i} is not valid JSON: {e}") from None
        if not isinstance(row, dict):
            raise InputError(path, f"line {i} is a {type(row).__name__}, expected a JSON object")
        rows.append(row)
    if not rows:
        raise InputError(path, "file is empty (expected JSON lines)")
    return {"kind": "json lines", "entries": len(rows), "last": rows[-1]}


def _rollout_summary(r) -> dict:
    """Duration, tracking errors and torque use of a :class:`moim.motion.rollout.Rollout`."""
    import numpy as np

    from moim.eval.metrics import ee_error_series, joint_errors, mpjpe_series
    from moim.robots.registry import SITE_ROLES

    def stats(x: np.ndarray) -> dict:
        return {"mean": float(np.mean(x)), "max": float(np.max(x))}

    ee = SITE_ROLES.index("ee")

    meta = r.meta if isinstance(r.meta, dict) else {}
    limit = np.where(r.torque_limit > 0, r.torque_limit, np.inf)
    return {
        "controller": meta.get("controller"),
        "reference": meta.get("reference"),
        "steps": r.num_steps,
        "dt_s": float(r.dt),
        "duration_s": round(r.num_steps * float(r.dt), 3),
        "joints": int(r.qpos.shape[1]),
        "ee_error_m": stats(ee_error_series(r.site_pos[:, ee], r.ref_site_pos[:, ee])),
        "mpjpe_m": stats(mpjpe_series(r.link_pos, r.ref_link_pos)),
        "joint_error_rad": stats(np.abs(joint_errors(r.qpos, r.ref_qpos)).mean(axis=1)),
        "torque_peak_fraction_of_limit": float(np.max(np.abs(r.torque) / limit)),
        "reward_terms_mean": {k: float(np.mean(v)) for k, v in sorted(r.reward_terms.items())},
        "meta": meta,
    }


def run(args: argparse.Namespace) -> int:
    s = summarize(args.file)
    try:
        if args.json:
            print(json.dumps(s, indent=2))
        else:
            _print(s)
        sys.stdout.flush()
    except BrokenPipeError:
        # the reader went away (``moim inspect ... | head``): stop quietly, as Unix tools do;
        # stdout -> devnull so that the interpreter's final flush does not complain
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return 128 + 13  # killed by SIGPIPE, as the shell reports it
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
