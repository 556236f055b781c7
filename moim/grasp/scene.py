"""The grasp scene: object parameters, their validation and randomisation, where the object
goes along a reference motion, and the compiled MuJoCo model.

Frames and units: positions [m] in the robot base frame (= the MJCF world: x forward, z up),
masses [kg], friction = sliding coefficient (dimensionless).

Placement rule (:func:`grasp_frames`; this is the documented rule for users):

* **hand channel present** (``ReferenceMotion.hand_closed`` has a finite value >= 0.5): the
  grasp frame is the first frame with ``hand_closed >= 0.5``; the release frame is the first
  later frame with ``hand_closed < 0.5`` (else the last frame).
* **no hand channel** (mocap without hands): the grasp frame is the frame of closest approach
  of the hand to the table, i.e. the lowest grasp-site height among frames whose grasp site is
  at least ``min_reach_x`` in front of the base (the hand reaches down to the object); the
  release frame is the last frame.

The object's centre goes to the grasp site's position at the grasp frame (plus a random
offset); the table top is moved to the object's bottom there, so the object rests on it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

from moim.errors import ConfigError, InputError
from moim.grasp.assets import COMPATIBLE_ROBOTS, GripperAssets, gripper_assets
from moim.motion.reference import ReferenceMotion
from moim.robots import get_robot

SHAPES = ("box", "cylinder")
SIZE_LEN = {"box": 3, "cylinder": 2}


@dataclass(frozen=True)
class ObjectParams:
    """One graspable object.

    shape: ``box`` or ``cylinder``. size [m]: box (3,) full edge lengths x, y, z; cylinder
    (2,) diameter, height (axis along z). mass [kg]. friction: sliding coefficient at every
    contact with it. position (3,) [m]: centre, base frame.
    """

    shape: str = "box"
    size: tuple[float, ...] = (0.04, 0.04, 0.05)
    mass: float = 0.2
    friction: float = 1.0
    position: tuple[float, float, float] = (0.6, 0.0, 0.225)

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", tuple(float(s) for s in np.ravel(self.size)))
        object.__setattr__(self, "position", tuple(float(p) for p in np.ravel(self.position)))
        validate_object(self)

    @property
    def half_extents(self) -> np.ndarray:
        """(3,) [m] half extents along x, y, z of the object frame."""
        if self.shape == "box":
            return np.asarray(self.size) / 2
        d, h = self.size
        return np.array([d / 2, d / 2, h / 2])

    @property
    def mjcf_size(self) -> np.ndarray:
        """(3,) MuJoCo geom size: box half sizes; cylinder (radius, half height, 0)."""
        if self.shape == "box":
            return np.asarray(self.size) / 2
        return np.array([self.size[0] / 2, self.size[1] / 2, 0.0])

    @property
    def inertia(self) -> np.ndarray:
        """(3,) [kg m^2] principal moments of the solid object about its centre."""
        m = self.mass
        if self.shape == "box":
            a, b, c = self.size
            return m / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
        r, h = self.size[0] / 2, self.size[1]
        side = m * (3 * r * r + h * h) / 12
        return np.array([side, side, m * r * r / 2])


def validate_object(p: ObjectParams) -> None:
    """Raise :class:`ConfigError` naming the bad field (``object.<field>``)."""
    if p.shape not in SHAPES:
        raise ConfigError(f"object.shape must be one of {', '.join(SHAPES)}; got {p.shape!r}")
    n = SIZE_LEN[p.shape]
    what = "x, y, z edge lengths" if p.shape == "box" else "diameter, height"
    if len(p.size) != n:
        raise ConfigError(
            f"object.size of a {p.shape} needs {n} values ({what}) [m], got {list(p.size)}"
        )
    if not all(math.isfinite(s) for s in p.size):
        raise ConfigError(f"object.size must be finite [m], got {list(p.size)}")
    if min(p.size) <= 0:
        raise ConfigError(
            f"object.size must be > 0 m in every dimension ({what}), got {list(p.size)}"
        )
    if not math.isfinite(p.mass) or p.mass <= 0:
        raise ConfigError(f"object.mass must be > 0 kg, got {p.mass}")
    if not math.isfinite(p.friction) or p.friction <= 0:
        raise ConfigError(f"object.friction must be > 0, got {p.friction}")
    if len(p.position) != 3 or not all(math.isfinite(x) for x in p.position):
        raise ConfigError(f"object.position must be 3 finite numbers [m], got {list(p.position)}")


@dataclass(frozen=True)
class ObjectRanges:
    """Uniform ranges for :func:`sample_object` ([low, high] each).

    Default sizes stay inside the gripper: the widest dimension held (box y, cylinder
    diameter) is at most 0.06 m < the 0.08 m opening.
    """

    shapes: tuple[str, ...] = ("box",)
    box_size: tuple[tuple[float, float], ...] = ((0.03, 0.05), (0.03, 0.06), (0.04, 0.07))
    cylinder_size: tuple[tuple[float, float], ...] = ((0.03, 0.06), (0.04, 0.07))
    mass: tuple[float, float] = (0.1, 0.5)  # [kg]
    friction: tuple[float, float] = (0.6, 1.2)
    offset_xy: tuple[float, float] = (-0.02, 0.02)  # [m] added to the placement's x and y

    def __post_init__(self) -> None:
        for name in ("mass", "friction", "offset_xy"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ConfigError(f"object ranges: {name} needs low <= high, got [{lo}, {hi}]")
        for shape in self.shapes:
            if shape not in SHAPES:
                raise ConfigError(f"object ranges: unknown shape {shape!r}; known: {SHAPES}")
        for name in ("box_size", "cylinder_size"):
            for lo, hi in getattr(self, name):
                if not 0 < lo <= hi:
                    raise ConfigError(
                        f"object ranges: {name} needs 0 < low <= high [m], got [{lo}, {hi}]"
                    )
        if not 0 < self.mass[0] or not 0 < self.friction[0]:
            raise ConfigError("object ranges: mass and friction must be > 0")


def sample_object(
    rng: np.random.Generator,
    centre: np.ndarray,
    table_height: float | None = None,
    ranges: ObjectRanges = ObjectRanges(),
) -> ObjectParams:
    """A random object near ``centre`` (3,) [m]: shape, size, mass, friction uniform in
    ``ranges``; xy = centre + uniform offset. With ``table_height`` [m] the object rests on
    the table (z = table + half height), else its centre is at ``centre``'s z."""
    shape = str(rng.choice(ranges.shapes))
    bounds = ranges.box_size if shape == "box" else ranges.cylinder_size
    size = tuple(float(rng.uniform(lo, hi)) for lo, hi in bounds)
    draft = ObjectParams(
        shape=shape,
        size=size,
        mass=float(rng.uniform(*ranges.mass)),
        friction=float(rng.uniform(*ranges.friction)),
        position=tuple(np.asarray(centre, float)),
    )
    pos = np.asarray(centre, float).copy()
    pos[:2] += rng.uniform(*ranges.offset_xy, size=2)
    if table_height is not None:
        pos[2] = table_height + draft.half_extents[2]
    return replace(draft, position=tuple(pos))


# --- placement along a reference -------------------------------------------------------
@dataclass(frozen=True)
class Placement:
    """Where a reference grasps and releases. Frames index the reference rows; positions
    (3,) [m] are the grasp site's (base frame) at those frames."""

    grasp_frame: int
    release_frame: int
    grasp_pos: np.ndarray
    place_pos: np.ndarray
    rule: str  # "hand_closed" or "lowest_reach"
    closed: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))  # (T,) 0/1


def _grasp_site_kinematics(assets: GripperAssets, site: str | None = None):
    """(model, data, arm qpos addresses, site id) of the gripper robot in MuJoCo C; ``site``
    defaults to the grasp site."""
    model = mujoco.MjModel.from_xml_path(str(assets.robot))
    spec = get_robot(assets.name)
    adr = np.array([model.jnt_qposadr[model.joint(j).id] for j in spec.joints])
    return model, mujoco.MjData(model), adr, model.site(site or assets.grasp_site).id


def grasp_site_path(
    qpos: np.ndarray, assets: GripperAssets | None = None, site: str | None = None
) -> np.ndarray:
    """Forward kinematics of the grasp site (or another ``site`` of the gripper robot)
    (T, 3) [m] for arm angles ``qpos`` (T, 7) [rad]."""
    model, data, adr, sid = _grasp_site_kinematics(assets or gripper_assets(), site)
    out = np.empty((len(qpos), 3))
    for t, q in enumerate(np.asarray(qpos, float)):
        data.qpos[adr] = q
        mujoco.mj_kinematics(model, data)
        out[t] = data.site_xpos[sid]
    return out


def grasp_yaw(q: np.ndarray, assets: GripperAssets | None = None) -> float:
    """Yaw [rad] about the base z axis that turns an object's y axis (its held width)
    parallel to the fingers' closing axis (the grasp site's y axis, projected on the
    horizontal plane) at arm angles ``q`` (7,) [rad]; 0 when that axis is vertical."""
    model, data, adr, sid = _grasp_site_kinematics(assets or gripper_assets())
    data.qpos[adr] = np.asarray(q, float)
    mujoco.mj_kinematics(model, data)
    y_axis = data.site_xmat[sid].reshape(3, 3)[:, 1]
    if np.hypot(y_axis[0], y_axis[1]) < 1e-6:
        return 0.0
    return float(np.arctan2(-y_axis[0], y_axis[1]))


def grasp_frames(
    ref: ReferenceMotion, *, min_reach_x: float = 0.3, site_path: np.ndarray | None = None
) -> Placement:
    """Grasp and release frames of ``ref`` by the rule in the module docstring.

    ``site_path`` (T, 3) [m]: grasp-site positions (computed from ``ref.qpos`` if omitted).
    Raises :class:`InputError` (naming the reference) when no frame qualifies.
    """
    where = Path(ref.source) if ref.source else None
    if ref.robot not in COMPATIBLE_ROBOTS:
        raise InputError(
            where,
            f"reference is for robot {ref.robot!r}; grasping needs one of "
            f"{', '.join(COMPATIBLE_ROBOTS)}",
        )
    path = grasp_site_path(ref.qpos) if site_path is None else np.asarray(site_path, float)
    t = ref.num_frames
    hand = None if ref.hand_closed is None else np.asarray(ref.hand_closed, float)
    if hand is not None and np.any(np.isfinite(hand) & (hand >= 0.5)):
        closed_rows = np.flatnonzero(np.isfinite(hand) & (hand >= 0.5))
        g = int(closed_rows[0])
        opened = np.flatnonzero(np.isfinite(hand[g:]) & (hand[g:] < 0.5))
        r = g + int(opened[0]) if opened.size else t - 1
        rule = "hand_closed"
    else:
        ok = np.flatnonzero(path[:, 0] >= min_reach_x)
        if ok.size == 0:
            raise InputError(
                where,
                f"no frame puts the grasp site >= {min_reach_x} m in front "
                "of the base, so there is nowhere to place the object",
            )
        g = int(ok[np.argmin(path[ok, 2])])
        r = t - 1
        rule = "lowest_reach"
    closed = np.zeros(t)
    closed[g:r] = 1.0
    if r == t - 1:
        closed[r] = 1.0
    return Placement(
        grasp_frame=g,
        release_frame=r,
        grasp_pos=path[g].copy(),
        place_pos=path[r].copy(),
        rule=rule,
        closed=closed,
    )


def place_object(placement: Placement, params: ObjectParams) -> tuple[ObjectParams, float]:
    """Put ``params``'s object centre on the grasp position (keeping its xy offset from the
    original centre at zero) and return it with the table height [m] under it."""
    pos = np.asarray(placement.grasp_pos, float)
    table = float(pos[2] - params.half_extents[2])
    return replace(params, position=tuple(pos)), table


# --- the compiled scene -----------------------------------------------------------------
def build_scene(
    params: ObjectParams,
    table_height: float | None = None,
    *,
    mjx: bool = False,
    assets: GripperAssets | None = None,
    timestep: float | None = None,
) -> mujoco.MjModel:
    """Compile the grasp scene with this object (shape, size, mass, inertia, friction,
    position) and the table top at ``table_height`` [m] (scene default if None).

    ``mjx``: the MJX scene (primitive arm geoms) instead of the mesh scene. The object's
    friction goes to every contact pair that involves it; the keyframe ``home`` puts the
    object at ``params.position``.
    """
    assets = assets or gripper_assets()
    spec = mujoco.MjSpec.from_file(str(assets.grasp_scene_mjx if mjx else assets.grasp_scene))
    geom = spec.geom(assets.object_geom)
    geom.type = (
        mujoco.mjtGeom.mjGEOM_BOX if params.shape == "box" else mujoco.mjtGeom.mjGEOM_CYLINDER
    )
    geom.size = params.mjcf_size
    body = spec.body(assets.object_body)
    body.mass = params.mass
    body.inertia = params.inertia
    body.pos = np.asarray(params.position)
    for pair in spec.pairs:
        if assets.object_geom in (pair.geomname1, pair.geomname2):
            fr = np.array(pair.friction)
            fr[:2] = params.friction
            pair.friction = fr
    if table_height is not None:
        table = spec.geom(assets.table_geom)
        pos = np.array(table.pos)
        pos[2] = table_height
        table.pos = pos
    model = spec.compile()
    key = model.key("home")
    adr = model.jnt_qposadr[model.joint(assets.object_joint).id]
    key.qpos[adr : adr + 3] = params.position
    key.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)
    if timestep is not None:
        model.opt.timestep = float(timestep)
    return model
