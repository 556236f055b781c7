"""Retargeting: :class:`moim.motion.HumanMotion` -> :class:`moim.motion.ReferenceMotion`.

``retarget(motion, mode="improved")`` runs one of two pipelines:

* ``faithful`` -- the study (FACTS.md steps 3-6): base matching (:mod:`.base_matching`),
  link rescaling (:mod:`.rescale`), wrist path upsampled to 2048 frames, wrist-only mink IK
  (:mod:`.ik_faithful`), jump interpolation (:mod:`.densify`), LOWESS (:mod:`.smoothing`),
  one row per 20/240 s; joint limits enforced (the study did not).
* ``improved`` -- the whole arm: body-frame mapping (:mod:`.body_frame`), zero-phase
  low-pass, physical timing with an automatic slow-down to respect velocity limits
  (:mod:`.timing`), elbow + wrist mink IK with position and velocity limits
  (:mod:`.ik_improved`, :mod:`.limits`).

Both store the full settings and the quality report (:mod:`.quality`) in the result. Heavy
imports (mink, MuJoCo) happen on first call, so ``moim --help`` stays fast.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from moim.retarget.settings import MODES, default_config, make_config, supported_robots

if TYPE_CHECKING:
    from moim.motion.human import HumanMotion
    from moim.motion.reference import ReferenceMotion

__all__ = ["MODES", "default_config", "make_config", "retarget", "supported_robots"]


def retarget(
    motion: HumanMotion,
    mode: str = "improved",
    robot: str = "iiwa14",
    overrides: dict[str, Any] | list[str] | None = None,
    stats: dict[str, Any] | None = None,
) -> ReferenceMotion:
    """Retarget ``motion`` onto ``robot``.

    ``overrides``: dotted-key settings (``{"timing.dt": 0.01}`` or ``["timing.dt=0.01"]``)
    applied to ``default_config(mode)``. ``stats``: if given, filled with timing numbers
    (``ik_frames``, ``ik_seconds``, ``ik_iterations``), which are kept out of the result so
    that it is deterministic.
    """
    from moim.retarget import pipeline

    cfg = make_config(mode, robot, overrides)  # validated: bad settings fail before any work
    run = pipeline.retarget_faithful if mode == "faithful" else pipeline.retarget_improved
    return run(motion, cfg, {} if stats is None else stats)
