"""Training: thin orchestration around ``brax.training.agents.ppo.train``.

:func:`train` runs these steps, each a function or class below:

1. check the config, the run folder and the references (:func:`_check_start`;
   :mod:`moim.train.run_folder`), then build the env and the networks (:func:`_build`).
   Nothing is written before: a bad start leaves no run folder behind;
2. plan the segments and find where this call starts (:func:`moim.train.segments.plan_start`:
   after the last complete checkpoint, so a resumed run ends as an uninterrupted one);
3. train each segment, one ``ppo.train`` call (:func:`_run_segment`), and save its checkpoint
   (:class:`_Segments`). Brax's callbacks (:class:`_SegmentLog`) log each evaluation; by
   default those run from moim's callback, their program compiled on a second thread while
   the training step compiles (:mod:`moim.train.evaluation`, ``train.overlap_eval_compile``);
4. save the policy from the last checkpoint (:func:`_save_policy`) and evaluate it on each
   whole training clip beside PD replay into ``final.json`` (:func:`_final_report`).

``train.time_limit_s`` (> 0) stops the run at the first evaluation past it, whose parameters
become a checkpoint and the policy (``final.json``: ``"stopped": "time_limit"``; a ``--resume``
restarts from the segment end before it). Segments that start at or after
``ppo.late_learning_rate_from`` env steps train at ``ppo.late_learning_rate`` (when > 0): the
rate is a constant of the compiled training step, so those segments compile their own.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from ml_collections import ConfigDict

from moim.errors import InputError
from moim.io import write_json
from moim.motion.reference import ReferenceMotion
from moim.train.config import segment_learning_rate, steps_per_update, validate
from moim.train.evaluation import OverlappedEvaluation
from moim.train.policy_io import network_factory, save_policy
from moim.train.run_folder import (
    RESUME_KEYS,
    _resume_note,  # noqa: F401 (the tests import it from here)
    check_devices,
    check_references,
    check_run_dir,
    file_sha256,
    read_reference_entries,
    read_wall_times,
    reference_entries,
    run_folder_lock,
    undo_start,
    write_wall_times,
)
from moim.train.run_log import RunLogger
from moim.train.runtime import machine
from moim.train.segments import (
    SegmentStart,
    completed_checkpoints,
    load_checkpoint,
    plan_checkpoints,
    plan_start,
    segment_evals,
    segment_plan,
    segment_unit,
)

# what other modules import from here (the run folder's and the plan's functions included)
__all__ = [
    "RESUME_KEYS",
    "TrainResult",
    "check_references",
    "completed_checkpoints",
    "file_sha256",
    "final_evaluation",
    "load_checkpoint",
    "read_reference_entries",
    "reference_entries",
    "segment_evals",
    "segment_plan",
    "segment_unit",
    "train",
]


@dataclass
class TrainResult:
    run_dir: Path
    env_steps: int
    wall_time_s: float
    final: dict[str, Any] = field(default_factory=dict)
    stopped: str | None = None  # "time_limit" when train.time_limit_s ended the run


class _TimeLimitReached(Exception):
    """Raised from Brax's progress callback at the first evaluation past the time limit."""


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
    with run_folder_lock(run_dir):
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

    refs, write_run_files, note = _check_start(cfg, references, run_dir, resume, reference_paths)
    net = _build(cfg, refs)
    start = plan_start(cfg, run_dir)
    restore = load_checkpoint(ppo_checkpoint, start.restore) if start.restore else None
    if note:
        print(f"moim train: {note}")
    walls = read_wall_times(run_dir)
    base_wall = walls.get(start.step, 0.0) if start.step else 0.0  # training wall to the restart
    logger = _open_run(run_dir, write_run_files, net.env, start, base_wall, progress)
    segments = _Segments(cfg, run_dir, net, logger, start.step, walls, base_wall)
    try:
        done, stopped = segments.train(start, restore, max_segments)
    finally:
        logger.close()
    result = TrainResult(run_dir, segments.step, time.time() - segments.t0, stopped=stopped)
    if result.env_steps < start.bounds[-1] and stopped is None:
        return result  # stopped early (max_segments)
    # the policy comes from the last checkpoint, so resumed and uninterrupted runs agree
    _save_policy(cfg, net.env, result, done[-1])
    if cfg.train.final_rollout:
        train_wall = walls.get(result.env_steps, base_wall + result.wall_time_s)
        _final_report(cfg, net.env, refs, result, train_wall)
    return result


def _check_start(
    cfg: ConfigDict,
    references: Sequence[ReferenceMotion | str | Path],
    run_dir: Path,
    resume: bool,
    reference_paths: Sequence[str | Path | None] | None,
) -> tuple[list[ReferenceMotion | str], Callable[[], None], str | None]:
    """Check the config, the devices, the run folder and the references, writing nothing.

    Returns the references as the env takes them, the write of the run's files to do once
    everything is checked, and a note on what a resume does differently (or None)."""
    validate(cfg)
    check_devices(cfg)
    entries = reference_entries(references, reference_paths)
    write_run_files, note = check_run_dir(cfg, run_dir, entries, resume)
    refs = [r if isinstance(r, ReferenceMotion) else str(r) for r in references]
    check_references(cfg.env, refs, [e["path"] for e in entries])
    return refs, write_run_files, note


@dataclass(frozen=True)
class _Networks:
    """The env a run trains in and the Brax networks of its policy."""

    env: Any
    factory: Any  # Brax's network factory (moim.train.policy_io.network_factory)
    ckpt_cfg: Any  # Brax's network config, saved beside each checkpoint


def _build(cfg: ConfigDict, refs: list[ReferenceMotion | str]) -> _Networks:
    """Build the env of ``cfg.env`` on ``refs`` and the networks of ``cfg.ppo.network``."""
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint

    from moim.train.tasks import make_env

    env = make_env(cfg.env, refs)
    factory = network_factory(cfg.ppo.network)
    ckpt_cfg = ppo_checkpoint.network_config(
        observation_size=env.observation_size,
        action_size=env.action_size,
        normalize_observations=cfg.ppo.normalize_observations,
        network_factory=factory,
    )
    return _Networks(env, factory, ckpt_cfg)


def _open_run(
    run_dir: Path,
    write_run_files: Callable[[], None],
    env: Any,
    start: SegmentStart,
    base_wall: float,
    progress: bool,
) -> RunLogger:
    """Write the run's files and open its log (metrics.jsonl, TensorBoard, progress bar);
    a fresh run whose start fails here leaves its folder as it found it."""
    fresh = not (run_dir / "config.json").exists()
    existed = {f.name for f in run_dir.iterdir()}  # the lock made the folder if it was new
    try:
        write_run_files()
        return RunLogger(
            run_dir,
            total_steps=start.bounds[-1],
            start_step=start.step,
            reward_names=env.reward_names,
            progress=progress,
            wall_offset_s=base_wall,
        )
    except BaseException as e:
        if fresh:
            undo_start(run_dir, existed)
        if isinstance(e, OSError):
            raise InputError(e.filename or run_dir, f"cannot write: {e.strerror or e}") from None
        raise


class _Segments:
    """The segments of one call: each trained from the checkpoint before it, then saved as
    a checkpoint with the training wall time to it (summed over resumed calls)."""

    def __init__(
        self,
        cfg: ConfigDict,
        run_dir: Path,
        net: _Networks,
        logger: RunLogger,
        step: int,
        walls: dict[int, float],
        base_wall: float,
    ):
        self.cfg, self.run_dir, self.net, self.logger = cfg, run_dir, net, logger
        self.step = step  # env steps trained so far
        self.walls, self.base_wall = walls, base_wall  # wall_times.json; its value at the start
        self.time_limit = float(cfg.train.get("time_limit_s", 0.0))
        self.t0 = time.time()

    def past_time_limit(self) -> bool:
        return self.time_limit > 0 and time.time() - self.t0 > self.time_limit

    def train(
        self, start: SegmentStart, restore: Any, max_segments: int | None
    ) -> tuple[list[Path], str | None]:
        """Train the segments from ``start.first`` on (at most ``max_segments``) from
        ``restore`` (None: Brax's initialisation). Returns the run's checkpoints, newest last,
        and ``"time_limit"`` when the time limit stopped the run before its end."""
        from brax.training.agents.ppo import checkpoint as ppo_checkpoint

        done = plan_checkpoints(self.run_dir, start.bounds)
        lr = float(self.cfg.ppo.learning_rate)  # the rate of the segment before
        log = None
        try:
            for seg in range(start.first, len(start.plan)):
                if max_segments is not None and seg - start.first >= max_segments:
                    break
                if seg > start.first:  # from the checkpoint the previous segment saved
                    restore = ppo_checkpoint.load(
                        self.run_dir / "checkpoints" / f"{self.step:012d}"
                    )
                self.logger.begin_segment(self.step)
                lr = self._learning_rate(lr)
                num_evals, log = self._segment_log(start.plan[seg])
                seed = int(self.cfg.train.seed) + seg
                params = _run_segment(
                    self.cfg, self.net, start.plan[seg], num_evals, seed, restore, lr, log
                )
                self.step += start.plan[seg]
                self._save(params)
                done = plan_checkpoints(self.run_dir, start.bounds)
                self.logger.end_segment(self.step)
                del params
        except _TimeLimitReached:
            assert log is not None
            self.step += log.latest["step"]
            stopped = "time_limit" if self.step < start.bounds[-1] else None  # None: the end
            self._save(log.latest["params"])
            self.logger.end_segment(self.step)
            return [self.run_dir / "checkpoints" / f"{self.step:012d}"], stopped
        return done, None

    def _learning_rate(self, last: float) -> float:
        """The rate of the segment starting now; said when it changes."""
        p = self.cfg.ppo
        lr = segment_learning_rate(p, self.step)
        if lr != last:
            print(
                f"moim train: learning rate {lr:g} from {self.step:,} env steps "
                f"(ppo.late_learning_rate from {int(p.late_learning_rate_from):,})"
            )
        return lr

    def _segment_log(self, steps: int) -> tuple[int, _SegmentLog]:
        """Brax's number of evaluations for a segment of ``steps`` env steps, and the log of
        its callbacks (with the overlapped evaluation, unless ``train.overlap_eval_compile``
        is false)."""
        cfg = self.cfg
        num_evals = segment_evals(steps // steps_per_update(cfg), int(cfg.train.evals_per_segment))
        overlap = bool(cfg.train.get("overlap_eval_compile", True))
        evaluation = OverlappedEvaluation(initial=num_evals > 1) if overlap else None
        return num_evals, _SegmentLog(self.logger, self.step, evaluation, self.past_time_limit)

    def _save(self, params: Any) -> None:
        """Checkpoint ``params`` at the current step, with the training wall time to it."""
        from brax.training.agents.ppo import checkpoint as ppo_checkpoint

        ppo_checkpoint.save(self.run_dir / "checkpoints", self.step, params, self.net.ckpt_cfg)
        self.walls[self.step] = self.base_wall + time.time() - self.t0
        write_wall_times(self.run_dir, self.walls)


class _SegmentLog:
    """Brax's two callbacks of one ``ppo.train`` call, logging into the run's logger.

    ``keep_params`` (``policy_params_fn``) keeps the parameters of each evaluation point,
    ``report`` (``progress_fn``) logs metrics. With an overlapped evaluation Brax evaluates
    nothing itself: at each epoch's end the evaluations it would have run (the starting
    parameters' first) wait in ``pending`` until their program is ready, then run in order,
    each row with its epoch's wall time (at once past the time limit). The first evaluation
    past the time limit raises :class:`_TimeLimitReached`; ``latest`` then holds its step
    and parameters.
    """

    def __init__(
        self,
        logger: RunLogger,
        start_step: int,
        evaluation: OverlappedEvaluation | None,
        past_time_limit: Callable[[], bool],
    ):
        self.logger = logger
        self.start_step = start_step  # env steps of the run at the segment's start
        self.evaluation = evaluation  # None: Brax runs its own evaluations
        self.past_time_limit = past_time_limit
        self.latest: dict[str, Any] = {}  # the parameters of the segment's last evaluation point
        # (segment step, parameters, Brax's epoch metrics, wall clock at the epoch's end)
        self.pending: list[tuple[int, Any, dict, float]] = []

    def keep_params(self, seg_step, _make_policy, params) -> None:
        self.latest.update(step=int(seg_step), params=params)
        if self.evaluation is not None:
            if int(seg_step) == 0:
                self.evaluation.starting_params(params)
            else:
                self.latest["evaluate"] = True  # Brax's next progress_fn call ends the epoch

    def report(self, seg_step, metrics) -> None:
        if self.latest.pop("evaluate", False) and self.latest["step"] == int(seg_step):
            self._epoch_end(seg_step, metrics)  # Brax's run_evals=False: no evaluation ran
            return
        self._record(seg_step, metrics)

    def _epoch_end(self, seg_step, metrics) -> None:
        now = time.time()
        initial = self.evaluation.take_initial()
        if initial is not None:
            self.pending.append((0, initial, {}, now))
        self.pending.append((int(seg_step), self.latest["params"], metrics, now))
        if self.evaluation.compiled() or self.past_time_limit():
            self.run_pending()
        else:
            self.logger.epoch_end(seg_step, metrics)

    def run_pending(self) -> None:
        """Run the waiting evaluations, in order (waiting for their program)."""
        while self.pending:
            seg_step, params, metrics, at = self.pending.pop(0)
            self._record(seg_step, self.evaluation.evaluate(params, metrics), at=at)

    def _record(self, seg_step, metrics, at=None) -> None:
        """Log a row (``at``: its wall clock, default now); past the time limit an
        evaluation of the segment's latest parameters stops the run."""
        at_eval = any(str(key).startswith("eval/") for key in metrics)
        if at_eval and int(seg_step) == 0 and self.start_step > 0:
            return  # a later segment's start: the parameters the last segment ended with
        self.logger.progress_fn(seg_step, metrics, at=at)
        latest_step = int(seg_step) > 0 and self.latest.get("step") == int(seg_step)
        if at_eval and latest_step and self.past_time_limit():
            raise _TimeLimitReached


# the ppo.* settings ppo.train takes as they are
_PPO_ARGS = (
    "num_envs",
    "unroll_length",
    "batch_size",
    "num_minibatches",
    "num_updates_per_batch",
    "entropy_cost",
    "discounting",
    "gae_lambda",
    "clipping_epsilon",
    "reward_scaling",
    "normalize_observations",
    "max_grad_norm",
    "num_eval_envs",
    "deterministic_eval",
)


def _run_segment(
    cfg: ConfigDict,
    net: _Networks,
    steps: int,
    num_evals: int,
    seed: int,
    restore: Any,
    lr: float,
    log: _SegmentLog,
) -> Any:
    """One ``ppo.train`` call of ``steps`` env steps from ``restore`` (None: Brax initialises
    from ``seed``); returns the trained parameters."""
    from brax.training.agents.ppo import train as ppo

    from moim.envs.wrappers import wrap_for_training

    evaluation = log.evaluation
    try:
        with evaluation.hook() if evaluation is not None else contextlib.nullcontext():
            _, params, _ = ppo.train(
                environment=net.env,
                num_timesteps=steps,
                num_evals=num_evals,
                run_evals=evaluation is None,  # else the evaluations run in log.report()
                episode_length=int(cfg.env.episode_length),
                wrap_env_fn=wrap_for_training,
                **{key: cfg.ppo[key] for key in _PPO_ARGS},
                learning_rate=lr,
                network_factory=net.factory,
                seed=seed,
                restore_params=restore,
                # a host callback in the training step (train.log_every; 0: none, and the
                # step is then kept by the persistent compilation cache)
                log_training_metrics=int(cfg.train.log_every) > 0,
                training_metrics_steps=int(cfg.train.log_every) or None,
                progress_fn=log.report,
                policy_params_fn=log.keep_params,
                # pmap, not jit(vmap): the reset states then have the types of the training
                # step's outputs, so the step compiles once, not twice
                use_pmap_on_reset=True,
            )
            if evaluation is not None:
                log.run_pending()  # the segment's last evaluations, once their program is ready
    finally:
        if evaluation is not None:
            evaluation.close()
    return params


def _save_policy(cfg: ConfigDict, env: Any, result: TrainResult, checkpoint: Path) -> None:
    """``policy.msgpack`` + ``policy.json`` from the parameters of ``checkpoint``."""
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint

    save_policy(
        result.run_dir,
        ppo_checkpoint.load(checkpoint),
        config=cfg,
        observation_size=env.observation_size,
        action_size=env.action_size,
        steps=result.env_steps,
    )


def _final_report(
    cfg: ConfigDict, env: Any, refs: list, result: TrainResult, train_wall_s: float
) -> None:
    """Evaluate the saved policy on the training references into ``final.json`` (and
    ``result.final``), with the training wall time of all calls and this call's."""
    from moim.train.tasks import task_of

    if task_of(cfg.env) == "grasp":
        from moim.grasp.evaluate import final_evaluation as grasp_final_evaluation

        result.final = grasp_final_evaluation(cfg.env, refs, result.run_dir)
    else:
        result.final = final_evaluation(env, result.run_dir, num_references=len(refs))
    stop = {"stopped": result.stopped} if result.stopped else {}
    write_json(
        result.run_dir / "final.json",
        {
            "env_steps": result.env_steps,
            "train_wall_time_s": train_wall_s,  # all calls that trained the policy
            "call_wall_time_s": result.wall_time_s,  # this call's
            "machine": machine(),
            **stop,
            **result.final,
        },
    )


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
