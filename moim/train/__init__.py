"""Brax PPO training of tracking policies: ``python -m moim.train`` / ``moim train``.

:func:`moim.train.trainer.train` runs it; :func:`load_policy` reads a run or policy folder.
"""

from moim.train.policy_io import load_policy

__all__ = ["load_policy"]
