"""Thin orchestration around ``brax.training.agents.ppo.train``.

A run folder holds ``config.json`` (the full config), ``references.json``, ``metrics.jsonl``
(one line per evaluation), TensorBoard events (``tb/``), orbax checkpoints
(``checkpoints/<env steps>/``, Brax's PPO format) and the final ``policy.msgpack`` +
``policy.json``.

Training runs in *segments* of ``train.checkpoint_every`` env steps: each segment is one
``ppo.train`` call started from the previous segment's checkpoint (parameters and
observation normaliser; Adam moments restart) with seed ``train.seed + segment``; the first
segment starts from Brax's own initialisation with seed ``train.seed``. A run killed and
resumed with ``--resume`` restarts after its last complete checkpoint and so reproduces the
uninterrupted run exactly. (Runs of earlier versions also saved the initial parameters as
checkpoint 0, which cost a second compilation of every program; it is still honoured.)

``train.time_limit_s`` (> 0) bounds the training's wall time: at the first evaluation past
it the run stops, saves that evaluation's parameters as a checkpoint at its step and as the
policy, and ``final.json`` says ``"stopped": "time_limit"``. Such a checkpoint lies inside a
segment, so ``--resume`` (which continues from segment ends) does not start from it.

A resume may lengthen (or shorten) the run with another ``ppo.num_timesteps`` and set another
``train.time_limit_s`` (a budget of that call), ``train.final_rollout`` or
``train.log_every`` (:data:`RESUME_KEYS`); any other change is an error. Lengthening a run
that ended at a segment end continues exactly as an uninterrupted run of the new length.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from ml_collections import ConfigDict

from moim.config import flat_items
from moim.errors import ConfigError, InputError
from moim.io import write_json
from moim.motion.reference import ReferenceMotion
from moim.train.config import steps_per_update, validate
from moim.train.policy_io import network_factory, save_policy
from moim.train.run_log import RunLogger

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
    """Complete checkpoint folders of a run, oldest first."""
    root = run_dir / "checkpoints"
    if not root.exists():
        return []
    return sorted(p for p in root.iterdir() if p.is_dir() and (p / _CKPT_DONE).exists())


def _checkpoints(run_dir: Path, bounds: Sequence[int]) -> list[Path]:
    """Complete checkpoints at 0 and at the segment bounds of the plan, oldest first (a
    kill mid-segment leaves none for that segment)."""
    return [c for c in completed_checkpoints(run_dir) if int(c.name) in (0, *bounds)]


def segment_plan(cfg: ConfigDict) -> list[int]:
    """Env steps of each ppo.train call (multiples of the steps per PPO update)."""
    per = steps_per_update(cfg)
    seg = max(1, math.ceil(cfg.train.checkpoint_every / per)) * per
    total = max(1, math.ceil(cfg.ppo.num_timesteps / per)) * per
    plan = [seg] * (total // seg)
    if total % seg:
        plan.append(total % seg)
    return plan


# what a resumed run may change: its length and the wall-clock budget / reporting of this call
RESUME_KEYS = (
    "ppo.num_timesteps",
    "train.time_limit_s",
    "train.final_rollout",
    "train.log_every",
)


def _check_extension(saved: ConfigDict, cfg: ConfigDict, run_dir: Path) -> None:
    """A run resumed with another ppo.num_timesteps keeps its segment ends: each complete
    checkpoint at a segment end of the old plan must be one of the new plan."""
    old = {int(b) for b in np.cumsum(segment_plan(saved))}
    new = {int(b) for b in np.cumsum(segment_plan(cfg))}
    for ckpt in completed_checkpoints(run_dir):
        at = int(ckpt.name)
        if at in old and at not in new:
            raise ConfigError(
                f"{run_dir}: cannot resume with ppo.num_timesteps={cfg.ppo.num_timesteps}: "
                f"the checkpoint at {at} env steps ends a segment of the run but none of the "
                f"new plan (segment ends every {segment_plan(cfg)[0]} steps); use a multiple "
                "of train.checkpoint_every"
            )


def _prepare_run_dir(
    cfg: ConfigDict, run_dir: Path, refs: Sequence[str], resume: bool
) -> ConfigDict:
    cfg_path = run_dir / "config.json"
    if cfg_path.exists():
        if not resume:
            raise InputError(
                run_dir,
                "run folder already exists; pass --resume to continue it or choose another --out",
            )
        saved = ConfigDict(json.loads(cfg_path.read_text()))
        a, b = flat_items(saved), flat_items(cfg)
        missing = object()
        changed = [k for k in sorted(a.keys() | b.keys()) if a.get(k, missing) != b.get(k, missing)]
        fixed = [k for k in changed if k not in RESUME_KEYS]
        if fixed:
            raise ConfigError(
                f"{cfg_path}: --resume continues the run's own config; the one given differs "
                f"in {', '.join(fixed)} (a resume may change only {', '.join(RESUME_KEYS)})"
            )
        refs_path = run_dir / "references.json"
        trained = json.loads(refs_path.read_text()) if refs_path.exists() else list(refs)
        if trained != list(refs):
            raise InputError(
                refs_path,
                f"the run was trained on {', '.join(trained)}; resume it with the same "
                f"references (--reference), not {', '.join(refs)}",
            )
        if changed:
            _check_extension(saved, cfg, run_dir)
            write_json(cfg_path, json.loads(cfg.to_json()))
        return cfg
    write_json(cfg_path, json.loads(cfg.to_json()))
    write_json(run_dir / "references.json", list(refs))
    return cfg


def train(
    cfg: ConfigDict,
    references: Sequence[ReferenceMotion | str | Path],
    run_dir: str | Path,
    *,
    resume: bool = False,
    max_segments: int | None = None,
    progress: bool = True,
) -> TrainResult:
    """Train a PPO policy on ``references``; write everything into ``run_dir``.

    ``max_segments`` stops after that many segments of this call (tests use it to simulate a
    kill). Call :func:`moim.compat.install` and set XLA flags before (``moim.train.cli`` does).
    """
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint
    from brax.training.agents.ppo import train as ppo

    from moim.envs.wrappers import wrap_for_training
    from moim.train.tasks import make_env, task_of

    validate(cfg)
    run_dir = Path(run_dir).resolve()  # orbax needs absolute checkpoint paths
    names = [r.source if isinstance(r, ReferenceMotion) else str(r) for r in references]
    cfg = _prepare_run_dir(cfg, run_dir, names, resume)
    refs = [r if isinstance(r, ReferenceMotion) else str(r) for r in references]
    env = make_env(cfg.env, refs)
    plan = segment_plan(cfg)
    bounds = [int(b) for b in np.cumsum(plan)]
    done = _checkpoints(run_dir, bounds)
    first = sum(int(c.name) > 0 for c in done)  # segments already complete
    step = bounds[first - 1] if first else 0
    logger = RunLogger(
        run_dir,
        total_steps=bounds[-1],
        start_step=step,
        reward_names=env.reward_names,
        progress=progress,
    )
    p = cfg.ppo
    factory = network_factory(p.network)
    ckpt_cfg = ppo_checkpoint.network_config(
        observation_size=env.observation_size,
        action_size=env.action_size,
        normalize_observations=p.normalize_observations,
        network_factory=factory,
    )
    k = int(cfg.train.evals_per_segment)
    evals = 1 if k <= 1 else k + 1  # k > 1: Brax adds an evaluation at the segment start
    time_limit = float(cfg.train.get("time_limit_s", 0.0))
    latest: dict[str, Any] = {}  # the parameters of the last evaluation point of the segment

    def keep_params(seg_step, _make_policy, params):
        latest.update(step=int(seg_step), params=params)

    def report(seg_step, metrics):
        logger.progress_fn(seg_step, metrics)
        # evaluation metrics come right after keep_params saw that step's parameters
        at_eval = any(str(key).startswith("eval/") for key in metrics)
        past = time_limit > 0 and time.time() - t0 > time_limit
        if at_eval and past and int(seg_step) > 0 and latest.get("step") == int(seg_step):
            raise _TimeLimitReached

    stopped = None
    t0 = time.time()
    try:
        for seg in range(first, len(plan)):
            if max_segments is not None and seg - first >= max_segments:
                break
            logger.begin_segment(step)
            latest.clear()
            _, params, _ = ppo.train(
                environment=env,
                num_timesteps=plan[seg],
                num_evals=evals,
                episode_length=int(cfg.env.episode_length),
                wrap_env_fn=wrap_for_training,
                num_envs=p.num_envs,
                unroll_length=p.unroll_length,
                batch_size=p.batch_size,
                num_minibatches=p.num_minibatches,
                num_updates_per_batch=p.num_updates_per_batch,
                learning_rate=p.learning_rate,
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
                restore_params=ppo_checkpoint.load(done[-1]) if done else None,
                log_training_metrics=True,
                training_metrics_steps=int(cfg.train.log_every),
                progress_fn=report,
                policy_params_fn=keep_params,
                # pmap, not jit(vmap): the reset states then have the types of the training
                # step's outputs, so the step compiles once, not twice
                use_pmap_on_reset=True,
            )
            step += plan[seg]
            ppo_checkpoint.save(run_dir / "checkpoints", step, params, ckpt_cfg)
            done = _checkpoints(run_dir, bounds)
            logger.end_segment(step)
            del params
    except _TimeLimitReached:
        step += latest["step"]
        stopped = "time_limit" if step < bounds[-1] else None  # None: it was the last evaluation
        ppo_checkpoint.save(run_dir / "checkpoints", step, latest["params"], ckpt_cfg)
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
            {"env_steps": step, "train_wall_time_s": wall, **stop, **result.final},
        )
    return result


def final_evaluation(env, run_dir: Path, num_references: int | None = None) -> dict[str, Any]:
    """Deterministic full-clip rollouts of the saved policy and of the PD replay baseline:
    mean end-effector error [m], MPJPE over links [m] and mean |joint error| [rad]."""
    from moim.envs.rollout import replay_policy, rollout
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
                "steps": ro.num_steps,
            }
        out["references"].append(row)
    return out
