"""Run an exported policy outside moim's JAX stack: NumPy + onnxruntime only.

``load_policy(DIR)`` reads a folder written by ``moim export RUN -o DIR`` (``policy.onnx``,
``normalizer.json``, ``policy.json``); ``Controller(policy, q_ref)`` turns measured joint
angles and velocities into servo targets once per control period (:mod:`.controller`).
The cross-simulator checks (``python -m moim.eval --sim mujoco|pybullet``) run it too.
"""

from moim.deploy.controller import Controller
from moim.deploy.kinematics import Chain
from moim.deploy.policy import DeployedPolicy, load_policy

__all__ = ["Chain", "Controller", "DeployedPolicy", "load_policy"]
