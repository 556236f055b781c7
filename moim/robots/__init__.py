"""Robots are data: each folder ``assets/<folder>/`` with a ``robot.json`` is one robot.

``robot.json`` keys: ``name``, ``mjcf`` (``robot``, ``mjx``, ``scene``, ``scene_ghost`` file
names in that folder), ``joints``, ``actuators``, ``joint_limits_rad`` (J, 2),
``velocity_limits_deg_s`` (J,), ``torque_limits_nm`` (J,), ``sites`` (role -> MJCF site
name, roles ``shoulder``, ``elbow``, ``wrist``, ``ee``), ``link_bodies``, ``ghost_prefix``,
``link_lengths_m`` (``base_to_shoulder``, ``upper_arm``, ``forearm``, ``wrist_to_flange``),
and optionally ``study`` (the study's own numbers for this robot) and ``sources``.

Adding an arm = adding a folder; no code changes.
"""

from moim.robots.registry import RobotSpec, available_robots, get_robot

__all__ = ["RobotSpec", "available_robots", "get_robot"]
