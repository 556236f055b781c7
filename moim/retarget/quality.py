"""The quality report of a reference motion: feasibility, smoothness, fidelity.

Every number is in physical units; ``quality_report`` returns a JSON-able dict (stored in
the reference file, key ``quality``) and ``format_report`` renders it for the terminal.

Definitions (``q`` (T, J) [rad] at ``dt`` [s] per row, finite differences between rows):

* ``max_limit_violation_rad``: max over rows and joints of how far ``q`` is outside the
  robot's joint limits (0 when inside). ``rows_outside_limits``: rows with any violation.
* ``peak_speed_rad_s`` / ``speed_ratio``: max ``|q[t+1] - q[t]| / dt`` per joint, and that
  divided by the robot's velocity limit (<= 1 is feasible).
* ``peak_acc_rad_s2``: max ``|q[t+1] - 2 q[t] + q[t-1]| / dt^2`` per joint;
  ``acc_ratio`` against ``acceleration_limits`` when the robot description has them (the
  iiwa's are not published; then null).
* ``max_acc_ratio``: the largest ``acc_ratio``; ``max_jerk_ratio``: the largest ``|Δ³q| /
  dt^3`` over the robot's jerk limit where its description has them (else null).
* ``rows_at_joint_limits``: rows where some joint moves at >= 98 % of its speed or
  acceleration limit (where the limits, not the person, decide the motion: near a
  singularity, or a person faster than the arm), and ``wrist_error_at_joint_limits_m`` the
  wrist error on those rows (mean, p95, max).
* ``slowdown`` (improved mode): the robot's time over the person's, overall and per stretch
  of source time (:func:`slowdown_stats`); ``time_scale`` is its ``overall``,
  ``time_scale_range`` its per-stretch ``[min, max]``.
* ``mounting_rotation_deg`` (improved mode): the robot base's orientation in the person's
  body frame the reference was made with (setting ``mounting.rotation_deg``).
* ``jitter_rad_s3``: RMS over rows of the third difference ``|Δ³q| / dt^3`` per joint
  (jerk; high-frequency noise dominates it), and ``jitter_rms_rad_s3`` the RMS over joints.
* ``amplitude_kept``: per joint, the RMS about the mean of ``q`` divided by that of the
  unsmoothed IK (the same pipeline with smoothing off), for joints that move (> 1e-3 rad
  RMS in the unsmoothed IK); ``amplitude_kept_mean`` their mean. 1 = amplitude kept.
* ``segment_cosine``: per segment (``upper_arm`` = shoulder -> elbow, ``forearm`` = elbow ->
  wrist), the cosine between the human direction (retargeted human points) and the robot
  direction (FK of ``q`` at the shoulder/elbow/wrist sites): mean, min, 5th percentile.
* ``wrist_error_m``: distance from the point the IK drives (improved: the wrist site;
  faithful: the study's end-effector, body ``link7``) to its target, over rows: mean, p95,
  max. ``not_converged_rows``: rows where it exceeds ``converged_tol_m``.
* ``reachable_fraction`` and ``wrist_error_reachable_m``: when a reachability mask is given
  (improved mode: some joint-limited pose reaches the target within 1 mm), the fraction of
  reachable rows and the wrist error on those rows only.
* ``elbow_flips``: rows where the arm switches to the mirror elbow branch by a jump: joint 4
  changes sign with ``|Δq4| > flip_jump_rad``, or joint 1 or 3 moves by more than pi/2 in
  one row. ``elbow_sign_changes``: every sign change of joint 4 between states with
  ``|q4| > 0.2`` rad (continuous passes through the straight arm included; informative).
  ``jumps``: rows where ``|q[t+1] - q[t]|`` over joints 1-6 exceeds ``jump_rad`` (the
  study's own gap criterion). ``branch_restarts`` (improved mode): how often an arm whose
  elbow bends one way only moved onto its mirrored elbow branch
  (:meth:`moim.retarget.ik_improved.ArmIK.solve_path`); printed when not 0.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from moim.robots import RobotSpec

# A joint "runs at its limit" at this share of its speed or acceleration limit.
LIMIT_SHARE = 0.98


def _stats(x: np.ndarray) -> dict[str, float]:
    x = np.asarray(x, np.float64)
    if x.size == 0:
        return {"mean": float("nan"), "p95": float("nan"), "max": float("nan")}
    return {"mean": float(x.mean()), "p95": float(np.percentile(x, 95)), "max": float(x.max())}


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _list(x: np.ndarray, nd: int = 6) -> list[float]:
    return [round(float(v), nd) for v in np.asarray(x).ravel()]


def elbow_sign_changes(q4: np.ndarray, deadband: float = 0.2) -> int:
    """Number of sign changes of joint 4 [rad] between states outside ``+-deadband``."""
    state = np.sign(q4) * (np.abs(q4) > deadband)
    held = state[state != 0]
    return int(np.count_nonzero(np.diff(held) != 0))


def elbow_flips(q: np.ndarray, jump: float) -> int:
    """Rows (of ``q`` (T, J) [rad]) where the elbow branch flips by a jump (module docstring)."""
    dq = np.diff(q, axis=0)
    sign_jump = (np.sign(q[1:, 3]) != np.sign(q[:-1, 3])) & (np.abs(dq[:, 3]) > jump)
    spin = (np.abs(dq[:, 0]) > np.pi / 2) | (np.abs(dq[:, 2]) > np.pi / 2)
    return int(np.count_nonzero(sign_jump | spin))


def quality_report(
    spec: RobotSpec,
    qpos: np.ndarray,
    dt: float,
    *,
    site_pos: np.ndarray,
    human_points: np.ndarray,
    driven: np.ndarray,
    target: np.ndarray,
    qpos_unsmoothed: np.ndarray | None = None,
    reachable: np.ndarray | None = None,
    converged_tol_m: float = 0.01,
    flip_jump_rad: float = 0.5,
    jump_rad: float = 0.5,
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The report (see the module docstring for every definition).

    ``qpos`` (T, J) [rad]; ``site_pos`` (T, 4, 3) [m] FK at shoulder, elbow, wrist, ee;
    ``human_points`` (T, 4, 3) [m] retargeted [thorax, shoulder, elbow, wrist], robot base
    frame; ``driven`` / ``target`` (T, 3) [m] the IK's point and its target;
    ``qpos_unsmoothed`` (T, J) [rad] the same pipeline without smoothing; ``reachable``
    (T,) bool.
    """
    q = np.asarray(qpos, np.float64)
    lo, hi = spec.joint_limits[:, 0], spec.joint_limits[:, 1]
    viol = np.maximum(q - hi, lo - q).clip(min=0.0)
    vel = np.abs(np.diff(q, axis=0)) / dt
    acc = np.abs(np.diff(q, n=2, axis=0)) / dt**2 if q.shape[0] > 2 else np.zeros((1, q.shape[1]))
    jerk = np.diff(q, n=3, axis=0) / dt**3 if q.shape[0] > 3 else np.zeros((1, q.shape[1]))
    peak_v, peak_a = vel.max(axis=0), acc.max(axis=0)
    acc_limits = spec.acceleration_limits
    jitter = np.sqrt(np.mean(jerk**2, axis=0))
    # rows where some joint runs at (>= LIMIT_SHARE of) its speed or acceleration limit
    at_limit = np.zeros(q.shape[0], bool)
    if q.shape[0] > 1:
        fast = (vel / spec.velocity_limits >= LIMIT_SHARE).any(axis=1)
        at_limit[1:] |= fast
        at_limit[:-1] |= fast
    if acc_limits is not None and q.shape[0] > 2:
        hard = (acc / acc_limits >= LIMIT_SHARE).any(axis=1)
        at_limit[1:-1] |= hard

    err = np.linalg.norm(np.asarray(driven) - np.asarray(target), axis=1)
    rep: dict[str, Any] = {
        "rows": int(q.shape[0]),
        "dt_s": float(dt),
        "duration_s": round(float(q.shape[0] * dt), 4),
        "max_limit_violation_rad": float(viol.max()),
        "rows_outside_limits": int((viol > 0).any(axis=1).sum()),
        "peak_speed_rad_s": _list(peak_v),
        "speed_ratio": _list(peak_v / spec.velocity_limits, 4),
        "max_speed_ratio": round(float(np.max(peak_v / spec.velocity_limits)), 4),
        "peak_acc_rad_s2": _list(peak_a, 4),
        "acc_ratio": None if acc_limits is None else _list(peak_a / acc_limits, 4),
        "max_acc_ratio": None
        if acc_limits is None
        else round(float(np.max(peak_a / acc_limits)), 4),
        "max_jerk_ratio": None
        if spec.jerk_limits is None
        else round(float(np.max(np.abs(jerk).max(axis=0) / spec.jerk_limits)), 4),
        "jitter_rad_s3": _list(jitter, 4),
        "jitter_rms_rad_s3": float(np.sqrt(np.mean(jitter**2))),
    }
    if qpos_unsmoothed is not None:
        ref_rms = np.std(np.asarray(qpos_unsmoothed, np.float64), axis=0)
        moving = ref_rms > 1e-3
        kept = np.where(moving, np.std(q, axis=0) / np.where(moving, ref_rms, 1.0), np.nan)
        rep["amplitude_kept"] = [
            None if not m else round(float(k), 4) for k, m in zip(kept, moving, strict=True)
        ]
        rep["amplitude_kept_mean"] = float(np.nanmean(kept)) if moving.any() else None
    hp, sp = np.asarray(human_points), np.asarray(site_pos)
    cos = {}
    for name, (a, b) in {"upper_arm": (1, 2), "forearm": (2, 3)}.items():
        hc = np.sum(_unit(hp[:, b] - hp[:, a]) * _unit(sp[:, b - 1] - sp[:, a - 1]), axis=1)
        cos[name] = {
            "mean": float(hc.mean()),
            "min": float(hc.min()),
            "p5": float(np.percentile(hc, 5)),
        }
    rep["segment_cosine"] = cos
    rep["wrist_error_m"] = _stats(err)
    rep["converged_tol_m"] = float(converged_tol_m)
    rep["not_converged_rows"] = int((err > converged_tol_m).sum())
    rep["rows_at_joint_limits"] = int(at_limit.sum())
    rep["wrist_error_at_joint_limits_m"] = _stats(err[at_limit]) if at_limit.any() else None
    if reachable is not None:
        reachable = np.asarray(reachable, bool)
        rep["reachable_fraction"] = float(reachable.mean())
        rep["wrist_error_reachable_m"] = _stats(err[reachable])
    rep["elbow_flips"] = elbow_flips(q, flip_jump_rad)
    rep["elbow_sign_changes"] = elbow_sign_changes(q[:, 3])
    rep["jumps"] = int((np.linalg.norm(np.diff(q[:, :6], axis=0), axis=1) > jump_rad).sum())
    if extra:
        rep.update(extra)
    return rep


# Length of the stretches of source time over which the slow-down is reported [s].
STRETCH_S = 1.0


def slowdown_stats(
    source_time: np.ndarray, dt: float, duration: float, stretch_s: float = STRETCH_S
) -> dict[str, Any]:
    """How much slower than the person a reference plays [robot s / source s].

    ``source_time`` (N,) [s] of the rows, one row per ``dt`` [s] of robot time, over a source
    of ``duration`` [s]. ``overall``: the robot's duration over the source's. Per stretch of
    ``stretch_s`` source seconds (the last one merged into the one before when shorter than
    half of it): the robot time its rows take, over its length; ``per_stretch`` lists them,
    ``min``, ``median`` and ``max`` summarise them.
    """
    st = np.asarray(source_time, np.float64)
    if duration <= 0 or st.size < 2:
        return {"overall": 1.0, "stretch_s": stretch_s, "per_stretch": [1.0], "min": 1.0,
                "median": 1.0, "max": 1.0}  # fmt: skip
    n = max(1, int(np.floor(duration / stretch_s + 1e-9)))
    if duration - n * stretch_s >= 0.5 * stretch_s:
        n += 1
    edges = np.minimum(np.arange(n + 1) * stretch_s, duration)
    edges[-1] = duration
    idx = np.clip(np.searchsorted(edges, st, side="right") - 1, 0, n - 1)
    per = np.bincount(idx, minlength=n) * dt / np.diff(edges)
    return {
        "overall": float((st.size - 1) * dt / duration),
        "stretch_s": stretch_s,
        "per_stretch": _list(per, 3),
        "min": float(per.min()),
        "median": float(np.median(per)),
        "max": float(per.max()),
    }


def _local_range(span: list[float] | None) -> str:
    """ " (local 1-31.9)" for a time scale that varies along the clip, else ""."""
    if not span or span[1] - span[0] <= 1e-9 * span[1]:
        return ""
    return f" (local {span[0]:.3g}-{span[1]:.3g})"


def format_report(rep: dict[str, Any]) -> str:
    """A few readable lines of a quality report."""

    def f(x: Any) -> str:
        return "n/a" if x is None else f"{x:.3g}" if isinstance(x, float) else str(x)

    w, c = rep["wrist_error_m"], rep["segment_cosine"]
    lines = [
        f"rows {rep['rows']}  dt {rep['dt_s']:.4g} s  duration {rep['duration_s']:.3f} s"
        + (
            f"  pace {rep['pace']}: {rep['time_scale']:.3g}x slower than the person"
            if "pace" in rep
            else f"  time scale {rep['time_scale']:.3g}"
            if "time_scale" in rep
            else ""
        )
        + _local_range(rep.get("time_scale_range")),
        f"joint-limit violation max {rep['max_limit_violation_rad']:.3g} rad "
        f"({rep['rows_outside_limits']} rows)",
        f"peak speed / limit   {' '.join(f'{r:.2f}' for r in rep['speed_ratio'])}  (max {rep['max_speed_ratio']:.2f})",
        f"peak acc [rad/s^2]   {' '.join(f'{a:.3g}' for a in rep['peak_acc_rad_s2'])}"
        + (f"  (max {rep['max_acc_ratio']:.2f} of the limit)" if rep.get("max_acc_ratio") else ""),
        f"jitter (RMS jerk)    {rep['jitter_rms_rad_s3']:.4g} rad/s^3",
        f"amplitude kept       {f(rep.get('amplitude_kept_mean'))} (vs unsmoothed IK)",
        f"segment cosine       upper arm {c['upper_arm']['mean']:.4f} (min {c['upper_arm']['min']:.3f})"
        f"  forearm {c['forearm']['mean']:.4f} (min {c['forearm']['min']:.3f})",
        f"wrist error [m]      mean {w['mean']:.4g}  p95 {w['p95']:.4g}  max {w['max']:.4g}"
        f"  not converged (> {rep['converged_tol_m']:g} m): {rep['not_converged_rows']} rows",
    ]
    if "reachable_fraction" in rep:
        r = rep["wrist_error_reachable_m"]
        lines.append(
            f"reachable rows       {100 * rep['reachable_fraction']:.1f} %  wrist error there: "
            f"mean {f(r['mean'])}  p95 {f(r['p95'])}  max {f(r['max'])}"
        )
    if rep.get("rows_at_joint_limits"):
        a = rep["wrist_error_at_joint_limits_m"]
        lines.append(
            f"at joint limits      {rep['rows_at_joint_limits']} rows (speed or acceleration):"
            f" wrist error there mean {f(a['mean'])}  max {f(a['max'])} m"
        )
    flips = (
        f"elbow flips {rep['elbow_flips']}  jumps {rep['jumps']}  "
        f"(joint-4 sign changes through the straight arm: {rep['elbow_sign_changes']})"
    )
    if rep.get("branch_restarts"):
        flips += f"  branch restarts {rep['branch_restarts']} (one-sided elbow)"
    lines.append(flips)
    return "\n".join(lines)
