"""The tasks ``moim.train`` trains: one env config, validator and builder per task.

* ``imitate`` -- :mod:`moim.envs` (presets ``improved`` and ``study``): track a reference.
* ``grasp`` -- :mod:`moim.grasp` (preset ``grasp``): track a reference with the gripper robot
  and pick up the object placed where the demonstrated hand closed.

An env config names its task in ``task`` (imitation configs, including those of runs made
before the key existed, have none and mean ``imitate``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from ml_collections import ConfigDict

from moim.errors import UnknownNameError

TASKS = ("imitate", "grasp")
# training presets -> (task, env preset of that task or None)
PRESETS = {
    "improved": ("imitate", "improved"),
    "study": ("imitate", "study"),
    "grasp": ("grasp", None),
}


def task_of(env_cfg: ConfigDict | dict) -> str:
    """The task of an env config ("imitate" when it names none)."""
    task = env_cfg.get("task", "imitate")
    if task not in TASKS:
        raise UnknownNameError("task", task, list(TASKS))
    return task


def env_config(preset: str) -> ConfigDict:
    """The env config of a training preset (``improved``, ``study`` or ``grasp``)."""
    if preset not in PRESETS:
        raise UnknownNameError("config preset", preset, list(PRESETS))
    task, env_preset = PRESETS[preset]
    if task == "grasp":
        from moim.grasp.config import default_config

        return default_config()
    from moim.envs.config import default_config

    return default_config(env_preset)


def validate_env(env_cfg: ConfigDict) -> None:
    """Validate an env config with its task's validator."""
    if task_of(env_cfg) == "grasp":
        from moim.grasp.config import validate
    else:
        from moim.envs.config import validate
    validate(env_cfg)


def make_env(env_cfg: ConfigDict, references: Sequence[Any]):
    """Build the Brax env of the config's task over ``references`` (objects or paths)."""
    if task_of(env_cfg) == "grasp":
        from moim.grasp.env import make_env as make_grasp_env

        return make_grasp_env(env_cfg, references)
    from moim.envs.imitation import make_env as make_imitation_env

    return make_imitation_env(env_cfg, references)
