"""The two retargeting pipelines, composed from the modules beside this one.

``faithful``: the study (FACTS.md steps 3-6) with joint limits enforced.
``improved``: body-frame mapping, low-pass, physical timing, elbow + wrist IK with position
and velocity limits. Both return a :class:`moim.motion.ReferenceMotion` whose ``quality``
is :func:`moim.retarget.quality.quality_report`.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from ml_collections import ConfigDict
from scipy.interpolate import CubicSpline

from moim.config import to_dict
from moim.errors import ConfigError, InputError
from moim.motion.human import HumanMotion
from moim.motion.reference import ReferenceMotion
from moim.retarget import densify, quality, smoothing, timing
from moim.retarget.base_matching import base_match
from moim.retarget.body_frame import to_robot_frame
from moim.retarget.ik_faithful import PointIK, solve_point_path
from moim.retarget.ik_improved import ArmIK, PathSolution, reachable_frames
from moim.retarget.rescale import chain_lengths, rescale_chain
from moim.robots import RobotSpec, get_robot
from moim.robots.kinematics import Kinematics


def frame_positions(spec: RobotSpec, qpos: np.ndarray, frame: str, frame_type: str) -> np.ndarray:
    """FK positions (T, 3) [m], robot base frame, of one body or site for ``qpos`` (T, J)."""
    model = spec.load_model("robot")
    data = mujoco.MjData(model)
    try:
        idx = model.body(frame).id if frame_type == "body" else model.site(frame).id
    except KeyError:
        raise ConfigError(f"robot {spec.name!r} has no {frame_type} named {frame!r}") from None
    out = np.empty((qpos.shape[0], 3))
    for t, q in enumerate(qpos):
        data.qpos[: q.shape[0]] = q
        mujoco.mj_kinematics(model, data)
        out[t] = data.xpos[idx] if frame_type == "body" else data.site_xpos[idx]
    return out


def _source_path(motion: HumanMotion) -> Path | None:
    return Path(motion.source) if motion.source else None


def _filled_points(motion: HumanMotion, cfg: ConfigDict) -> tuple[np.ndarray, int]:
    return densify.fill_gaps(motion.points, motion.fps, cfg.gaps.max_gap_s, _source_path(motion))


def _check_chain(points: np.ndarray, path: Path | None) -> None:
    seg = np.linalg.norm(np.diff(points, axis=1), axis=-1)
    bad = seg < 1e-6
    if bad.any():
        rows = np.nonzero(bad.any(axis=1))[0]
        raise InputError(
            path,
            f"arm chain has zero-length segments in {rows.size} frames (first: {rows[:5].tolist()})",
        )


def _hand(motion: HumanMotion, source_time: np.ndarray) -> np.ndarray | None:
    if motion.hand_closed is None:
        return None
    return timing.resample_nearest(motion.hand_closed, motion.fps, source_time)


def retarget_faithful(
    motion: HumanMotion, cfg: ConfigDict, stats: dict[str, Any]
) -> ReferenceMotion:
    """The study's retargeting (see :mod:`moim.retarget.settings` for every knob)."""
    spec = get_robot(cfg.robot)
    path = _source_path(motion)
    points, filled = _filled_points(motion, cfg)
    _check_chain(points, path)
    chain = rescale_chain(
        base_match(points),
        chain_lengths(spec, cfg.rescale.lengths),
        sequential=cfg.rescale.sequential,
    )

    wrist, u = densify.upsample(chain[:, 3], cfg.densify.upsample_frames)
    ik = PointIK(
        spec,
        cfg.ik.target_frame,
        cfg.ik.target_frame_type,
        cfg.ik.damping,
        cfg.ik.solver,
        cfg.ik.rest_cost,
    )
    t0 = time.perf_counter()
    q_ik, ik_err, iters = solve_point_path(
        ik,
        wrist,
        max_iters=cfg.ik.max_iters,
        tol=cfg.ik.tol_m,
        first_frame_iters=cfg.ik.first_frame_iters,
        start=cfg.ik.start,
    )
    stats.update(
        ik_frames=int(wrist.shape[0]),
        ik_seconds=time.perf_counter() - t0,
        ik_iterations=int(iters.sum()),
    )

    keep = cfg.timing.keep_joints
    dense, r = densify.interpolate_jumps(
        q_ik[:, :keep], cfg.densify.jump_threshold_rad, cfg.densify.jump_points
    )
    smooth = smoothing.lowess_columns(dense, cfg.smoothing.lowess_frac)
    lo, hi = spec.joint_limits[:keep, 0], spec.joint_limits[:keep, 1]
    rows = dense.shape[0]
    qpos = np.zeros((rows, spec.num_joints))
    qpos[:, :keep] = np.clip(smooth, lo, hi)
    q_unsmoothed = np.zeros_like(qpos)
    q_unsmoothed[:, :keep] = np.clip(dense, lo, hi)

    frame = np.interp(r, np.arange(wrist.shape[0]), u)  # fractional source frame of each row
    human = CubicSpline(np.arange(chain.shape[0]), chain, axis=0)(frame)
    sites = Kinematics(spec).sites(qpos)
    driven = frame_positions(spec, qpos, cfg.ik.target_frame, cfg.ik.target_frame_type)
    rep = quality.quality_report(
        spec,
        qpos,
        cfg.timing.dt,
        site_pos=sites,
        human_points=human,
        driven=driven,
        target=human[:, 3],
        qpos_unsmoothed=q_unsmoothed,
        converged_tol_m=cfg.quality.converged_tol_m,
        flip_jump_rad=cfg.quality.flip_jump_rad,
        jump_rad=cfg.quality.jump_rad,
        extra={
            "mode": "faithful",
            "ik_rows": int(wrist.shape[0]),
            "ik_residual_m": quality._stats(ik_err),
            "ik_iterations_mean": float(iters.mean()),
            "ik_jumps_interpolated": int(
                densify.jump_indices(q_ik[:, :keep], cfg.densify.jump_threshold_rad).size
            ),
            "ik_rows_clipped_by_smoothing": int(((smooth < lo) | (smooth > hi)).any(axis=1).sum()),
            "driven_point": f"{cfg.ik.target_frame_type} {cfg.ik.target_frame}",
            "gap_frames_filled": filled,
        },
    )
    return ReferenceMotion(
        robot=spec.name,
        joint_names=spec.joints,
        dt=cfg.timing.dt,
        qpos=qpos,
        site_names=spec.site_names,
        site_pos=sites,
        human_points=human,
        mode="faithful",
        source=motion.source,
        source_time=frame / motion.fps,
        settings=to_dict(cfg),
        quality=rep,
        hand_closed=_hand(motion, frame / motion.fps),
    )


def _targets(
    points: np.ndarray,
    other: np.ndarray | None,
    motion: HumanMotion,
    st: np.ndarray,
    lengths: tuple[float, float, float],
) -> np.ndarray:
    """Robot-frame human chain (N, 4, 3) [m] at the source times ``st`` (N,) [s] of the rows."""
    p = timing.resample(points, motion.fps, st)
    o = None if other is None else timing.resample(other, motion.fps, st)
    return to_robot_frame(p, o, motion.arm, lengths)


def _playback(
    probe: PathSolution, st: np.ndarray, motion: HumanMotion, tm: ConfigDict, spec: RobotSpec
) -> tuple[np.ndarray, np.ndarray, float]:
    """The rows' source times, slow-down per row and overall slow-down [robot s / source s]
    from a velocity-unconstrained IK pass ``probe`` over the rows ``st`` at ``tm.time_scale``:
    one factor for the clip (its fastest rows' speeds) or, with ``tm.local_time_scale``, one
    per stretch. A restart's jump onto the mirrored elbow branch is not a speed of the
    motion: the source holds still while the arm moves there at its speed limits."""
    dt, scale = float(tm.dt), float(tm.time_scale)
    duration = (motion.num_frames - 1) / motion.fps
    ratio = timing.speed_ratios(probe.q, dt, spec.velocity_limits, tm.speed_margin)
    # a restart's move takes the robot time its joint speeds ask for, the source held
    holds = list(zip(st[probe.restarts - 1], dt * ratio[probe.restarts], strict=True))
    if tm.local_time_scale:
        ratio[probe.restarts] = 0.0
        rows, slowdown = timing.local_time_grid(
            st, ratio, duration, dt, scale, tm.local_window_s, tm.max_time_scale, holds
        )
    else:
        steps = np.abs(np.diff(probe.q, axis=0))  # [rad] per row
        motion_steps = np.delete(steps, probe.restarts - 1, axis=0)
        peak = np.percentile(motion_steps, tm.speed_percentile, axis=0) / dt
        scale = scale * timing.required_time_scale(
            peak, spec.velocity_limits, tm.speed_margin, tm.max_time_scale / scale
        )
        if not holds:
            rows = timing.time_grid(motion.num_frames, motion.fps, dt, scale)
            return rows, np.full(len(rows), scale), scale
        rows, slowdown = timing.warped_time_grid([0.0], [scale], duration, dt, holds)
    if duration > 0:  # robot time over source time, holds included
        scale = (len(rows) - 1) * dt / duration
    return rows, slowdown, scale


def retarget_improved(
    motion: HumanMotion, cfg: ConfigDict, stats: dict[str, Any]
) -> ReferenceMotion:
    """moim's whole-arm retargeting (see :mod:`moim.retarget.settings`)."""
    spec = get_robot(cfg.robot)
    path = _source_path(motion)
    raw, filled = _filled_points(motion, cfg)
    _check_chain(raw, path)
    other = motion.other_shoulder
    if other is not None and not np.isfinite(other).all():
        other = None
    sm = cfg.smoothing
    pts = smoothing.lowpass(raw, motion.fps, sm.cutoff_hz, sm.order)
    oth = None if other is None else smoothing.lowpass(other, motion.fps, sm.cutoff_hz, sm.order)
    lengths = chain_lengths(spec, cfg.rescale.lengths)
    dt, tm = cfg.timing.dt, cfg.timing
    if tm.time_scale < 1.0:
        raise ConfigError(
            f"timing.time_scale must be >= 1 (a slow-down factor), got {tm.time_scale}"
        )
    ik = ArmIK(spec, cfg.ik.to_dict(), dt)
    t0 = time.perf_counter()
    ik_frames = ik_iters = 0

    scale = float(tm.time_scale)
    st = timing.time_grid(pts.shape[0], motion.fps, dt, scale)
    human = _targets(pts, oth, motion, st, lengths)
    probe_scale = None
    slowdown = np.full(len(st), scale)  # per row: robot time / source time
    if tm.auto_time_scale:
        probe = ik.solve_path(human[:, 3], human[:, 2], velocity_limits=False)
        ik_frames, ik_iters = ik_frames + len(st), ik_iters + int(probe.iterations.sum())
        probe_scale = scale
        rows, slowdown, scale = _playback(probe, st, motion, tm, spec)
        if not np.array_equal(rows, st):
            st, human = rows, _targets(pts, oth, motion, rows, lengths)
    sol = ik.solve_path(human[:, 3], human[:, 2], velocity_limits=cfg.ik.velocity_limits)
    ik_frames, ik_iters = ik_frames + len(st), ik_iters + int(sol.iterations.sum())
    q_unsmoothed = None
    if cfg.quality.compare_unsmoothed:
        human_raw = _targets(raw, other, motion, st, lengths)
        un = ik.solve_path(human_raw[:, 3], human_raw[:, 2], velocity_limits=cfg.ik.velocity_limits)
        ik_frames, ik_iters = ik_frames + len(st), ik_iters + int(un.iterations.sum())
        q_unsmoothed = un.q
    stats.update(ik_frames=ik_frames, ik_seconds=time.perf_counter() - t0, ik_iterations=ik_iters)

    lo, hi = spec.joint_limits[:, 0], spec.joint_limits[:, 1]
    raw_violation = float(np.maximum(sol.q - hi, lo - sol.q).clip(min=0).max())
    qpos = np.clip(sol.q, lo, hi)  # ConfigurationLimit keeps q inside; this removes round-off
    sites = Kinematics(spec).sites(qpos)
    wrist_err = np.linalg.norm(sites[:, 2] - human[:, 3], axis=1)
    reach_tol = 1e-3
    reachable = reachable_frames(
        spec,
        human[:, 3],
        qpos,
        wrist_err > reach_tol,
        tol=reach_tol,
        seeds=cfg.ik.reach_seeds,
        iters=cfg.ik.reach_iters,
        solver=cfg.ik.solver,
    )
    rep = quality.quality_report(
        spec,
        qpos,
        dt,
        site_pos=sites,
        human_points=human,
        driven=sites[:, 2],
        target=human[:, 3],
        qpos_unsmoothed=q_unsmoothed,
        reachable=reachable,
        converged_tol_m=cfg.quality.converged_tol_m,
        flip_jump_rad=cfg.quality.flip_jump_rad,
        jump_rad=cfg.quality.jump_rad,
        extra={
            "mode": "improved",
            "time_scale": scale,
            "time_scale_probe": probe_scale,
            "time_scale_range": [float(slowdown.min()), float(slowdown.max())],
            "elbow_error_m": quality._stats(np.linalg.norm(sites[:, 1] - human[:, 2], axis=1)),
            "ik_iterations_mean": float(sol.iterations.mean()),
            "branch_restarts": int(sol.restarts.size),
            "ik_limit_violation_before_clip_rad": raw_violation,
            "reach_tol_m": reach_tol,
            "lateral_from": "other shoulder" if other is not None else "thorax",
            "gap_frames_filled": filled,
        },
    )
    cfg = ConfigDict(cfg.to_dict())
    cfg.timing.time_scale_used = scale
    return ReferenceMotion(
        robot=spec.name,
        joint_names=spec.joints,
        dt=dt,
        qpos=qpos,
        site_names=spec.site_names,
        site_pos=sites,
        human_points=human,
        mode="improved",
        source=motion.source,
        source_time=st,
        settings=to_dict(cfg),
        quality=rep,
        hand_closed=_hand(motion, st),
    )
