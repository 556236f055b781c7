"""Progress of a training run: ``metrics.jsonl``, TensorBoard events and a tqdm bar.

Brax calls ``progress_fn(step, metrics)`` with ``episode/...`` training metrics every
``train.log_every`` env steps and ``eval/...`` metrics at each evaluation; steps are counted
from the start of the segment, so the logger adds the segment's offset. The bar moves at
each of them, and at an epoch whose evaluation waits for its program (``epoch_end``).
Episode sums of per-step metrics are turned into per-step means (``ee_error_m`` is then the
mean distance [m] between reference and robot end-effector over the evaluation episodes).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

# per-step means logged when the env reports them (imitation; grasp adds the last four)
_PER_STEP = (
    "ee_error_m",
    "elbow_error_m",
    "joint_error_rad",
    "success",
    "grasped",
    "dropped",
    "place_error_m",
    "diverged",
)


def _drop_rows_after(path: Path, step: int) -> None:
    """A resumed run continues from ``step``: the evaluations a killed or retrained segment
    logged past it are left out (they are logged again), so ``metrics.jsonl`` reads like the
    log of an uninterrupted run. Unreadable lines are kept as they are."""
    if not path.exists():
        return
    lines = path.read_text().splitlines(keepends=True)

    def keep(line: str) -> bool:
        try:
            return int(json.loads(line).get("steps", 0)) <= step
        except (ValueError, TypeError, AttributeError):
            return True

    kept = [line for line in lines if keep(line)]
    if len(kept) != len(lines):
        from moim.io import atomic_write

        atomic_write(path, lambda tmp: tmp.write_text("".join(kept)))


class RunLogger:
    def __init__(
        self,
        run_dir: Path,
        total_steps: int,
        start_step: int,
        reward_names: tuple[str, ...],
        progress: bool = True,
        wall_offset_s: float = 0.0,
    ):
        """``wall_offset_s``: training wall time before this call (a resume), so that
        ``wall_time_s`` in metrics.jsonl counts over the whole run as wall_times.json does."""
        from tensorboardX import SummaryWriter
        from tqdm import tqdm

        self.run_dir = run_dir
        self.reward_names = reward_names
        self._offset = start_step
        self._t0 = time.time() - wall_offset_s
        _drop_rows_after(run_dir / "metrics.jsonl", start_step)
        self._jsonl = open(run_dir / "metrics.jsonl", "a")  # noqa: SIM115 (closed in close())
        self._tb = SummaryWriter(str(run_dir / "tb"))
        self._bar = tqdm(
            total=total_steps,
            initial=start_step,
            unit="step",
            unit_scale=True,
            dynamic_ncols=True,
            disable=not progress,
            desc="train",
        )
        self.last: dict[str, Any] = {}

    def begin_segment(self, offset: int) -> None:
        self._offset = offset

    def end_segment(self, step: int) -> None:
        self._advance(step)

    def progress_fn(self, step: int, metrics: dict[str, Any], at: float | None = None) -> None:
        """Log Brax's metrics at segment step ``step``; an evaluation row's ``wall_time_s`` is
        that of ``at`` (a ``time.time()`` value, default now)."""
        gstep = self._offset + int(step)
        m = {k: float(np.asarray(v)) for k, v in metrics.items() if np.size(v) == 1}
        if any(k.startswith("eval/") for k in m):
            self._eval(gstep, m, time.time() if at is None else at)
        else:
            self._training(gstep, m)

    def epoch_end(self, step: int, metrics: dict[str, Any]) -> None:
        """An epoch ended at segment step ``step`` whose evaluation waits for its program
        (compiling on the evaluation thread): the bar shows its steps and Brax's training
        rate now; its row comes with the evaluation."""
        gstep = self._offset + int(step)
        self._advance(gstep)
        sps = float(np.asarray(metrics.get("training/sps", 0.0)))
        self._bar.set_postfix(eval="compiling", sps=f"{sps:.0f}")

    def _advance(self, gstep: int) -> None:
        self._bar.update(max(0, min(gstep, self._bar.total) - self._bar.n))

    def _training(self, gstep: int, m: dict[str, float]) -> None:
        length = m.get("episode/length", 0.0)
        ee = m.get("episode/ee_error_m", float("nan")) / length if length else float("nan")
        for k, v in m.items():
            self._tb.add_scalar(k, v, gstep)
        self._advance(gstep)
        self._bar.set_postfix(
            ee_cm=f"{100 * ee:.1f}", ep_len=f"{length:.0f}", sps=f"{m.get('episode/sps', 0):.0f}"
        )

    def _eval(self, gstep: int, m: dict[str, float], at: float) -> None:
        length = max(m.get("eval/avg_episode_length", 1.0), 1.0)
        line: dict[str, Any] = {
            "steps": gstep,
            "wall_time_s": round(at - self._t0, 2),
            "steps_per_s": m.get("training/sps"),
            "episode_length": length,
            "episode_reward": m.get("eval/episode_reward"),
        }
        for name in _PER_STEP:
            if f"eval/episode_{name}" in m:
                line[name] = m[f"eval/episode_{name}"] / length
        line["reward"] = {
            n: m.get(f"eval/episode_reward/{n}", 0.0) / length for n in self.reward_names
        }
        for k, v in m.items():
            self._tb.add_scalar(k, v, gstep)
        self._tb.add_scalar("eval/ee_error_m_per_step", line.get("ee_error_m", 0.0), gstep)
        self._jsonl.write(json.dumps(line) + "\n")
        self._jsonl.flush()
        self.last = line
        self._advance(gstep)
        self._bar.set_postfix(
            ee_cm=f"{100 * line.get('ee_error_m', float('nan')):.1f}",
            ep_len=f"{length:.0f}",
            sps=f"{line['steps_per_s'] or 0:.0f}",
        )

    def close(self) -> None:
        self._bar.close()
        self._tb.close()
        self._jsonl.close()
