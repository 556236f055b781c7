"""Imitate-and-grasp: the iiwa with a parallel-jaw gripper tracks a reference motion and picks
up the object placed where the demonstrated hand closed.

* :mod:`moim.grasp.assets` -- every path and MJCF name of the gripper robot (one place).
* :mod:`moim.grasp.scene` -- object parameters, validation, randomisation, placement and
  the compiled grasp scene.
* :mod:`moim.grasp.detection` -- grasp detection for MuJoCo C data and (pure JAX) mjx.Data.
* :mod:`moim.grasp.scripted` -- a scripted pick (IK + servos) in MuJoCo C.
* :mod:`moim.grasp.env` -- the MJX imitate-and-grasp environment (Brax ``Env``), trained by
  ``moim train --config grasp`` (:mod:`moim.train.tasks`).
* :mod:`moim.grasp.evaluate` -- held-out placements: grasp-and-carry success, drops,
  tracking error while carrying, placement error (``moim eval`` on a grasp run).
* :mod:`moim.grasp.render` -- the MP4 of one grasp episode.

Heavy imports (jax, mjx, brax) live in ``detection``/``env`` only.
"""
