"""Controllers to evaluate, and their rollouts: the only place eval touches envs and training.

A controller is a policy run folder (``moim.train.load_policy``) or ``pd_replay`` (the
reference angles sent straight to the position servos, ``moim.envs.rollout.replay_policy``).
Each is rolled out deterministically over every whole reference, from frame 0, in an env
built from the controller's own config, so a baseline runs under its own physics settings.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from moim.errors import InputError, MoimError
from moim.motion.reference import ReferenceMotion
from moim.motion.rollout import Rollout


class StageMissing(MoimError):
    """The env/train stage this needs is not in this checkout."""


def _import(module: str, names: Sequence[str]) -> list[Any]:
    try:
        mod = importlib.import_module(module)
        return [getattr(mod, n) for n in names]
    except (ModuleNotFoundError, AttributeError) as e:
        raise StageMissing(
            f"{module}.{'/'.join(names)} is not available in this checkout ({e}); evaluate "
            "saved rollouts with --rollout CONTROLLER=FILE.npz instead"
        ) from None


def prepare_runtime() -> None:
    """Process setup before JAX initialises (XLA flags for fast MJX on CPU, MUJOCO_GL)."""
    try:
        from moim.train.runtime import configure
    except ModuleNotFoundError:
        return
    configure("auto")


@dataclass
class PolicyRun:
    """A loaded policy: ``policy_fn`` plus the run's config (``env`` holds the env config)."""

    path: Path
    policy_fn: Any
    config: Any

    @property
    def env_config(self) -> Any:
        cfg = self.config
        return cfg["env"] if hasattr(cfg, "keys") and "env" in cfg else cfg


def load_run(path: Path) -> PolicyRun:
    """Load a run folder or policy; missing/corrupt ones raise InputError naming the path."""
    if not path.exists():
        raise InputError(path, "policy or run folder does not exist")
    try:
        (load_policy,) = _import("moim.train", ["load_policy"])
    except StageMissing:  # the package may not re-export it yet
        (load_policy,) = _import("moim.train.policy_io", ["load_policy"])
    try:
        policy_fn, config = load_policy(path)
    except MoimError:
        raise
    except Exception as e:  # unreadable checkpoint: name the path, never a deep traceback
        raise InputError(path, f"cannot load the policy ({type(e).__name__}: {e})") from None
    return PolicyRun(path=path, policy_fn=policy_fn, config=config)


def env_config(run: PolicyRun, resample: bool = False) -> Any:
    """The env config of ``run`` for evaluation: no training augmentation; with
    ``resample``, references of another dt are resampled."""
    from moim.config import apply_overrides

    cfg = run.env_config
    if "augment_copies" in cfg.reference:
        cfg = apply_overrides(cfg, {"reference.augment_copies": 0})
    if resample:
        cfg = apply_overrides(cfg, {"reference.resample": True})
    return cfg


def make_env(
    run: PolicyRun, env_config: Any, refs: Sequence[ReferenceMotion], paths: Sequence[Path]
):
    """The env for ``env_config`` over ``refs``; bad references raise InputError naming them,
    a run config this moim's env cannot read raises InputError naming the run."""
    (env_cls,) = _import("moim.envs.imitation", ["ImitationEnv"])
    try:
        return env_cls(env_config, list(refs), [str(p) for p in paths])
    except MoimError:
        raise
    except (KeyError, AttributeError, TypeError, ValueError) as e:
        raise InputError(
            run.path / "config.json",
            f"this env config cannot be used by this "
            f"moim's env ({type(e).__name__}: {e}); was the run made by another "
            "version?",
        ) from None


def rollouts(env, policy_fn, names: Sequence[str], controller: str) -> dict[str, Rollout]:
    """Deterministic rollouts of ``policy_fn`` over each whole reference of ``env``."""
    (rollout,) = _import("moim.envs.rollout", ["rollout"])
    out = {}
    for i, name in enumerate(names):
        r = rollout(
            env, policy_fn, reference_index=i, start_frame=0, num_steps=None, deterministic=True
        )
        r.meta.update(controller=controller, reference_name=name)
        out[name] = r
    return out


def replay_fn(env):
    """The PD replay baseline's policy function for ``env``."""
    (replay_policy,) = _import("moim.envs.rollout", ["replay_policy"])
    return replay_policy(env)
