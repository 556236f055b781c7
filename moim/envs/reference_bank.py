"""Reference clips as device arrays, stored end to end, with start rows and lengths.

Built once on the host from :class:`moim.motion.ReferenceMotion` objects; every array the
env reads per step lives here. Site and link positions are recomputed with MuJoCo C forward
kinematics of the env's own model, so reference and robot positions come from one model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from scipy.interpolate import CubicSpline

from moim.errors import InputError
from moim.motion.reference import ReferenceMotion, finite_difference
from moim.robots.registry import SITE_ROLES, RobotSpec

DT_TOLERANCE = 1e-6  # relative
LIMIT_TOLERANCE_RAD = 0.01  # joint positions this far past a limit are not a rounding matter


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class ReferenceBank:
    """C clips of F frames in all, one after another (no padding). Base frame, SI units.

    qpos (F, J) [rad]; qvel (F, J) [rad/s]; site_pos (F, 4, 3) [m] for shoulder, elbow,
    wrist, ee; link_pos (F, L, 3) [m] link body origins; starts (C,) the row of each clip's
    first frame; lengths (C,) its frames. Frame k of clip c is row :meth:`row` (c, k).

    Clips were once padded to the longest one: with a 13k-frame clip among 300-frame ones,
    two thirds of the fourteen-motion bank (16 augmented copies each) were padding, and
    every program that embeds the bank carried it.

    A pytree (the arrays its leaves, ``dt`` and ``names`` static), so a jitted function can
    take the bank as an argument instead of embedding it (:mod:`moim.envs.rollout`).
    """

    qpos: jnp.ndarray
    qvel: jnp.ndarray
    site_pos: jnp.ndarray
    link_pos: jnp.ndarray
    starts: jnp.ndarray
    lengths: jnp.ndarray
    dt: float = field(metadata={"static": True})
    names: tuple[str, ...] = field(metadata={"static": True})

    @property
    def num_clips(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def max_length(self) -> int:
        return int(np.max(np.asarray(self.lengths)))

    def row(self, clip: jax.Array | int, k: jax.Array | int) -> jax.Array:
        """The row of frame ``k`` (scalar or array) of clip ``clip``; a frame past the clip's
        end reads its last frame, as a padded clip would (traceable)."""
        return self.starts[clip] + jnp.clip(k, 0, self.lengths[clip] - 1)

    def clip_rows(self, clip: int) -> slice:
        """Host-side slice of clip ``clip``'s rows: ``np.asarray(bank.qpos[bank.clip_rows(c)])``."""
        start = int(self.starts[clip])
        return slice(start, start + int(self.lengths[clip]))


def resample(ref: ReferenceMotion, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Cubic-spline ``ref.qpos`` onto a grid of period ``dt`` [s]: (qpos, qvel)."""
    t = np.arange(ref.num_frames) * ref.dt
    n = int(np.floor(t[-1] / dt + 1e-9)) + 1
    spline = CubicSpline(t, ref.qpos, axis=0)
    q = spline(np.arange(n) * dt)
    return q, finite_difference(q, dt)


def check_reference(
    ref: ReferenceMotion,
    spec: RobotSpec,
    dt: float,
    *,
    resample_dt: bool,
    path: str | Path | None = None,
    dt_remedy: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Check robot, joints, joint limits and dt of one reference; return (qpos, qvel) at ``dt``.

    Raises :class:`InputError` naming the file for a reference made for another robot, other
    joints, joint positions past the robot's limits, or a dt other than the control dt
    (unless ``resample_dt``; ``dt_remedy`` replaces the advice of that error, for a caller
    with its own option).
    """
    where = path if path is not None else (ref.source or "<reference>")
    if ref.robot != spec.name:
        raise InputError(
            where, f"reference is for robot {ref.robot!r}, the env simulates {spec.name!r}"
        )
    if tuple(ref.joint_names) != tuple(spec.joints):
        raise InputError(
            where,
            f"reference joints {list(ref.joint_names)} differ from the robot's {list(spec.joints)}",
        )
    check_joint_limits(ref, spec, where)
    if abs(ref.dt - dt) <= DT_TOLERANCE * dt:
        return np.asarray(ref.qpos), np.asarray(ref.qvel)
    if not resample_dt:
        remedy = dt_remedy or (
            "set env.reference.resample=true to resample it, or change env.substeps/env.physics_dt"
        )
        raise InputError(
            where,
            f"reference dt {ref.dt:.6g} s differs from the env control dt "
            f"{dt:.6g} s (substeps x physics_dt); {remedy}",
        )
    return resample(ref, dt)


def check_joint_limits(ref: ReferenceMotion, spec: RobotSpec, where: str | Path) -> None:
    """A reference past the robot's joint limits (by more than LIMIT_TOLERANCE_RAD) asks for
    poses no servo reaches: an error naming the joint, the frame and the amount."""
    q = np.asarray(ref.qpos, dtype=float)
    lo, hi = np.asarray(spec.joint_limits, dtype=float).T
    past = np.maximum(q - hi, lo - q)  # > 0 outside [lo, hi]
    t, j = np.unravel_index(int(np.argmax(past)), past.shape)
    if past[t, j] > LIMIT_TOLERANCE_RAD:
        raise InputError(
            where,
            f"reference joint {spec.joints[j]} is at {q[t, j]:.3f} rad in frame {t}, "
            f"{past[t, j]:.3f} rad past its limits [{lo[j]:.3f}, {hi[j]:.3f}] rad, which the "
            "robot cannot reach (moim retarget keeps every joint within its limits)",
        )


def forward_kinematics(
    model: mujoco.MjModel, spec: RobotSpec, qpos: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(T, J) [rad] -> sites (T, 4, 3) and link origins (T, L, 3) [m] with ``model``."""
    data = mujoco.MjData(model)
    adr = np.array([model.jnt_qposadr[model.joint(j).id] for j in spec.joints])
    sids = np.array([model.site(spec.sites[r]).id for r in SITE_ROLES])
    bids = np.array([model.body(b).id for b in spec.link_bodies])
    # whole rows in, whole arrays out, indexed once after the loop: the per-frame Python work
    # is most of the time (long banks have 10^5 frames)
    full = np.tile(data.qpos, (len(qpos), 1))
    full[:, adr] = qpos
    sites = np.empty((len(qpos), model.nsite, 3))
    links = np.empty((len(qpos), model.nbody, 3))
    q_in, site_out, body_out = data.qpos, data.site_xpos, data.xpos
    for t in range(len(qpos)):
        q_in[:] = full[t]
        mujoco.mj_kinematics(model, data)
        sites[t] = site_out
        links[t] = body_out
    return sites[:, sids], links[:, bids]


def build_bank(
    refs: Sequence[ReferenceMotion],
    spec: RobotSpec,
    model: mujoco.MjModel,
    dt: float,
    *,
    resample_dt: bool = False,
    paths: Sequence[str | Path | None] | None = None,
    augment_copies: int = 0,
    augment_offset_rad: float = 0.0,
    augment_seed: int = 0,
) -> ReferenceBank:
    """Checked references, one after another, as a :class:`ReferenceBank` at period ``dt``.

    ``augment_copies`` > 0 appends, per reference, that many copies shifted by a constant
    joint offset drawn uniformly in +-``augment_offset_rad`` per joint (clipped into the
    joint limits, 0.05 rad inside), with positions from FK: the same speeds and accelerations
    in other parts of the workspace. The given references stay clips 0..N-1."""
    if not refs:
        raise InputError(None, "no reference motions given")
    paths = list(paths) if paths is not None else [None] * len(refs)
    clips = [
        check_reference(r, spec, dt, resample_dt=resample_dt, path=p)
        for r, p in zip(refs, paths, strict=True)
    ]
    for (q, _), r, p in zip(clips, refs, paths, strict=True):
        if len(q) < 3:
            raise InputError(
                p or r.source,
                f"reference has {len(q)} frames at dt {dt} s; the env needs at least 3",
            )
    names = [str(p or r.source) for r, p in zip(refs, paths, strict=True)]
    if augment_copies > 0 and augment_offset_rad > 0:
        rng = np.random.default_rng(augment_seed)
        lo, hi = spec.joint_limits[:, 0] + 0.05, spec.joint_limits[:, 1] - 0.05
        extra, extra_names = [], []
        for (q, v), name in zip(list(clips), list(names), strict=True):
            for c in range(int(augment_copies)):
                off = rng.uniform(-augment_offset_rad, augment_offset_rad, q.shape[1])
                extra.append((np.clip(q + off, lo, hi), v))
                extra_names.append(f"{name}#offset{c + 1}")
        clips, names = clips + extra, names + extra_names
    qs, vs, ss, ls = [], [], [], []
    for q, v in clips:
        sites, links = forward_kinematics(model, spec, q)
        qs.append(q)
        vs.append(v)
        ss.append(sites)
        ls.append(links)
    lengths = np.array([len(q) for q in qs])
    f32 = jnp.float32
    return ReferenceBank(
        qpos=jnp.asarray(np.concatenate(qs), f32),
        qvel=jnp.asarray(np.concatenate(vs), f32),
        site_pos=jnp.asarray(np.concatenate(ss), f32),
        link_pos=jnp.asarray(np.concatenate(ls), f32),
        starts=jnp.asarray(np.cumsum(lengths) - lengths, jnp.int32),
        lengths=jnp.asarray(lengths, jnp.int32),
        dt=float(dt),
        names=tuple(names),
    )
