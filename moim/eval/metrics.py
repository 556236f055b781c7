"""Imitation metrics: pure functions of arrays, in physical units.

Every function takes the robot's trajectory and the reference's, row-aligned (row ``t`` of
both is the same instant), positions in the robot base frame [m] and joint angles [rad].
Errors are signed as ``reference - robot`` where a sign is kept.

The study's three metrics (Table 5.2) follow the study's REPORT, not its code: its code
summed only the last joint's signed error (an indentation slip) and took link centres of
mass after the reference had advanced one frame. Here ``delta_similarity`` sums every joint,
and link positions are the link frames' origins (joint centres) at the same row as the
reference they are compared with.
"""

from __future__ import annotations

import numpy as np

# Shapes used below: T rows (time), J joints, L links, D any feature size.


def joint_errors(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Signed joint errors ``q_ref - q`` (T, J) [rad]."""
    return np.asarray(q_ref, np.float64) - np.asarray(q, np.float64)


def similarity_series(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Per-frame signed sum over joints of ``q_ref - q`` (T,) [rad].

    Positive when the robot's angles are, summed, below the reference's. Errors of opposite
    sign cancel: this is the study's definition, kept for comparison with Table 5.2.
    """
    return joint_errors(q, q_ref).sum(axis=1)


def delta_similarity(q: np.ndarray, q_ref: np.ndarray) -> float:
    """The study's delta_similarity [rad]: ``mean_t sum_j (q_ref[t, j] - q[t, j])``.

    Signed; the report's definition (every joint summed), not its code's (last joint only).
    """
    return float(similarity_series(q, q_ref).mean())


def ee_error_series(ee: np.ndarray, ee_ref: np.ndarray) -> np.ndarray:
    """Per-frame Euclidean end-effector error ``|x_ee_ref - x_ee|`` (T,) [m], ee (T, 3)."""
    return np.linalg.norm(np.asarray(ee_ref, np.float64) - np.asarray(ee, np.float64), axis=-1)


def delta_end_eff(ee: np.ndarray, ee_ref: np.ndarray) -> float:
    """The study's delta_end-eff [m]: time mean of ``|x_ee_ref - x_ee|``; ee (T, 3), base frame."""
    return float(ee_error_series(ee, ee_ref).mean())


def max_ee_error(ee: np.ndarray, ee_ref: np.ndarray) -> float:
    """Largest end-effector error over the rollout ``max_t |x_ee_ref - x_ee|`` [m]."""
    return float(ee_error_series(ee, ee_ref).max())


def link_error_series(links: np.ndarray, links_ref: np.ndarray) -> np.ndarray:
    """Per-frame, per-link position error ``|x_link_ref - x_link|`` (T, L) [m]; links (T, L, 3)."""
    diff = np.asarray(links_ref, np.float64) - np.asarray(links, np.float64)
    return np.linalg.norm(diff, axis=-1)


def mpjpe_series(links: np.ndarray, links_ref: np.ndarray) -> np.ndarray:
    """Per-frame mean over links of ``|x_link_ref - x_link|`` (T,) [m]."""
    return link_error_series(links, links_ref).mean(axis=1)


def delta_mpjpe(links: np.ndarray, links_ref: np.ndarray) -> float:
    """The study's delta_MPJPE [m]: mean over time and links of ``|x_link_ref - x_link|``.

    ``links`` (T, L, 3) are link frame origins in the base frame, taken at the same row as
    the reference (the study's code used centres of mass one frame late).
    """
    return float(mpjpe_series(links, links_ref).mean())


def moving_links(links: np.ndarray, links_ref: np.ndarray, tol_m: float = 1e-6) -> np.ndarray:
    """Links (L,) bool whose position, robot's or reference's, moves by more than ``tol_m`` [m].

    On a serial arm the first links' frame origins can lie on fixed axes (the iiwa's link1
    and link2 origins never move): they always score 0 and dilute a mean over links.
    """
    span = np.maximum(np.ptp(np.asarray(links), axis=0), np.ptp(np.asarray(links_ref), axis=0))
    return np.asarray(np.linalg.norm(span, axis=-1) > tol_m)


def delta_mpjpe_moving(links: np.ndarray, links_ref: np.ndarray) -> float:
    """delta_MPJPE [m] over the links that move (:func:`moving_links`) only; 0 if none move."""
    mask = moving_links(links, links_ref)
    if not mask.any():
        return 0.0
    return float(link_error_series(links, links_ref)[:, mask].mean())


def mean_abs_joint_error(q: np.ndarray, q_ref: np.ndarray) -> np.ndarray:
    """Mean absolute error per joint ``mean_t |q_ref - q|`` (J,) [rad]."""
    return np.abs(joint_errors(q, q_ref)).mean(axis=0)


def lag(x: np.ndarray, x_ref: np.ndarray, dt: float, max_shift_s: float = 1.0) -> float:
    """Time shift [s] that best aligns the robot's path ``x`` with the reference's ``x_ref``.

    For each whole-frame shift ``k`` with ``|k| dt <= max_shift_s`` (and at most half the rows),
    the cost is the mean over the overlap of ``|x[t + k] - x_ref[t]|^2`` (``x`` (T, D), any
    units, e.g. end-effector positions [m]); the best ``k`` is refined to a fraction of a frame
    by a parabola through its neighbours. Positive: the robot is late (it reaches a
    reference point ``lag`` seconds after the reference does); negative: early.
    """
    x = np.asarray(x, np.float64).reshape(len(x), -1)
    x_ref = np.asarray(x_ref, np.float64).reshape(len(x_ref), -1)
    if x.shape != x_ref.shape:
        raise ValueError(f"lag: shapes differ: {x.shape} vs {x_ref.shape}")
    n = x.shape[0]
    k_max = int(min(np.floor(max_shift_s / dt + 1e-9), n // 2))
    if k_max < 1:
        return 0.0
    shifts = np.arange(-k_max, k_max + 1)
    cost = np.empty(shifts.size)
    for i, k in enumerate(shifts):
        a = x[max(k, 0) : n + min(k, 0)]
        b = x_ref[max(-k, 0) : n - max(k, 0)]
        cost[i] = np.mean(np.sum((a - b) ** 2, axis=1))
    i = int(np.argmin(cost))
    frac = 0.0
    if 0 < i < shifts.size - 1:
        c0, c1, c2 = cost[i - 1], cost[i], cost[i + 1]
        curv = c0 - 2.0 * c1 + c2
        if curv > 0:
            frac = float(np.clip(0.5 * (c0 - c2) / curv, -0.5, 0.5))
    return float((shifts[i] + frac) * dt)


def jerk_rms(q: np.ndarray, dt: float) -> float:
    """RMS joint jerk [rad/s^3]: root mean square over rows and joints of ``d^3 q / dt^3``.

    Third finite differences of the joint angles (T, J) sampled every ``dt`` seconds; needs
    T >= 4 (else 0). Used as the jitter measure: compare the robot's value with the
    reference's own (``jitter_ratio``), since a fast reference has jerk of its own.
    """
    q = np.asarray(q, np.float64)
    if q.shape[0] < 4:
        return 0.0
    d3 = np.diff(q, n=3, axis=0) / dt**3
    return float(np.sqrt(np.mean(d3**2)))


def success_mask(
    ee_err: np.ndarray, q_err: np.ndarray, ee_tol_m: float = 0.02, joint_sum_tol_rad: float = 0.1
) -> np.ndarray:
    """Frames (T,) bool where ``|x_ee_ref - x_ee| < ee_tol_m`` [m] and the summed absolute
    joint error ``sum_j |q_ref - q| < joint_sum_tol_rad`` [rad] (the study's success test).

    ``ee_err`` (T,) [m], ``q_err`` (T, J) signed joint errors [rad].
    """
    joint_sum = np.abs(np.asarray(q_err, np.float64)).sum(axis=1)
    return np.asarray((np.asarray(ee_err) < ee_tol_m) & (joint_sum < joint_sum_tol_rad))


def success_rate(
    ee_err: np.ndarray, q_err: np.ndarray, ee_tol_m: float = 0.02, joint_sum_tol_rad: float = 0.1
) -> float:
    """Share of frames in [0, 1] that pass :func:`success_mask`."""
    return float(success_mask(ee_err, q_err, ee_tol_m, joint_sum_tol_rad).mean())


def saturation_mask(torque: np.ndarray, torque_limit: np.ndarray, frac: float = 0.99) -> np.ndarray:
    """Frames (T,) bool where any joint's ``|torque| >= frac * limit``; torque (T, J) [N m],
    limit (J,) [N m]. Joints with a non-positive or infinite limit are never saturated."""
    torque = np.abs(np.asarray(torque, np.float64))
    limit = np.asarray(torque_limit, np.float64)
    valid = np.isfinite(limit) & (limit > 0)
    sat = (torque >= frac * np.where(valid, limit, np.inf)) & valid
    return np.asarray(sat.any(axis=1))


def saturation_share(torque: np.ndarray, torque_limit: np.ndarray, frac: float = 0.99) -> float:
    """Share of frames in [0, 1] where any actuator is at >= ``frac`` of its torque limit."""
    return float(saturation_mask(torque, torque_limit, frac).mean())
