"""Grasp preparation of a reference motion: what a parallel-jaw gripper needs that a human
hand does not (config block ``prepare`` of the grasp env).

A human closes the hand while it still moves and can grasp from any side; a parallel gripper
needs the object between its open jaws and time to close. :func:`prepare` turns an arm
reference (``iiwa14`` angles, dt of the env) into a grasp reference, in three documented steps:

1. **Grasp frame** ``g`` by the placement rule of :func:`moim.grasp.scene.grasp_frames`
   (the hand channel, else the lowest reach).
2. **Dwell** (``dwell_s``, ``ramp_s``): the clip's playback slows down smoothly to a stop at
   ``g`` over ``ramp_s`` (cosine speed ramp), stands still for ``dwell_s`` while the gripper
   closes, then speeds up again over ``ramp_s``; the clip is ``ramp_s + dwell_s`` longer, the
   path (every pose) is the original's. Angles are resampled with a cubic spline.
3. **Gripper orientation** (``orientation``): ``top_down`` turns the gripper to point
   straight down, its closing axis horizontal and across the hand's horizontal motion at the
   grasp (so the object slides between the open jaws instead of into a finger), from
   ``turn_s + lead_s`` before the grasp (turned fully by ``lead_s`` before it) until
   ``carry_s`` after the dwell (then turning back over ``turn_s``); ``reference`` keeps the
   retargeted orientation. The flange site (the end-effector the metrics track) keeps its
   reference position: angles are re-solved frame by frame with mink (flange position and
   orientation task, posture task towards the reference angles, joint limits).

The hand channel of the result is the gripper command: closed from the dwell's start to the
release frame (mapped through the time warp); the env's placement rule then puts the object
at the grasp site of the dwell. The result is a normal :class:`ReferenceMotion` (it can be
saved and inspected like any other).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import mink
import mujoco
import numpy as np
from ml_collections import ConfigDict
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation, Slerp

from moim.errors import ConfigError
from moim.grasp.assets import GripperAssets, gripper_assets
from moim.grasp.scene import _grasp_site_kinematics, grasp_frames, grasp_site_path
from moim.motion.reference import ReferenceMotion, finite_difference
from moim.robots import get_robot

ORIENTATIONS = ("top_down", "reference")


@dataclass(frozen=True)
class PrepareParams:
    """Durations [s]; see the module docstring."""

    orientation: str = "top_down"
    dwell_s: float = 0.4
    ramp_s: float = 0.3
    lead_s: float = 0.4
    turn_s: float = 1.5
    carry_s: float = 1.0

    def __post_init__(self) -> None:
        if self.orientation not in ORIENTATIONS:
            raise ConfigError(
                f"prepare.orientation must be one of {', '.join(ORIENTATIONS)}; "
                f"got {self.orientation!r}"
            )
        for name in ("dwell_s", "ramp_s", "lead_s", "turn_s", "carry_s"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v < 0:
                raise ConfigError(f"prepare.{name} must be >= 0 s, got {v}")

    @classmethod
    def from_config(cls, cfg: ConfigDict) -> PrepareParams:
        return cls(**{k: cfg[k] for k in cls.__dataclass_fields__ if k in cfg})


@dataclass(frozen=True)
class Prepared:
    """:func:`prepare`'s result: the grasp reference and where its phases are (frames)."""

    reference: ReferenceMotion
    grasp_frame: int  # first frame of the dwell (gripper command closes)
    dwell_frames: int
    source_grasp_frame: int  # the grasp frame in the input clip


def speed_profile(n_ramp: int, n_dwell: int) -> np.ndarray:
    """Playback speed (original frames per output frame) of the slow-down, stop, speed-up:
    ``n_ramp`` frames cosine 1 -> 0, ``n_dwell`` frames 0, ``n_ramp`` frames 0 -> 1."""
    down = 0.5 * (1 + np.cos(np.pi * (np.arange(n_ramp) + 0.5) / max(n_ramp, 1)))
    return np.concatenate([down, np.zeros(n_dwell), down[::-1]])


def time_warp(t: int, g: int, n_ramp: int, n_dwell: int) -> tuple[np.ndarray, int]:
    """Original (fractional) frame of each output frame of a ``t``-frame clip, and the output
    frame where the dwell starts (at original frame ``g``): speed 1, then
    :func:`speed_profile`, then speed 1 to the clip end."""
    v = speed_profile(n_ramp, n_dwell)
    start = max(g - float(v[:n_ramp].sum()), 0.0)  # original frame where the slow-down starts
    head = start - np.arange(np.floor(start), 0, -1)  # speed 1 up to it
    ramp = start + np.concatenate([[0.0], np.cumsum(v)])
    tail = ramp[-1] + np.arange(1, np.floor(t - 1 - ramp[-1]) + 1)
    s = np.clip(np.concatenate([head, ramp, tail]), 0, t - 1)
    return s, len(head) + n_ramp


def _top_down_rotation(motion_xy: np.ndarray, like_y: np.ndarray) -> np.ndarray:
    """Site frame (3x3, columns x y z in the base frame): z down, y horizontal and across
    ``motion_xy``, with the sign of y that is closer to ``like_y``."""
    m = np.array([motion_xy[0], motion_xy[1], 0.0])
    if np.linalg.norm(m) < 1e-9:
        m = np.array([1.0, 0.0, 0.0])
    m /= np.linalg.norm(m)
    z = np.array([0.0, 0.0, -1.0])
    y = np.cross(z, m)
    if y @ like_y < 0:
        y = -y
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=1)


def _window_weight(n: int, g: int, n_lead: int, n_turn: int, end: int) -> np.ndarray:
    """0..1 weight of the top-down orientation per output frame: cosine ramp up over
    [g - n_lead - n_turn, g - n_lead], 1 until ``end``, cosine ramp down over n_turn."""
    t = np.arange(n, dtype=float)
    a, b = g - n_lead - n_turn, g - n_lead
    w = np.clip((t - a) / max(b - a, 1), 0, 1)
    down = np.clip((t - end) / max(n_turn, 1), 0, 1)
    w = np.minimum(w, 1 - down)
    return 0.5 - 0.5 * np.cos(np.pi * w)


def _resolve_orientation(
    q: np.ndarray, w: np.ndarray, dwell_start: int, assets: GripperAssets, motion_xy: np.ndarray
) -> np.ndarray:
    """Re-solve arm angles (T, 7) so the flange keeps its position and turns towards the
    top-down orientation by weight ``w`` (T,)."""
    ee = get_robot(assets.name).sites["ee"]
    model, data, adr, sid = _grasp_site_kinematics(assets, ee)

    def pose(qa):
        data.qpos[:] = 0
        data.qpos[adr] = qa
        mujoco.mj_kinematics(model, data)
        return data.site_xpos[sid].copy(), data.site_xmat[sid].reshape(3, 3).copy()

    _, r_grasp = pose(q[dwell_start])
    target_rot = Rotation.from_matrix(_top_down_rotation(motion_xy, r_grasp[:, 1]))
    cfg = mink.Configuration(model)
    task = mink.FrameTask(ee, "site", position_cost=1.0, orientation_cost=0.5)
    posture = mink.PostureTask(model, cost=1e-2)
    limits = [mink.ConfigurationLimit(model)]
    out = q.copy()
    active = np.flatnonzero(w > 1e-4)
    if active.size == 0:
        return out
    full = np.zeros(model.nq)
    full[adr] = q[active[0]]
    cfg.update(full)
    for t in active:
        pos, rot = pose(q[t])
        ref_rot = Rotation.from_matrix(rot)
        pair = Rotation.concatenate([ref_rot, target_rot])
        goal = Slerp([0.0, 1.0], pair)([w[t]])[0]
        task.set_target(
            mink.SE3.from_rotation_and_translation(mink.SO3(goal.as_quat(scalar_first=True)), pos)
        )
        p = cfg.q.copy()
        p[adr] = q[t]
        posture.set_target(p)
        for _ in range(8):
            v = mink.solve_ik(cfg, [task, posture], 0.05, "daqp", damping=1e-4, limits=limits)
            cfg.integrate_inplace(v, 0.05)
        out[t] = cfg.q[adr]
    return out


def prepare(
    ref: ReferenceMotion,
    params: PrepareParams,
    *,
    min_reach_x: float = 0.3,
    assets: GripperAssets | None = None,
) -> Prepared:
    """The grasp reference of ``ref`` (see the module docstring); ``ref.dt`` is kept."""
    a = assets or gripper_assets()
    q0 = np.asarray(ref.qpos, float)
    t = len(q0)
    p = grasp_frames(ref, min_reach_x=min_reach_x, site_path=grasp_site_path(q0, a))
    g = p.grasp_frame
    n_ramp = round(params.ramp_s / ref.dt)
    n_dwell = round(params.dwell_s / ref.dt)
    s, dwell_start = time_warp(t, g, n_ramp, n_dwell)
    q = CubicSpline(np.arange(t), q0, axis=0)(s)
    release = int(np.searchsorted(s, p.release_frame - 1e-6))
    n = len(q)
    closed = np.zeros(n)
    closed[dwell_start:release] = 1.0
    if p.release_frame == t - 1:
        closed[dwell_start:] = 1.0
    if params.orientation == "top_down":
        flange = grasp_site_path(q0, a, site=get_robot(a.name).sites["ee"])
        k0, k1 = max(g - 5, 0), min(g + 5, t - 1)  # the flange's horizontal motion at the grasp
        motion = flange[k1, :2] - flange[k0, :2]
        end = dwell_start + n_dwell + round(params.carry_s / ref.dt)
        w = _window_weight(
            n, dwell_start, round(params.lead_s / ref.dt), round(params.turn_s / ref.dt), end
        )
        q = _resolve_orientation(q, w, dwell_start, a, motion)
    out = replace(
        ref,
        qpos=q,
        qvel=finite_difference(q, ref.dt),
        site_pos=np.zeros((n, len(ref.site_names), 3)),
        human_points=_warp_rows(ref.human_points, s),
        source_time=_warp_rows(ref.source_time, s),
        hand_closed=closed,
    )
    return Prepared(out, dwell_start, n_dwell, g)


def _warp_rows(a: np.ndarray | None, s: np.ndarray) -> np.ndarray | None:
    """Rows of ``a`` at fractional frames ``s`` (linear)."""
    if a is None:
        return None
    a = np.asarray(a, float)
    idx = np.arange(len(a))
    flat = a.reshape(len(a), -1)
    cols = [np.interp(s, idx, flat[:, j]) for j in range(flat.shape[1])]
    return np.stack(cols, axis=1).reshape((len(s),) + a.shape[1:])
