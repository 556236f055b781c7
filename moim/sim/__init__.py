"""Other simulators than the one the policy was trained in: MuJoCo C and PyBullet.

``python -m moim.eval --sim mujoco|pybullet`` plays an exported policy through
:class:`moim.deploy.Controller` (:mod:`.rollout`) in :mod:`.mujoco_sim` (the robot's MJCF at
1 kHz) or :mod:`.pybullet_sim` (the study's iiwa URDF), with the latency, sensor noise and
gain errors of :mod:`.config` (``--set deploy.latency_s=0.02``).
"""
