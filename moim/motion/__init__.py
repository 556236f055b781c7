"""The files stages hand to each other: HumanMotion (human arm) and ReferenceMotion (robot)."""

from moim.motion.human import ARM_CHAIN, HumanMotion
from moim.motion.reference import ReferenceMotion

__all__ = ["ARM_CHAIN", "HumanMotion", "ReferenceMotion"]
