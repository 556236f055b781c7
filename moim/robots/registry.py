"""The robot registry: a plain dict built from ``assets/*/robot.json`` on first use."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from moim.errors import InputError, UnknownNameError
from moim.paths import ASSETS_DIR

SITE_ROLES = ("shoulder", "elbow", "wrist", "ee")
MJCF_ROLES = ("robot", "mjx", "scene", "scene_ghost")


@dataclass(frozen=True)
class RobotSpec:
    """What moim knows about one arm. Angles [rad], speeds [rad/s], torques [N m], lengths [m]."""

    name: str
    folder: Path
    mjcf: dict[str, Path]
    joints: tuple[str, ...]
    actuators: tuple[str, ...]
    joint_limits: np.ndarray  # (J, 2) [rad]
    velocity_limits: np.ndarray  # (J,) [rad/s]
    torque_limits: np.ndarray  # (J,) [N m]
    sites: dict[str, str]  # role -> site name
    link_bodies: tuple[str, ...]
    ghost_prefix: str
    link_lengths: dict[str, float]  # base_to_shoulder, upper_arm, forearm, wrist_to_flange
    study: dict[str, Any] = field(default_factory=dict)
    acceleration_limits: np.ndarray | None = None  # (J,) [rad/s^2], None: not in robot.json
    jerk_limits: np.ndarray | None = None  # (J,) [rad/s^3], None: not in robot.json

    @property
    def num_joints(self) -> int:
        return len(self.joints)

    def model_path(self, role: str = "robot") -> Path:
        """Path of the MJCF for ``role`` (robot, mjx, scene, scene_ghost)."""
        if role not in self.mjcf:
            raise UnknownNameError("MJCF role", role, list(self.mjcf))
        return self.mjcf[role]

    def load_model(self, role: str = "robot"):
        """Compile the MJCF for ``role`` into an ``mujoco.MjModel``."""
        import mujoco

        return mujoco.MjModel.from_xml_path(str(self.model_path(role)))

    @property
    def site_names(self) -> tuple[str, ...]:
        """MJCF site names in role order (shoulder, elbow, wrist, ee)."""
        return tuple(self.sites[r] for r in SITE_ROLES)


def _load_spec(path: Path) -> RobotSpec:
    try:
        raw = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise InputError(path, f"cannot read robot description: {e}") from None
    need = (
        "name",
        "mjcf",
        "joints",
        "actuators",
        "joint_limits_rad",
        "velocity_limits_deg_s",
        "torque_limits_nm",
        "sites",
        "link_bodies",
        "link_lengths_m",
    )
    missing = [k for k in need if k not in raw]
    if missing:
        raise InputError(path, f"robot description lacks keys {missing}")
    j = len(raw["joints"])
    limits = np.asarray(raw["joint_limits_rad"], float)
    if limits.shape != (j, 2) or not (limits[:, 0] < limits[:, 1]).all():
        raise InputError(path, f"joint_limits_rad must be ({j}, 2) with lower < upper")
    for key in ("velocity_limits_deg_s", "torque_limits_nm", "actuators"):
        if len(raw[key]) != j:
            raise InputError(path, f"{key} has {len(raw[key])} entries for {j} joints")
    optional = {}
    for key in ("acceleration_limits_rad_s2", "jerk_limits_rad_s3"):
        if key in raw:
            v = np.asarray(raw[key], float)
            if v.shape != (j,) or not (np.isfinite(v) & (v > 0)).all():
                raise InputError(path, f"{key} must be {j} numbers > 0, got {raw[key]!r}")
            optional[key] = v
    missing_roles = [r for r in SITE_ROLES if r not in raw["sites"]]
    if missing_roles:
        raise InputError(path, f"sites lacks roles {missing_roles}")
    mjcf = {}
    for role in MJCF_ROLES:
        if role not in raw["mjcf"]:
            raise InputError(path, f"mjcf lacks role {role!r}")
        f = path.parent / raw["mjcf"][role]
        if not f.exists():
            raise InputError(path, f"mjcf {role!r} file {f.name} does not exist")
        mjcf[role] = f
    return RobotSpec(
        name=raw["name"],
        folder=path.parent,
        mjcf=mjcf,
        joints=tuple(raw["joints"]),
        actuators=tuple(raw["actuators"]),
        joint_limits=limits,
        velocity_limits=np.deg2rad(np.asarray(raw["velocity_limits_deg_s"], float)),
        torque_limits=np.asarray(raw["torque_limits_nm"], float),
        sites=dict(raw["sites"]),
        link_bodies=tuple(raw["link_bodies"]),
        ghost_prefix=raw.get("ghost_prefix", "ghost_"),
        link_lengths={k: float(v) for k, v in raw["link_lengths_m"].items()},
        study=raw.get("study", {}),
        acceleration_limits=optional.get("acceleration_limits_rad_s2"),
        jerk_limits=optional.get("jerk_limits_rad_s3"),
    )


@cache
def _registry(assets_dir: Path = ASSETS_DIR) -> dict[str, RobotSpec]:
    robots: dict[str, RobotSpec] = {}
    for f in sorted(assets_dir.glob("*/robot.json")):
        spec = _load_spec(f)
        if spec.name in robots:
            raise InputError(
                f, f"robot name {spec.name!r} already defined in {robots[spec.name].folder}"
            )
        robots[spec.name] = spec
    return robots


def available_robots() -> list[str]:
    """Names of every robot under ``assets/``."""
    return sorted(_registry())


def get_robot(name: str = "iiwa14") -> RobotSpec:
    """Look up a robot by name; unknown names get the list of known ones."""
    reg = _registry()
    if name not in reg:
        raise UnknownNameError("robot", name, list(reg))
    return reg[name]
