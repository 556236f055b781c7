"""The segment plan of a run and its checkpoints.

A run trains in *segments*: each is one ``ppo.train`` call of about
``train.checkpoint_every`` env steps, whole PPO updates per evaluation, ending with a
checkpoint (``checkpoints/<env steps>/``, Brax's format). Segment ``k`` starts from the
checkpoint before it (the first from Brax's own initialisation) with seed
``train.seed + k``, so a run killed and resumed restarts after its last complete checkpoint
and ends exactly as the uninterrupted run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from ml_collections import ConfigDict

from moim.errors import InputError
from moim.train.config import steps_per_update

_CKPT_DONE = "ppo_network_config.json"  # written last by brax's checkpoint.save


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


def plan_checkpoints(run_dir: Path, bounds: list[int]) -> list[Path]:
    """Complete checkpoints at 0 and at the segment ends ``bounds`` [env steps], oldest first
    (a kill mid-segment leaves none for that segment; runs of earlier versions saved the
    initial parameters as checkpoint 0)."""
    return [c for c in completed_checkpoints(run_dir) if int(c.name) in (0, *bounds)]


@dataclass(frozen=True)
class SegmentStart:
    """Where a call to the trainer starts in its run's plan."""

    plan: list[int]  # env steps of each segment
    bounds: list[int]  # env steps at each segment's end
    first: int  # the first segment to train (len(plan): none left)
    step: int  # env steps trained before it
    restore: Path | None  # the checkpoint it starts from; None: Brax's initialisation


def plan_start(cfg: ConfigDict, run_dir: Path) -> SegmentStart:
    """The plan of ``cfg`` and the first segment without a complete checkpoint in ``run_dir``."""
    plan = segment_plan(cfg)
    bounds = [int(b) for b in np.cumsum(plan)]
    have = {int(c.name): c for c in plan_checkpoints(run_dir, bounds)}
    first = max((i + 1 for i, b in enumerate(bounds) if b in have), default=0)
    step = bounds[first - 1] if first else 0
    return SegmentStart(plan, bounds, first, step, have.get(step, have.get(0)))


def load_checkpoint(ppo_checkpoint, path: Path):
    """A checkpoint's parameters (``ppo_checkpoint``: Brax's PPO checkpoint module); an
    unreadable one is an InputError naming it."""
    try:
        return ppo_checkpoint.load(path)
    except Exception as e:  # orbax/msgpack errors of a damaged checkpoint
        raise InputError(
            path,
            f"cannot restore the checkpoint ({type(e).__name__}: {e}); remove this folder "
            "to resume from the checkpoint before it",
        ) from None
