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

from moim.retarget.settings import MODES, default_config

if TYPE_CHECKING:
    from moim.motion.human import HumanMotion
    from moim.motion.reference import ReferenceMotion

__all__ = ["MODES", "default_config", "retarget"]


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
    from moim.config import apply_overrides
    from moim.errors import ConfigError
    from moim.retarget import pipeline
    from moim.robots import get_robot

    get_robot(robot)  # unknown names -> the list of known robots
    cfg = apply_overrides(default_config(mode), {"robot": robot})
    if overrides:
        cfg = apply_overrides(cfg, overrides)
    for key, want in (("mode", mode), ("robot", robot)):
        if cfg[key] != want:
            raise ConfigError(f"set {key!r} with the {key} argument (--{key}), not as an override")
    run = pipeline.retarget_faithful if mode == "faithful" else pipeline.retarget_improved
    return run(motion, cfg, {} if stats is None else stats)
