"""The MJX imitation environment (pure JAX, Brax ``Env``): an arm tracks reference motions.

``make_env(default_config("improved"), ["ref.npz"])``; see :mod:`moim.envs.config` for the
settings, :mod:`moim.envs.rollout` for evaluation rollouts.
"""

from moim.envs.config import default_config
from moim.envs.imitation import ImitationEnv, make_env

__all__ = ["ImitationEnv", "default_config", "make_env"]
