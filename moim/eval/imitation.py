"""End-to-end imitation: the robot against the person, not against its own reference.

Every reference moim makes stores the person it was made from: per row, the rescaled human
arm (thorax, shoulder, elbow, wrist; robot base frame [m], at the robot's own link lengths:
:mod:`moim.retarget.body_frame`) and the source time the row shows. The tracking metrics of
:mod:`moim.eval.report` compare the robot with the reference; the metrics here compare the
robot (and the reference) with that person, so that neither the retargeting's error nor the
slow-down can hide behind good tracking:

* ``wrist_error_m`` / ``elbow_error_m``: distance [m] from the robot's wrist (joint 6 centre)
  / elbow (joint 4 centre) site to the person's wrist / elbow, over rows: mean, p95, max;
* ``upper_arm_cos`` / ``forearm_cos``: cosine between the robot's shoulder -> elbow /
  elbow -> wrist direction and the person's, over rows: mean, min;
* ``reference_wrist_error_m`` / ``reference_elbow_error_m``: the same distances for the
  reference's own sites (what the retargeting left; 0 would be a perfect reference);
* ``slowdown``: robot time over the person's time for the stretch of motion the rows cover
  (1 = the person's pace), overall and per second of the person's motion
  (:func:`moim.retarget.quality.slowdown_stats`);
* ``lag_s``: time shift [s of robot time] that best aligns the robot's wrist path with the
  person's (:func:`moim.eval.metrics.lag`; positive = the robot late).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from moim.eval import metrics as M
from moim.retarget.quality import slowdown_stats

# Site rows of a rollout / reference (shoulder, elbow, wrist, ee) and person rows (thorax,
# shoulder, elbow, wrist).
_SITE = {"shoulder": 0, "elbow": 1, "wrist": 2}
_PERSON = {"shoulder": 1, "elbow": 2, "wrist": 3}

DEFINITIONS: dict[str, str] = {
    "person.wrist_error_m": "robot wrist site (joint 6 centre) to the rescaled person's wrist "
    "[m], robot base frame, over rows: mean, p95, max",
    "person.elbow_error_m": "robot elbow site (joint 4 centre) to the rescaled person's elbow "
    "[m]: mean, p95, max",
    "person.upper_arm_cos": "cosine between the robot's and the person's shoulder -> elbow "
    "directions: mean, min",
    "person.forearm_cos": "cosine between the robot's and the person's elbow -> wrist "
    "directions: mean, min",
    "person.reference_wrist_error_m": "the reference's wrist site to the person's wrist [m] "
    "(the retargeting's share of the error): mean, p95, max",
    "person.reference_elbow_error_m": "the reference's elbow site to the person's elbow [m]",
    "person.slowdown": "robot time / the person's time over the motion the rows cover, overall "
    "and per second of the person's motion (1 = the person's pace)",
    "person.lag_s": "time shift [s] minimising the mean squared distance between the robot's "
    "and the person's wrist paths within +-lag_max_shift_s; positive = robot late",
}


@dataclass(frozen=True)
class PersonRows:
    """The person on a rollout's rows: ``points`` (T, 4, 3) [m] thorax, shoulder, elbow,
    wrist (robot base frame, rescaled) and ``source_time`` (T,) [s] of the person's motion."""

    points: np.ndarray
    source_time: np.ndarray


def person_rows(
    human_points: np.ndarray,
    source_time: np.ndarray,
    ref_dt: float,
    first_row: float,
    rows: int,
    dt: float,
) -> PersonRows:
    """The person on ``rows`` rollout rows of period ``dt`` [s] that start at reference row
    ``first_row`` (fractional; the reference has ``human_points`` (R, 4, 3) [m] and
    ``source_time`` (R,) [s] at one row per ``ref_dt`` [s]): linear in the row index."""
    hp = np.asarray(human_points, np.float64)
    pos = np.clip(first_row + np.arange(rows) * dt / ref_dt, 0.0, hp.shape[0] - 1.0)
    idx = np.arange(hp.shape[0], dtype=np.float64)
    flat = hp.reshape(hp.shape[0], -1)
    pts = np.stack([np.interp(pos, idx, col) for col in flat.T], axis=1)
    st = np.interp(pos, idx, np.asarray(source_time, np.float64))
    return PersonRows(points=pts.reshape(rows, *hp.shape[1:]), source_time=st)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _series(site_pos: np.ndarray, person: np.ndarray) -> dict[str, np.ndarray]:
    """Per-row distances and cosines of ``site_pos`` (T, 4, 3) against ``person`` (T, 4, 3)."""
    s, p = np.asarray(site_pos), np.asarray(person)
    out = {
        f"{k}_error_m": np.linalg.norm(s[:, _SITE[k]] - p[:, _PERSON[k]], axis=1)
        for k in ("wrist", "elbow")
    }
    for name, (a, b) in {"upper_arm": ("shoulder", "elbow"), "forearm": ("elbow", "wrist")}.items():
        rs = _unit(s[:, _SITE[b]] - s[:, _SITE[a]])
        hs = _unit(p[:, _PERSON[b]] - p[:, _PERSON[a]])
        out[f"{name}_cos"] = np.sum(rs * hs, axis=1)
    return out


def _dist(x: np.ndarray) -> dict[str, float]:
    x = np.asarray(x, np.float64)
    return {"mean": float(x.mean()), "p95": float(np.percentile(x, 95)), "max": float(x.max())}


def _cos(x: np.ndarray) -> dict[str, float]:
    return {"mean": float(np.mean(x)), "min": float(np.min(x))}


def person_metrics(
    site_pos: np.ndarray,
    ref_site_pos: np.ndarray,
    person: PersonRows,
    dt: float,
    lag_max_shift_s: float = 1.0,
) -> dict[str, Any]:
    """The module docstring's metrics of one rollout (``site_pos``, ``ref_site_pos`` (T, 4, 3)
    [m] at one row per ``dt`` [s]) against ``person`` on the same rows."""
    robot = _series(site_pos, person.points)
    ref = _series(ref_site_pos, person.points)
    st = person.source_time
    covered = float(st[-1] - st[0])
    return {
        "wrist_error_m": _dist(robot["wrist_error_m"]),
        "elbow_error_m": _dist(robot["elbow_error_m"]),
        "upper_arm_cos": _cos(robot["upper_arm_cos"]),
        "forearm_cos": _cos(robot["forearm_cos"]),
        "reference_wrist_error_m": _dist(ref["wrist_error_m"]),
        "reference_elbow_error_m": _dist(ref["elbow_error_m"]),
        "slowdown": slowdown_stats(st - st[0], dt, covered),
        "lag_s": M.lag(
            np.asarray(site_pos)[:, _SITE["wrist"]],
            person.points[:, _PERSON["wrist"]],
            dt,
            lag_max_shift_s,
        ),
    }


def pooled_person_metrics(
    site_pos: Sequence[np.ndarray],
    ref_site_pos: Sequence[np.ndarray],
    people: Sequence[PersonRows],
    dt: Sequence[float],
    lag_max_shift_s: float = 1.0,
) -> dict[str, Any]:
    """:func:`person_metrics` over several rollouts at once: distances and cosines over all
    rows pooled, the slow-down as total robot time over total person time, the lag the
    row-weighted mean of each rollout's."""
    robot = [_series(s, p.points) for s, p in zip(site_pos, people, strict=True)]
    ref = [_series(s, p.points) for s, p in zip(ref_site_pos, people, strict=True)]

    def cat(parts: list[dict[str, np.ndarray]], key: str) -> np.ndarray:
        return np.concatenate([p[key] for p in parts])

    rows = np.array([len(p.source_time) for p in people], np.float64)
    robot_time = float(sum((n - 1) * d for n, d in zip(rows, dt, strict=True)))
    person_time = float(sum(p.source_time[-1] - p.source_time[0] for p in people))
    lags = [
        M.lag(np.asarray(s)[:, _SITE["wrist"]], p.points[:, _PERSON["wrist"]], d, lag_max_shift_s)
        for s, p, d in zip(site_pos, people, dt, strict=True)
    ]
    return {
        "wrist_error_m": _dist(cat(robot, "wrist_error_m")),
        "elbow_error_m": _dist(cat(robot, "elbow_error_m")),
        "upper_arm_cos": _cos(cat(robot, "upper_arm_cos")),
        "forearm_cos": _cos(cat(robot, "forearm_cos")),
        "reference_wrist_error_m": _dist(cat(ref, "wrist_error_m")),
        "reference_elbow_error_m": _dist(cat(ref, "elbow_error_m")),
        "slowdown": {"overall": robot_time / person_time if person_time > 0 else 1.0},
        "lag_s": float(np.dot(rows / rows.sum(), lags)),
    }


def person_summary(person: dict[str, Any], who: str = "the policy") -> str:
    """The verdict line of the end-to-end imitation (a :func:`person_metrics` dict)."""
    w, e = person["wrist_error_m"], person["elbow_error_m"]
    rw = person["reference_wrist_error_m"]
    return (
        f"Against the person: {who} keeps its wrist {100 * w['mean']:.2f} cm from the person's "
        f"(p95 {100 * w['p95']:.2f} cm, max {100 * w['max']:.1f} cm), its elbow "
        f"{100 * e['mean']:.2f} cm; arm directions cos {person['upper_arm_cos']['mean']:.3f} "
        f"(upper arm) / {person['forearm_cos']['mean']:.3f} (forearm); the reference itself is "
        f"{100 * rw['mean']:.2f} cm off the person; it plays "
        f"{person['slowdown']['overall']:.2f}x slower than the person."
    )
