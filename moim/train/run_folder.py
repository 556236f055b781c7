"""The run folder: what it records, and the checks of a new or resumed run.

A run folder holds ``config.json`` (the full config), ``references.json`` (per reference:
the file as given, its SHA-256 and the motion it was made from), ``metrics.jsonl``, ``tb/``,
``checkpoints/``, ``wall_times.json`` (training wall time to each checkpoint, summed over
resumed calls), ``policy.msgpack`` + ``policy.json`` and ``final.json``.

A ``--resume`` continues the run's own config and references (their SHA-256 is checked). It
may lengthen the run (``ppo.num_timesteps``, never below its last checkpoint) and change this
call's budget and reporting (:data:`RESUME_KEYS`); it then ends exactly as an uninterrupted
run of the new length, training a shorter last segment again where the new plan needs it.
Everything is checked before anything is written, and a folder another process trains in is
refused (a lock on the folder).
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import shutil
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from ml_collections import ConfigDict

from moim.config import flat_items
from moim.errors import ConfigError, InputError, UnknownNameError
from moim.io import write_json
from moim.motion.reference import ReferenceMotion
from moim.train.config import steps_per_update
from moim.train.segments import completed_checkpoints, segment_plan

WALL_TIMES = "wall_times.json"  # {env steps of a checkpoint: training wall time to it [s]}


def read_wall_times(run_dir: Path) -> dict[int, float]:
    """Training wall time [s] to each checkpoint, summed over the calls that made it (runs
    from before this file: empty, and a resume counts from 0)."""
    path = run_dir / WALL_TIMES
    try:
        return {int(k): float(v) for k, v in json.loads(path.read_text()).items()}
    except (OSError, ValueError, TypeError, AttributeError):
        return {}


def write_wall_times(run_dir: Path, walls: dict[int, float]) -> None:
    write_json(run_dir / WALL_TIMES, {str(k): round(v, 3) for k, v in sorted(walls.items())})


# what a resumed run may change: its length and the wall-clock budget / reporting of this call
RESUME_KEYS = (
    "ppo.num_timesteps",
    "train.time_limit_s",
    "train.final_rollout",
    "train.log_every",
    "train.overlap_eval_compile",
)


def _resume_note(saved: ConfigDict, cfg: ConfigDict, run_dir: Path) -> str | None:
    """What a resume with another ppo.num_timesteps does differently from the run so far: the
    run's last checkpoint at a segment end of its old plan may be no segment end of the new
    one (its last segment was shorter); the new plan then continues from its own last segment
    end with a checkpoint, so that it ends as an uninterrupted run of the new length."""
    old = [int(b) for b in np.cumsum(segment_plan(saved))]
    new = [int(b) for b in np.cumsum(segment_plan(cfg))]
    have = {int(c.name) for c in completed_checkpoints(run_dir)}
    last_old = max((b for b in old if b in have), default=0)
    start = max((b for b in new if b in have and b <= last_old), default=0)
    if last_old in new or last_old == 0 or start >= new[-1]:
        return None  # continues from the run's own last segment end (or only re-saves)
    per = steps_per_update(cfg)
    seg = max(1, math.ceil(cfg.train.checkpoint_every / per)) * per
    return (
        f"the run's checkpoint at {last_old:,} env steps ends no segment of the plan for "
        f"ppo.num_timesteps={cfg.ppo.num_timesteps} (segments end at multiples of {seg:,} "
        f"env steps: train.checkpoint_every rounded up to whole PPO updates of {per:,}, and at "
        f"{new[-1]:,}); training again from {start:,} env steps so that the run ends as one "
        f"planned that long"
    )


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes."""
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
    except OSError as e:
        raise InputError(path, f"cannot read: {e.strerror or e}") from None
    return h.hexdigest()


def reference_entries(
    references: Sequence[ReferenceMotion | str | Path],
    paths: Sequence[str | Path | None] | None = None,
) -> list[dict[str, Any]]:
    """What ``references.json`` records per reference: ``path`` (the reference file as given;
    None for one made in memory), ``sha256`` (of that file) and ``source`` (the motion the
    reference was made from)."""
    if paths is not None and len(paths) != len(references):
        raise ValueError(f"{len(paths)} reference paths for {len(references)} references")
    out = []
    for i, r in enumerate(references):
        path = paths[i] if paths is not None else None
        if path is None and not isinstance(r, ReferenceMotion):
            path = r
        source = r.source if isinstance(r, ReferenceMotion) else str(r)
        out.append(
            {
                "path": None if path is None else str(path),
                "sha256": None if path is None else file_sha256(path),
                "source": source,
            }
        )
    return out


def read_reference_entries(path: Path) -> list[dict[str, Any]]:
    """The entries of a run's ``references.json``; runs made before the file recorded the
    reference files list only each reference's source (``path``/``sha256`` are then None)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(path, f"not a moim references list ({e})") from None
    if not isinstance(data, list):
        raise InputError(path, "not a moim references list (expected a JSON list)")
    out = []
    for item in data:
        if isinstance(item, str):
            out.append({"path": None, "sha256": None, "source": item})
        elif isinstance(item, dict) and ("path" in item or "source" in item):
            out.append({k: item.get(k) for k in ("path", "sha256", "source")})
        else:
            raise InputError(path, f"not a moim references list (entry {item!r})")
    return out


def _describe(entry: dict[str, Any]) -> str:
    return str(entry["path"] or entry["source"])


def _check_same_references(
    refs_path: Path, trained: list[dict[str, Any]], given: list[dict[str, Any]]
) -> None:
    """A resume trains on the run's own references: the same file contents (SHA-256) where
    the run recorded them, else (older runs, references made in memory) the same sources."""

    def same(t: dict[str, Any], g: dict[str, Any]) -> bool:
        if t.get("sha256") and g.get("sha256"):
            return t["sha256"] == g["sha256"]
        return t.get("source") == g.get("source")

    if len(trained) == len(given) and all(map(same, trained, given)):
        return
    detail = ""
    for t, g in zip(trained, given, strict=False):
        if t.get("sha256") and g.get("sha256") and t["sha256"] != g["sha256"]:
            if t["path"] == g["path"]:
                detail = f"; {g['path']} has changed since the run was started"
            else:
                detail = f"; {g['path']} has other contents than {t['path']}"
            break
    if not any(t.get("sha256") for t in trained):
        detail += (
            " (this run recorded only the motions its references were made from: pass the "
            "reference .npz files made from them)"
        )
    raise InputError(
        refs_path,
        f"the run was trained on {', '.join(map(_describe, trained))}; resume it with the "
        f"same references (--reference), not {', '.join(map(_describe, given))}{detail}",
    )


def check_run_dir(
    cfg: ConfigDict, run_dir: Path, refs: list[dict[str, Any]], resume: bool
) -> tuple[Any, str | None]:
    """Check a new or resumed run folder against ``cfg`` and ``refs`` (references.json
    entries) without writing anything; return (the write to do once everything is checked,
    a note on the resume or None)."""
    cfg_path = run_dir / "config.json"

    def write_new() -> None:
        write_json(cfg_path, json.loads(cfg.to_json()))
        write_json(run_dir / "references.json", refs)

    if not cfg_path.exists():
        return write_new, None
    if not resume:
        raise InputError(
            run_dir,
            "run folder already exists; pass --resume to continue it or choose another --out",
        )
    try:
        saved = ConfigDict(json.loads(cfg_path.read_text()))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(cfg_path, f"not a moim run config ({e})") from None
    a, b = flat_items(saved), flat_items(cfg)
    missing = object()
    changed = [k for k in sorted(a.keys() | b.keys()) if a.get(k, missing) != b.get(k, missing)]
    fixed = [k for k in changed if k not in RESUME_KEYS]
    if fixed:
        raise ConfigError(
            f"{cfg_path}: --resume continues the run's own config; the one given differs "
            f"in {', '.join(fixed)} (a resume may change only {', '.join(RESUME_KEYS)})"
        )
    reached = max((int(c.name) for c in completed_checkpoints(run_dir)), default=0)
    total = int(np.sum(segment_plan(cfg)))
    if total < reached:
        raise ConfigError(
            f"{run_dir}: the run has trained {reached:,} env steps; a resume continues or "
            f"lengthens it, so ppo.num_timesteps={cfg.ppo.num_timesteps} ({total:,} in whole "
            f"PPO updates) must be at least that (train a new run for a shorter one)"
        )
    refs_path = run_dir / "references.json"
    if refs_path.exists():
        _check_same_references(refs_path, read_reference_entries(refs_path), refs)

    def write_changed() -> None:
        if changed:
            write_json(cfg_path, json.loads(cfg.to_json()))

    return write_changed, _resume_note(saved, cfg, run_dir) if changed else None


def check_references(
    env_cfg: ConfigDict,
    references: Sequence[ReferenceMotion | str],
    paths: Sequence[str | Path | None],
    dt_remedy: str | None = None,
) -> None:
    """The robot of the config exists and each reference fits it (robot, joints, joint
    limits, dt), with errors naming the file given (``dt_remedy``: the advice for another
    dt); the env build repeats these checks, naming sources."""
    from dataclasses import replace

    from moim.envs.reference_bank import check_reference
    from moim.robots import get_robot
    from moim.train.tasks import task_of

    try:
        spec = get_robot(str(env_cfg.robot))
    except UnknownNameError as e:
        raise ConfigError(f"env.robot: {e}") from None
    dt = float(env_cfg.substeps) * float(env_cfg.physics_dt)
    grasp = task_of(env_cfg) == "grasp"
    for ref, path in zip(references, paths, strict=True):
        if not isinstance(ref, ReferenceMotion):
            continue  # a path: the env loads it and names it
        if grasp:
            from moim.grasp.assets import COMPATIBLE_ROBOTS

            if ref.robot not in COMPATIBLE_ROBOTS:
                raise InputError(
                    path or ref.source or None,
                    f"reference is for robot {ref.robot!r}; the grasp env takes "
                    f"{', '.join(COMPATIBLE_ROBOTS)}",
                )
            ref = replace(ref, robot=spec.name)
            from moim.grasp.scene import grasp_frames

            try:  # where the object goes; the env build would name the motion's source
                grasp_frames(ref, min_reach_x=float(env_cfg.reference.min_reach_x))
            except InputError as e:
                raise InputError(path or ref.source or None, e.problem) from None
        resample = bool(env_cfg.reference.resample)
        check_reference(ref, spec, dt, resample_dt=resample, path=path, dt_remedy=dt_remedy)


def check_devices(cfg: ConfigDict) -> None:
    import jax

    n = jax.local_device_count() * jax.process_count()
    if int(cfg.ppo.num_envs) % n:
        raise ConfigError(
            f"ppo.num_envs={cfg.ppo.num_envs} must be a multiple of the {n} JAX devices "
            "training spreads over"
        )


def undo_start(run_dir: Path, existed: set[str]) -> None:
    """Remove the run files a failed fresh start added to its folder (``existed``: the
    names there before; a folder made for the run is removed by the folder lock)."""
    for name in ("config.json", "references.json", "metrics.jsonl", "tb", "checkpoints"):
        p = run_dir / name
        if name in existed or not p.exists():
            continue
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)


@contextlib.contextmanager
def run_folder_lock(run_dir: Path) -> Iterator[None]:
    """Hold an exclusive lock on the run folder (flock on the folder itself, so no file is
    added) while this process trains in it: a second ``moim train`` of the same folder, a
    ``--resume`` or a fresh run started at the same moment, is refused instead of both
    writing its checkpoints and log. A fresh run's folder is made here, to be locked before
    anything is checked; if it is still empty when this ends (a failed start) it is removed
    again, with the parents made for it."""
    made = [p for p in (run_dir, *run_dir.parents) if not p.exists()]
    if made:
        try:
            run_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise InputError(
                e.filename or run_dir, f"cannot make the run folder: {e.strerror or e}"
            ) from None
    fd = os.open(run_dir, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(
                run_dir,
                "another moim train is running in this run folder; wait for it to end "
                "(or stop it), then pass --resume",
            ) from None
        try:
            yield
        finally:
            for p in made:  # innermost first; a folder the run wrote into is not empty
                try:
                    p.rmdir()
                except OSError:
                    break
    finally:
        os.close(fd)  # releases the lock
