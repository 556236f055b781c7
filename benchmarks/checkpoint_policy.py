"""A run's checkpoint at a given env step as a policy folder, for evaluating a policy mid-run.

    python benchmarks/checkpoint_policy.py RUN STEPS OUT
    python -m moim.eval --run OUT --reference ...

A training run keeps its checkpoints (``RUN/checkpoints/<env steps>``) but writes
``policy.msgpack`` from the last one only. This writes the checkpoint at STEPS env steps to the
new folder OUT as a policy (``policy.msgpack``, ``policy.json``, the run's ``config.json``,
``references.json`` and learning curve), which ``python -m moim.eval`` evaluates like any run.
BENCHMARKS.md ("Smoothing the residual alone") uses it to compare a long run's policies at
several points of its training.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

from moim.errors import InputError, MoimError


def write_checkpoint_policy(run: Path, steps: int, out: Path) -> Path:
    """Write the checkpoint of ``run`` at ``steps`` env steps as a policy folder ``out``."""
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint

    from moim.train.policy_io import load_params, save_policy
    from moim.train.trainer import completed_checkpoints, load_checkpoint

    run = run.resolve()  # (orbax restores from absolute paths only)
    _, meta, config = load_params(run)  # checks that RUN is a finished run folder
    have = {int(p.name): p for p in completed_checkpoints(run)}
    if steps not in have:
        raise InputError(
            run / "checkpoints",
            f"no complete checkpoint at {steps:,} env steps; there are: "
            + (", ".join(f"{s}" for s in sorted(have)) or "none"),
        )
    if out.exists() and any(out.iterdir()):
        raise InputError(out, "the output folder exists and is not empty")
    params = load_checkpoint(ppo_checkpoint, have[steps])  # a damaged one: InputError
    out.mkdir(parents=True, exist_ok=True)
    for name in ("config.json", "references.json", "metrics.jsonl"):
        if (run / name).exists():
            shutil.copy(run / name, out / name)
    return save_policy(
        out,
        params,
        config=config,
        observation_size=meta["observation_size"],
        action_size=meta["action_size"],
        steps=steps,
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path, help="a finished training run folder")
    ap.add_argument("steps", type=int, help="env steps of the checkpoint (its folder name)")
    ap.add_argument("out", type=Path, help="new policy folder to write")
    args = ap.parse_args(argv)
    try:
        folder = write_checkpoint_policy(args.run, args.steps, args.out)
    except MoimError as e:
        print(f"checkpoint_policy: {e}", file=sys.stderr)
        return 2
    print(json.dumps({"policy": str(folder), "env_steps": args.steps}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
