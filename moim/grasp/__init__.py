"""Imitate-and-grasp: the iiwa with a parallel-jaw gripper tracks a reference motion and picks
up the object placed where the demonstrated hand closed.

* :mod:`moim.grasp.assets` -- every path and MJCF name of the gripper robot (one place).
* :mod:`moim.grasp.scene` -- object parameters, validation, randomisation, placement and
  the compiled grasp scene.
* :mod:`moim.grasp.detection` -- grasp detection for MuJoCo C data and (pure JAX) mjx.Data.
* :mod:`moim.grasp.scripted` -- a scripted pick (IK + servos) in MuJoCo C.
* :mod:`moim.grasp.env` -- the MJX imitate-and-grasp environment (Brax ``Env``).

Heavy imports (jax, mjx, brax) live in ``detection``/``env`` only.
"""
