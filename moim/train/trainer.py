"""Thin orchestration around ``brax.training.agents.ppo.train``.

A run folder holds ``config.json`` (the full config), ``references.json`` (per reference: the
file trained on as it was given, its SHA-256 and the motion it was made from),
``metrics.jsonl`` (one line per evaluation), TensorBoard events (``tb/``), orbax checkpoints
(``checkpoints/<env steps>/``, Brax's PPO format), ``wall_times.json`` (the training wall
time to each checkpoint, summed over resumed calls) and the final ``policy.msgpack`` +
``policy.json``; ``final.json`` (full-clip evaluation) gives ``train_wall_time_s`` over all
calls and ``call_wall_time_s`` of the last one, and ``machine`` what ran it (JAX backend and
device, host CPU model and cores, ``XLA_FLAGS``).

Training runs in *segments* of ``train.checkpoint_every`` env steps: each segment is one
``ppo.train`` call started from the previous segment's checkpoint (parameters and
observation normaliser; Adam moments restart) with seed ``train.seed + segment``; the first
segment starts from Brax's own initialisation with seed ``train.seed``. A run killed and
resumed with ``--resume`` restarts after its last complete checkpoint and so reproduces the
uninterrupted run exactly. (Runs of earlier versions also saved the initial parameters as
checkpoint 0, which cost a second compilation of every program; it is still honoured.)
Segments that start at or after ``ppo.late_learning_rate_from`` env steps train at
``ppo.late_learning_rate`` (when > 0), the others at ``ppo.learning_rate``: the rate is a
constant of the compiled training step, so the late segments compile their own.

``train.time_limit_s`` (> 0) bounds the training's wall time: at the first evaluation past
it the run stops, saves that evaluation's parameters as a checkpoint at its step and as the
policy, and ``final.json`` says ``"stopped": "time_limit"``. Such a checkpoint lies inside a
segment, so ``--resume`` (which continues from segment ends) does not start from it.

A resume may lengthen the run with another ``ppo.num_timesteps`` (never shorten it below its
last checkpoint: that would replace its policy) and set another
``train.time_limit_s`` (a budget of that call), ``train.final_rollout``, ``train.log_every``
or ``train.overlap_eval_compile`` (:data:`RESUME_KEYS`); any other change is an error. The
resumed run continues from its last checkpoint at a segment end of the new plan and so ends exactly as an
uninterrupted run of the new length. A run whose last segment was shorter (its length was not
a multiple of the segment length, e.g. any run shorter than ``train.checkpoint_every``) has no
checkpoint at a segment end of a longer plan there: its last segment is trained again, from the
segment end before it (step 0 for a run of one segment), and the trainer says so.

With ``train.overlap_eval_compile`` (the default) the evaluations of each ``ppo.train`` call
run from the progress callback (:mod:`moim.train.evaluation`): Brax's evaluator is built and
its program compiled on a second thread while the training step compiles; the evaluation of
the starting parameters then runs after the first epoch, before that epoch's, with the
metrics Brax's own evaluations give. Training does not wait for that program: epochs that end
while it compiles are evaluated, in order, at the first epoch's end after it is ready (at
once past ``train.time_limit_s``, at the latest when ``ppo.train`` returns).

Nothing is written before the config, the references and the env they make are checked: a bad
start leaves no run folder behind.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import shutil
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from ml_collections import ConfigDict

from moim.config import flat_items
from moim.errors import ConfigError, InputError, UnknownNameError
from moim.io import write_json
from moim.motion.reference import ReferenceMotion
from moim.train.config import segment_learning_rate, steps_per_update, validate
from moim.train.evaluation import OverlappedEvaluation
from moim.train.policy_io import network_factory, save_policy
from moim.train.run_log import RunLogger
from moim.train.runtime import machine

_CKPT_DONE = "ppo_network_config.json"  # written last by brax's checkpoint.save


@dataclass
class TrainResult:
    run_dir: Path
    env_steps: int
    wall_time_s: float
    final: dict[str, Any] = field(default_factory=dict)
    stopped: str | None = None  # "time_limit" when train.time_limit_s ended the run


class _TimeLimitReached(Exception):
    """Raised from Brax's progress callback at the first evaluation past the time limit."""


def completed_checkpoints(run_dir: Path) -> list[Path]:
    """Complete checkpoint folders of a run, oldest first (folders named by their env steps
    alone; a copy such as ``000000004096.bak`` is not one)."""
    root = run_dir / "checkpoints"
    if not root.exists():
        return []
    return sorted(
        p
        for p in root.iterdir()
        if p.name.isascii() and p.name.isdigit() and p.is_dir() and (p / _CKPT_DONE).exists()
    )


WALL_TIMES = "wall_times.json"  # {env steps of a checkpoint: training wall time to it [s]}


def _read_wall_times(run_dir: Path) -> dict[int, float]:
    """Training wall time [s] to each checkpoint, summed over the calls that made it (runs
    from before this file: empty, and a resume counts from 0)."""
    path = run_dir / WALL_TIMES
    try:
        return {int(k): float(v) for k, v in json.loads(path.read_text()).items()}
    except (OSError, ValueError, TypeError, AttributeError):
        return {}


def _write_wall_times(run_dir: Path, walls: dict[int, float]) -> None:
    write_json(run_dir / WALL_TIMES, {str(k): round(v, 3) for k, v in sorted(walls.items())})


def _checkpoints(run_dir: Path, bounds: Sequence[int]) -> list[Path]:
    """Complete checkpoints at 0 and at the segment bounds of the plan, oldest first (a
    kill mid-segment leaves none for that segment)."""
    return [c for c in completed_checkpoints(run_dir) if int(c.name) in (0, *bounds)]


def segment_unit(cfg: ConfigDict) -> int:
    """Env steps a full segment is a multiple of: whole PPO updates per evaluation (Brax
    trains equal epochs between evaluations, rounding each up: a segment of 49 updates with
    10 evaluations trained 50)."""
    return steps_per_update(cfg) * max(1, int(cfg.train.evals_per_segment))


def segment_plan(cfg: ConfigDict) -> list[int]:
    """Env steps of each ppo.train call: whole PPO updates, and a full segment a multiple of
    ``segment_unit``."""
    per = steps_per_update(cfg)
    unit = segment_unit(cfg)
    seg = max(1, math.ceil(cfg.train.checkpoint_every / unit)) * unit
    total = max(1, math.ceil(cfg.ppo.num_timesteps / per)) * per
    plan = [seg] * (total // seg)
    if total % seg:
        plan.append(total % seg)
    return plan


def segment_evals(updates: int, evals_per_segment: int) -> int:
    """Brax's ``num_evals`` for a segment of ``updates`` PPO updates: evaluations after an
    equal number of updates each, as many as asked for or the most that divide the segment
    (a short last segment), plus Brax's one at the segment start when there are several."""
    k = max(d for d in range(1, min(evals_per_segment, updates) + 1) if updates % d == 0)
    return 1 if k == 1 else k + 1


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


def _check_run_dir(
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


def _check_devices(cfg: ConfigDict) -> None:
    import jax

    n = jax.local_device_count() * jax.process_count()
    if int(cfg.ppo.num_envs) % n:
        raise ConfigError(
            f"ppo.num_envs={cfg.ppo.num_envs} must be a multiple of the {n} JAX devices "
            "training spreads over"
        )


def load_checkpoint(ppo_checkpoint, path: Path):
    """A checkpoint's parameters; an unreadable one is an InputError naming it."""
    try:
        return ppo_checkpoint.load(path)
    except Exception as e:  # orbax/msgpack errors of a damaged checkpoint
        raise InputError(
            path,
            f"cannot restore the checkpoint ({type(e).__name__}: {e}); remove this folder "
            "to resume from the checkpoint before it",
        ) from None


def _undo_start(run_dir: Path, existed: set[str]) -> None:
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
def _run_folder_lock(run_dir: Path) -> Iterator[None]:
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


def train(
    cfg: ConfigDict,
    references: Sequence[ReferenceMotion | str | Path],
    run_dir: str | Path,
    *,
    resume: bool = False,
    max_segments: int | None = None,
    progress: bool = True,
    reference_paths: Sequence[str | Path | None] | None = None,
) -> TrainResult:
    """Train a PPO policy on ``references``; write everything into ``run_dir``.

    ``reference_paths`` names the file each loaded reference came from (recorded with its
    SHA-256 in ``references.json``, checked by a resume, named by errors); references given
    as paths name themselves. ``max_segments`` stops after that many segments of this call
    (tests use it to simulate a kill). Call :func:`moim.compat.install` and set XLA flags
    before (``moim.train.cli`` does). A run folder another process trains in is refused.
    """
    run_dir = Path(run_dir).resolve()  # orbax needs absolute checkpoint paths
    with _run_folder_lock(run_dir):
        return _train(
            cfg,
            references,
            run_dir,
            resume=resume,
            max_segments=max_segments,
            progress=progress,
            reference_paths=reference_paths,
        )


def _train(
    cfg: ConfigDict,
    references: Sequence[ReferenceMotion | str | Path],
    run_dir: Path,
    *,
    resume: bool,
    max_segments: int | None,
    progress: bool,
    reference_paths: Sequence[str | Path | None] | None,
) -> TrainResult:
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint
    from brax.training.agents.ppo import train as ppo

    from moim.envs.wrappers import wrap_for_training
    from moim.train.tasks import make_env, task_of

    # everything is checked (config, run folder, references, the env they make) before
    # anything is written
    validate(cfg)
    _check_devices(cfg)
    entries = reference_entries(references, reference_paths)
    write_run_files, note = _check_run_dir(cfg, run_dir, entries, resume)
    refs = [r if isinstance(r, ReferenceMotion) else str(r) for r in references]
    check_references(cfg.env, refs, [e["path"] for e in entries])
    env = make_env(cfg.env, refs)
    p = cfg.ppo
    factory = network_factory(p.network)
    ckpt_cfg = ppo_checkpoint.network_config(
        observation_size=env.observation_size,
        action_size=env.action_size,
        normalize_observations=p.normalize_observations,
        network_factory=factory,
    )
    plan = segment_plan(cfg)
    bounds = [int(b) for b in np.cumsum(plan)]
    done = _checkpoints(run_dir, bounds)
    have = {int(c.name): c for c in done}
    first = max((i + 1 for i, b in enumerate(bounds) if b in have), default=0)  # complete
    step = bounds[first - 1] if first else 0
    restore = have.get(step, have.get(0))  # None: Brax's initialisation (0: older runs')
    restore_params = load_checkpoint(ppo_checkpoint, restore) if restore else None
    fresh = not (run_dir / "config.json").exists()
    existed = {f.name for f in run_dir.iterdir()}  # the lock made the folder if it was new
    if note:
        print(f"moim train: {note}")
    walls = _read_wall_times(run_dir)
    base_wall = walls.get(step, 0.0) if step else 0.0  # training wall time up to the restart
    try:
        write_run_files()
        logger = RunLogger(
            run_dir,
            total_steps=bounds[-1],
            start_step=step,
            reward_names=env.reward_names,
            progress=progress,
            wall_offset_s=base_wall,
        )
    except BaseException as e:
        if fresh:
            _undo_start(run_dir, existed)
        if isinstance(e, OSError):
            raise InputError(e.filename or run_dir, f"cannot write: {e.strerror or e}") from None
        raise
    per = steps_per_update(cfg)
    time_limit = float(cfg.train.get("time_limit_s", 0.0))
    latest: dict[str, Any] = {}  # the parameters of the last evaluation point of the segment

    overlap = bool(cfg.train.get("overlap_eval_compile", True))
    evaluation: OverlappedEvaluation | None = None  # this segment's (overlap_eval_compile)

    def keep_params(seg_step, _make_policy, params):
        latest.update(step=int(seg_step), params=params)
        if evaluation is not None:
            if int(seg_step) == 0:
                evaluation.starting_params(params)
            else:
                latest["evaluate"] = True  # Brax's next progress_fn call ends the epoch

    # evaluations waiting for their program (still compiling on the evaluation thread):
    # (segment step, parameters, Brax's epoch metrics, wall clock at the epoch's end)
    pending: list[tuple[int, Any, dict, float]] = []

    def report(seg_step, metrics):
        if latest.pop("evaluate", False) and latest["step"] == int(seg_step):
            # an epoch's end (Brax's run_evals=False): the evaluations Brax would have run,
            # the one of the starting parameters first; while their program still compiles,
            # training goes on and they run, in order, at a later epoch's end (past the time
            # limit they run now: the run stops at this epoch)
            now = time.time()
            initial = evaluation.take_initial()
            if initial is not None:
                pending.append((0, initial, {}, now))
            pending.append((int(seg_step), latest["params"], metrics, now))
            if evaluation.compiled() or past_time_limit():
                run_pending()
            else:
                logger.epoch_end(seg_step, metrics)
            return
        record(seg_step, metrics)

    def run_pending():
        while pending:
            seg_step, params, metrics, at = pending.pop(0)
            record(seg_step, evaluation.evaluate(params, metrics), at=at)

    def record(seg_step, metrics, at=None):
        # evaluation metrics come after keep_params saw that step's parameters; ``at``: the
        # wall clock the row is logged with (its epoch's end), default now
        at_eval = any(str(key).startswith("eval/") for key in metrics)
        if at_eval and int(seg_step) == 0 and step > 0:
            return  # a later segment's start: the parameters the last segment ended with
        logger.progress_fn(seg_step, metrics, at=at)
        latest_step = int(seg_step) > 0 and latest.get("step") == int(seg_step)
        if at_eval and latest_step and past_time_limit():
            raise _TimeLimitReached

    def past_time_limit() -> bool:
        return time_limit > 0 and time.time() - t0 > time_limit

    stopped = None
    lr = float(p.learning_rate)  # the rate of the segment before (a note when it changes)
    t0 = time.time()

    def record_wall() -> None:
        walls[step] = base_wall + time.time() - t0
        _write_wall_times(run_dir, walls)

    try:
        for seg in range(first, len(plan)):
            if max_segments is not None and seg - first >= max_segments:
                break
            if seg > first:  # from the checkpoint the previous segment saved
                restore_params = ppo_checkpoint.load(run_dir / "checkpoints" / f"{step:012d}")
            logger.begin_segment(step)
            latest.clear()
            lr, last_lr = segment_learning_rate(p, step), lr
            if lr != last_lr:
                print(
                    f"moim train: learning rate {lr:g} from {step:,} env steps "
                    f"(ppo.late_learning_rate from {int(p.late_learning_rate_from):,})"
                )
            num_evals = segment_evals(plan[seg] // per, int(cfg.train.evals_per_segment))
            evaluation = OverlappedEvaluation(initial=num_evals > 1) if overlap else None
            try:
                with evaluation.hook() if evaluation is not None else contextlib.nullcontext():
                    _, params, _ = ppo.train(
                        environment=env,
                        num_timesteps=plan[seg],
                        num_evals=num_evals,
                        run_evals=evaluation is None,  # else the evaluations run in report()
                        episode_length=int(cfg.env.episode_length),
                        wrap_env_fn=wrap_for_training,
                        num_envs=p.num_envs,
                        unroll_length=p.unroll_length,
                        batch_size=p.batch_size,
                        num_minibatches=p.num_minibatches,
                        num_updates_per_batch=p.num_updates_per_batch,
                        learning_rate=lr,
                        entropy_cost=p.entropy_cost,
                        discounting=p.discounting,
                        gae_lambda=p.gae_lambda,
                        clipping_epsilon=p.clipping_epsilon,
                        reward_scaling=p.reward_scaling,
                        normalize_observations=p.normalize_observations,
                        max_grad_norm=p.max_grad_norm,
                        num_eval_envs=p.num_eval_envs,
                        deterministic_eval=p.deterministic_eval,
                        network_factory=factory,
                        seed=int(cfg.train.seed) + seg,
                        # segment 0: Brax initialises from the seed (the same parameters every time)
                        restore_params=restore_params,
                        # a host callback in the training step (train.log_every; 0: none, and the
                        # step is then kept by the persistent compilation cache)
                        log_training_metrics=int(cfg.train.log_every) > 0,
                        training_metrics_steps=int(cfg.train.log_every) or None,
                        progress_fn=report,
                        policy_params_fn=keep_params,
                        # pmap, not jit(vmap): the reset states then have the types of the training
                        # step's outputs, so the step compiles once, not twice
                        use_pmap_on_reset=True,
                    )
                    if evaluation is not None:
                        run_pending()  # the segment's last evaluations, once their program is ready
            finally:
                if evaluation is not None:
                    evaluation.close()
                evaluation = None
            step += plan[seg]
            ppo_checkpoint.save(run_dir / "checkpoints", step, params, ckpt_cfg)
            record_wall()
            done = _checkpoints(run_dir, bounds)
            logger.end_segment(step)
            del params
    except _TimeLimitReached:
        step += latest["step"]
        stopped = "time_limit" if step < bounds[-1] else None  # None: it was the last evaluation
        ppo_checkpoint.save(run_dir / "checkpoints", step, latest["params"], ckpt_cfg)
        record_wall()
        done = [run_dir / "checkpoints" / f"{step:012d}"]
        logger.end_segment(step)
    finally:
        logger.close()
    wall = time.time() - t0
    result = TrainResult(run_dir, step, wall, stopped=stopped)
    if step < bounds[-1] and stopped is None:
        return result  # stopped early (max_segments)
    # the policy comes from the last checkpoint, so resumed and uninterrupted runs agree
    final_params = ppo_checkpoint.load(done[-1])
    save_policy(
        run_dir,
        final_params,
        config=cfg,
        observation_size=env.observation_size,
        action_size=env.action_size,
        steps=step,
    )
    if cfg.train.final_rollout:
        if task_of(cfg.env) == "grasp":
            from moim.grasp.evaluate import final_evaluation as grasp_final_evaluation

            result.final = grasp_final_evaluation(cfg.env, refs, run_dir)
        else:
            result.final = final_evaluation(env, run_dir, num_references=len(refs))
        stop = {"stopped": stopped} if stopped else {}
        write_json(
            run_dir / "final.json",
            {
                "env_steps": step,
                # all calls that trained this run's policy (resumes included); this call's
                "train_wall_time_s": walls.get(step, base_wall + wall),
                "call_wall_time_s": wall,
                "machine": machine(),
                **stop,
                **result.final,
            },
        )
    return result


def final_evaluation(env, run_dir: Path, num_references: int | None = None) -> dict[str, Any]:
    """Deterministic full-clip rollouts of the saved policy and of the PD replay baseline:
    mean end-effector error [m], MPJPE over links [m], mean |joint error| [rad] and joint jerk
    RMS [rad/s^3] beside the reference's own (chatter)."""
    from moim.envs.rollout import replay_policy, rollout
    from moim.eval.metrics import jerk_rms
    from moim.train.policy_io import load_policy

    policy_fn, _ = load_policy(run_dir)
    replay = replay_policy(env)
    out: dict[str, Any] = {"references": []}
    for i, name in enumerate(env.bank.names[:num_references]):  # not augmented copies
        row: dict[str, Any] = {"reference": name}
        for label, pol in (("policy", policy_fn), ("replay", replay)):
            ro = rollout(env, pol, reference_index=i)
            row[label] = {
                "ee_error_m": float(
                    np.linalg.norm(ro.site_pos[:, 3] - ro.ref_site_pos[:, 3], axis=-1).mean()
                ),
                "mpjpe_m": float(np.linalg.norm(ro.link_pos - ro.ref_link_pos, axis=-1).mean()),
                "joint_error_rad": float(np.abs(ro.qpos - ro.ref_qpos).mean()),
                "jerk_rms_rad_s3": jerk_rms(ro.qpos, ro.dt),
                "ref_jerk_rms_rad_s3": jerk_rms(ro.ref_qpos, ro.dt),
                "steps": ro.num_steps,
            }
        out["references"].append(row)
    return out
