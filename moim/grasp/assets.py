"""The gripper robot's files and MJCF names, read once from ``assets/iiwa_gripper_mjcf``.

The generator ``tools/convert_iiwa_gripper.py`` writes these names into ``robot.json``
(keys ``mjcf``, ``gripper`` and ``grasp_scene``); code reads them here and nowhere else.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from moim.errors import InputError
from moim.robots import get_robot

ROBOT = "iiwa14_gripper"
# Robots whose references carry over unchanged (same 7 arm joints and sites).
COMPATIBLE_ROBOTS = ("iiwa14", "iiwa14_gripper")


@dataclass(frozen=True)
class GripperAssets:
    """Paths and names of the gripper robot; distances [m], forces [N]."""

    name: str  # robot name in the registry
    folder: Path
    grasp_scene: Path  # MuJoCo C scene: arm meshes + primitive gripper, table, object
    grasp_scene_mjx: Path  # MJX scene: primitive capsules, contacts only between pairs
    robot: Path  # arm + gripper, no scene
    actuator: str  # gripper position actuator (ctrl = mean finger opening [m])
    finger_joints: tuple[str, str]  # (left, right) slide joints [m]
    left_pads: tuple[str, ...]  # collision geoms of the left finger
    right_pads: tuple[str, ...]
    palm_geom: str
    grasp_site: str  # between the finger pads, on the gripper axis
    ctrl_open: float  # [m]
    ctrl_closed: float  # [m]
    force_limit: float  # [N] on the tendon (half per finger)
    table_geom: str
    object_body: str
    object_geom: str
    object_joint: str
    table_height: float  # [m] in the scene files (tasks move it)


@cache
def gripper_assets(name: str = ROBOT) -> GripperAssets:
    """Read the ``gripper`` and ``grasp_scene`` blocks of the robot's ``robot.json``."""
    spec = get_robot(name)
    path = spec.folder / "robot.json"
    raw = json.loads(path.read_text())
    for key in ("gripper", "grasp_scene"):
        if key not in raw:
            raise InputError(path, f"robot {name!r} has no {key!r} block (not a gripper robot)")
    g, s, mj = raw["gripper"], raw["grasp_scene"], raw["mjcf"]
    return GripperAssets(
        name=spec.name,
        folder=spec.folder,
        grasp_scene=spec.folder / mj["grasp_scene"],
        grasp_scene_mjx=spec.folder / mj["grasp_scene_mjx"],
        robot=spec.folder / mj["robot"],
        actuator=g["actuator"],
        finger_joints=tuple(g["joints"]),
        left_pads=tuple(g["finger_geoms"]["left"]),
        right_pads=tuple(g["finger_geoms"]["right"]),
        palm_geom=g["palm_geom"],
        grasp_site=g["grasp_site"],
        ctrl_open=float(g["ctrl_open_m"]),
        ctrl_closed=float(g["ctrl_closed_m"]),
        force_limit=float(g["force_limit_n"]),
        table_geom=s["table_geom"],
        object_body=s["object_body"],
        object_geom=s["object_geom"],
        object_joint=s["object_joint"],
        table_height=float(s["table_height_m"]),
    )
