"""The two retargeting pipelines, composed from the modules beside this one.

``faithful``: the study (FACTS.md steps 3-6) with joint limits enforced.
``improved``: body-frame mapping, low-pass, physical timing, elbow + wrist IK with position
and velocity limits. Both return a :class:`moim.motion.ReferenceMotion` whose ``quality``
is :func:`moim.retarget.quality.quality_report`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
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
from moim.retarget import densify, quality, retime, smoothing, timing
from moim.retarget.base_matching import base_match
from moim.retarget.body_frame import mounting_matrix, to_robot_frame
from moim.retarget.ik_faithful import PointIK, solve_point_path
from moim.retarget.ik_improved import ArmIK, PathSolution, reachable_frames
from moim.retarget.rescale import chain_lengths, rescale_chain
from moim.retarget.settings import parse_pace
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
    mounting: np.ndarray | None = None,
) -> np.ndarray:
    """Robot-frame human chain (N, 4, 3) [m] at the source times ``st`` (N,) [s] of the rows
    (``mounting``: the robot base's orientation in the body frame, None: the identity)."""
    p = timing.resample(points, motion.fps, st)
    o = None if other is None else timing.resample(other, motion.fps, st)
    return to_robot_frame(p, o, motion.arm, lengths, mounting)


def _playback(
    probe: PathSolution, st: np.ndarray, motion: HumanMotion, tm: ConfigDict, spec: RobotSpec
) -> tuple[np.ndarray, np.ndarray, float]:
    """The "uniform" and "local" rules: the rows' source times, slow-down per row and overall
    slow-down [robot s / source s] from a velocity-unconstrained IK pass ``probe`` over the
    rows ``st`` at the person's clock: one factor for the clip (its fastest rows' speeds) or,
    with ``tm.rule == "local"``, one per stretch. A restart's jump onto the mirrored elbow
    branch is not a speed of the motion: the source holds still while the arm moves there at
    its speed limits."""
    dt = float(tm.dt)
    duration = (motion.num_frames - 1) / motion.fps
    ratio = timing.speed_ratios(probe.q, dt, spec.velocity_limits, tm.speed_margin)
    # a restart's move takes the robot time its joint speeds ask for, the source held
    holds = list(zip(st[probe.restarts - 1], dt * ratio[probe.restarts], strict=True))
    if tm.rule == "local":
        ratio[probe.restarts] = 0.0
        rows, slowdown = timing.local_time_grid(
            st, ratio, duration, dt, 1.0, tm.local_window_s, tm.max_time_scale, holds
        )
    else:
        steps = np.abs(np.diff(probe.q, axis=0))  # [rad] per row
        motion_steps = np.delete(steps, probe.restarts - 1, axis=0)
        peak = np.percentile(motion_steps, tm.speed_percentile, axis=0) / dt
        scale = timing.required_time_scale(
            peak, spec.velocity_limits, tm.speed_margin, tm.max_time_scale
        )
        if not holds:
            rows = timing.time_grid(motion.num_frames, motion.fps, dt, scale)
            return rows, np.full(len(rows), scale), scale
        rows, slowdown = timing.warped_time_grid([0.0], [scale], duration, dt, holds)
    return rows, slowdown, _overall_slowdown(rows, dt, duration)


def _overall_slowdown(rows: np.ndarray, dt: float, duration: float) -> float:
    """Robot time over source time of the whole clip (1 for a clip of one frame)."""
    return (len(rows) - 1) * dt / duration if duration > 0 else 1.0


def _limits(
    spec: RobotSpec, tm: ConfigDict, margin: float = 1.0
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Joint speed (J,) [rad/s], acceleration (J,) [rad/s^2] and jerk (J,) [rad/s^3] limits
    divided by ``margin``; acceleration and jerk None where the robot has none or
    ``tm.limit_acceleration`` is off."""
    on = bool(tm.limit_acceleration)
    acc = spec.acceleration_limits if on else None
    jerk = spec.jerk_limits if on else None
    return (
        spec.velocity_limits / margin,
        None if acc is None else acc / margin,
        None if jerk is None else jerk / margin,
    )


@dataclass
class _Timed:
    """The rows of a reference before the final limit guard: source times (N,) [s], joint
    angles (N, J) [rad], the unsmoothed pipeline's angles on the same rows (or None), the
    branch restarts, the IK's frames and iterations, and the seconds spent retiming."""

    st: np.ndarray
    q: np.ndarray
    q_unsmoothed: np.ndarray | None
    restarts: int
    ik_frames: int
    ik_iterations: int
    retime_seconds: float = 0.0


# Speed-ups over the time-optimal timing tried against ``timing.lag_budget_m``, fastest first.
SPEED_UPS = (1.5, 1.25)
# The lag budget's 95th percentile, as a multiple of its mean.
LAG_P95 = 2.5


def _wrist_error(spec: RobotSpec, q: np.ndarray, human: np.ndarray) -> np.ndarray:
    """Wrist site of ``q`` (N, J) [rad] to the human wrist target of ``human`` (N, 4, 3) [m]."""
    return np.linalg.norm(Kinematics(spec).sites(q)[:, 2] - human[:, 3], axis=1)


def _faster_within_budget(
    plan: retime.Retimed, path_q: np.ndarray, st0: np.ndarray, ik: ArmIK, targets, spec, tm
) -> tuple[retime.Retimed, int, int]:
    """``plan`` (the time-optimal timing of the path ``path_q`` at ``st0``), or the fastest of
    :data:`SPEED_UPS` times it whose rows, solved again by the speed-limited IK and kept
    within the real limits, stay within ``tm.lag_budget_m`` of ``plan``'s wrist error to the
    person (mean; ``LAG_P95`` times it at the 95th percentile). Returns the timing kept and
    the IK's frames and iterations spent trying."""
    budget, dt = float(tm.lag_budget_m), float(tm.dt)
    frames = iters = 0
    if budget <= 0:
        return plan, frames, iters
    vmax, amax, _ = _limits(spec, tm, tm.speed_margin)
    base = _wrist_error(spec, plan.q, targets(plan.source_time))
    for up in SPEED_UPS:
        fast = retime.time_optimal(path_q, st0, dt, up * vmax, None if amax is None else up * amax)
        human = targets(fast.source_time)
        sol = ik.solve_path(human[:, 3], human[:, 2], velocity_limits=True)
        frames, iters = frames + len(fast.q), iters + int(sol.iterations.sum())
        q = retime.limit_filter(sol.q, dt, *_limits(spec, tm), spec.joint_limits)
        err = _wrist_error(spec, q, human)
        if (
            err.mean() <= base.mean() + budget
            and np.percentile(err, 95) <= np.percentile(base, 95) + LAG_P95 * budget
        ):
            return (
                retime.Retimed(q=q, source_time=fast.source_time, slowdown=fast.slowdown),
                frames,
                iters,
            )
    return plan, frames, iters


def _time_optimal(
    ik_for, targets, raw_targets, motion: HumanMotion, tm: ConfigDict, spec: RobotSpec
) -> _Timed:
    """The "optimal" rule of the "fastest" pace: the IK's path at the person's clock, with no
    joint asked for more than ``max_local_slowdown`` times its speed limit, retimed by
    :func:`moim.retarget.retime.time_optimal`."""
    dt, k = float(tm.dt), float(tm.max_local_slowdown)
    st0 = timing.time_grid(motion.num_frames, motion.fps, dt, 1.0)
    human0 = targets(st0)
    ik = ik_for(dt * k)
    path = ik.solve_path(human0[:, 3], human0[:, 2], velocity_limits=True)
    frames, iters = len(st0), int(path.iterations.sum())
    if len(st0) < 2:
        return _Timed(st0, path.q, None, 0, frames, iters)
    t0 = time.perf_counter()
    plan = retime.time_optimal(path.q, st0, dt, *_limits(spec, tm, tm.speed_margin)[:2])
    retime_s = time.perf_counter() - t0
    plan, f, i = _faster_within_budget(plan, path.q, st0, ik_for(dt), targets, spec, tm)
    frames, iters = frames + f, iters + i
    q_un = None
    if raw_targets is not None:
        raw0 = raw_targets(st0)
        un = ik.solve_path(raw0[:, 3], raw0[:, 2], velocity_limits=True)
        frames, iters = frames + len(st0), iters + int(un.iterations.sum())
        q_un = CubicSpline(st0, un.q, axis=0)(plan.source_time)
    return _Timed(plan.source_time, plan.q, q_un, int(path.restarts.size), frames, iters, retime_s)


def _fixed_or_rule(
    ik_for, targets, raw_targets, motion: HumanMotion, tm: ConfigDict, spec: RobotSpec, factor
) -> _Timed:
    """A fixed slow-down ``factor`` (realtime = 1), or, with ``factor`` None, the "uniform" or
    "local" rule: the rows' source times, then the velocity-limited IK over them."""
    dt = float(tm.dt)
    ik = ik_for(dt)
    frames = iters = 0
    if factor is None:
        st = timing.time_grid(motion.num_frames, motion.fps, dt, 1.0)
        probe = ik.solve_path(targets(st)[:, 3], targets(st)[:, 2], velocity_limits=False)
        frames, iters = len(st), int(probe.iterations.sum())
        st, _, _ = _playback(probe, st, motion, tm, spec)
    else:
        st = timing.time_grid(motion.num_frames, motion.fps, dt, factor)
    human = targets(st)
    sol = ik.solve_path(human[:, 3], human[:, 2], velocity_limits=True)
    frames, iters = frames + len(st), iters + int(sol.iterations.sum())
    q_un = None
    if raw_targets is not None:
        raw = raw_targets(st)
        un = ik.solve_path(raw[:, 3], raw[:, 2], velocity_limits=True)
        frames, iters = frames + len(st), iters + int(un.iterations.sum())
        q_un = un.q
    return _Timed(st, sol.q, q_un, int(sol.restarts.size), frames, iters)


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
    factor = parse_pace(tm.pace)
    ik_cfg = cfg.ik.to_dict()
    if not ik_cfg["velocity_limits"]:
        raise ConfigError(
            "ik.velocity_limits=false is no longer supported: the pace keeps the limits"
        )
    iks: dict[float, ArmIK] = {}

    def ik_for(control_dt: float) -> ArmIK:
        if control_dt not in iks:
            iks[control_dt] = ArmIK(spec, ik_cfg, control_dt)
        return iks[control_dt]

    rotation = [float(v) for v in cfg.mounting.rotation_deg]
    mount = None if not any(rotation) else mounting_matrix(rotation)

    def targets(st: np.ndarray) -> np.ndarray:
        return _targets(pts, oth, motion, st, lengths, mount)

    def raw_targets(st: np.ndarray) -> np.ndarray:
        return _targets(raw, other, motion, st, lengths, mount)

    t0 = time.perf_counter()
    unsmoothed = raw_targets if cfg.quality.compare_unsmoothed else None
    if factor is None and tm.rule == "optimal":
        timed = _time_optimal(ik_for, targets, unsmoothed, motion, tm, spec)
    else:
        timed = _fixed_or_rule(ik_for, targets, unsmoothed, motion, tm, spec, factor)
    st, q_unsmoothed = timed.st, timed.q_unsmoothed
    human = targets(st)
    duration = (motion.num_frames - 1) / motion.fps
    scale = _overall_slowdown(st, dt, duration)
    slow = quality.slowdown_stats(st, dt, duration)
    # the final guard: every row within the speed, acceleration and jerk limits themselves
    q_guarded = retime.limit_filter(timed.q, dt, *_limits(spec, tm), spec.joint_limits)
    guard_change = float(np.abs(q_guarded - timed.q).max()) if len(st) else 0.0
    ik_frames, ik_iters = timed.ik_frames, timed.ik_iterations
    ik_seconds = time.perf_counter() - t0 - timed.retime_seconds
    stats.update(
        ik_frames=ik_frames,
        ik_seconds=ik_seconds,
        ik_iterations=ik_iters,
        retime_seconds=timed.retime_seconds,
    )

    lo, hi = spec.joint_limits[:, 0], spec.joint_limits[:, 1]
    raw_violation = float(np.maximum(q_guarded - hi, lo - q_guarded).clip(min=0).max())
    qpos = np.clip(q_guarded, lo, hi)  # the IK keeps q inside; this removes round-off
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
            "pace": tm.pace,
            "timing_rule": tm.rule if factor is None else "fixed",
            "time_scale": scale,
            "time_scale_range": [slow["min"], slow["max"]],
            "slowdown": slow,
            "elbow_error_m": quality._stats(np.linalg.norm(sites[:, 1] - human[:, 2], axis=1)),
            "ik_iterations_per_frame": ik_iters / max(ik_frames, 1),
            "branch_restarts": timed.restarts,
            "limit_guard_change_rad": guard_change,
            "ik_limit_violation_before_clip_rad": raw_violation,
            "reach_tol_m": reach_tol,
            "lateral_from": "other shoulder" if other is not None else "thorax",
            "mounting_rotation_deg": rotation,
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
