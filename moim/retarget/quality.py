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
    acc_limits = getattr(spec, "acceleration_limits", None)
    jitter = np.sqrt(np.mean(jerk**2, axis=0))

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
        "acc_ratio": None if acc_limits is None else _list(peak_a / np.asarray(acc_limits), 4),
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
        + (f"  time scale {rep['time_scale']:.3g}" if "time_scale" in rep else "")
        + _local_range(rep.get("time_scale_range")),
        f"joint-limit violation max {rep['max_limit_violation_rad']:.3g} rad "
        f"({rep['rows_outside_limits']} rows)",
        f"peak speed / limit   {' '.join(f'{r:.2f}' for r in rep['speed_ratio'])}  (max {rep['max_speed_ratio']:.2f})",
        f"peak acc [rad/s^2]   {' '.join(f'{a:.3g}' for a in rep['peak_acc_rad_s2'])}",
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
    flips = (
        f"elbow flips {rep['elbow_flips']}  jumps {rep['jumps']}  "
        f"(joint-4 sign changes through the straight arm: {rep['elbow_sign_changes']})"
    )
    if rep.get("branch_restarts"):
        flips += f"  branch restarts {rep['branch_restarts']} (one-sided elbow)"
    lines.append(flips)
    return "\n".join(lines)
