"""The evaluation report: metrics per reference and overall, per controller, as JSON.

``build_report({controller: {reference: Rollout}})`` returns the dict written to
``metrics.json``. Controllers are the policy under test and its baselines (``pd_replay``:
the reference angles sent straight to the position servos; ``study_run``: a policy trained
with the study-faithful configuration). The report says plainly whether the policy beats
PD replay: a policy that does not has learned nothing useful.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from moim.eval import imitation
from moim.eval import metrics as M
from moim.eval.imitation import PersonRows
from moim.motion.rollout import Rollout

FORMAT = "moim.eval_report"
VERSION = 1
EE = 3  # index of the end-effector in Rollout.site_pos (shoulder, elbow, wrist, ee)
PD_REPLAY = "pd_replay"


@dataclass(frozen=True)
class Thresholds:
    """Thresholds behind the share metrics (stated in every report)."""

    success_ee_m: float = 0.02  # a frame succeeds when |x_ee_ref - x_ee| < this [m]
    success_joint_sum_rad: float = 0.1  # ... and sum_j |q_ref - q| < this [rad] (the study's)
    saturation_frac: float = 0.99  # a frame saturates when any |torque| >= this * limit
    lag_max_shift_s: float = 1.0  # lag is searched within +- this [s]
    chatter_jitter_ratio: float = 5.0  # the joints chatter when jitter_ratio > this


DEFINITIONS: dict[str, str] = {
    "delta_similarity_rad": "the study's similarity: time mean of sum over joints of signed "
    "(q_ref - q) [rad] (the report's definition; the study's code summed only the last joint)",
    "delta_end_eff_m": "the study's end-effector error: time mean of |x_ee_ref - x_ee| [m], "
    "base frame",
    "delta_mpjpe_m": "the study's MPJPE: time mean of the mean over links of "
    "|x_link_ref - x_link| [m], link frame origins at the same row (the study's code used "
    "centres of mass one reference frame late)",
    "delta_mpjpe_moving_m": "delta_mpjpe_m over the links whose position moves during the "
    "rollout (link frame origins on fixed axes, e.g. the iiwa's link1 and link2, always score "
    "0 and are left out; listed in static_links)",
    "joint_mae_rad": "per joint, time mean of |q_ref - q| [rad]",
    "joint_mae_mean_rad": "mean over joints of joint_mae_rad [rad]",
    "max_ee_error_m": "max over time of |x_ee_ref - x_ee| [m]",
    "lag_s": "time shift [s] minimising the mean squared distance between the robot's and the "
    "reference's end-effector paths, searched within +-lag_max_shift_s, refined below one "
    "frame; positive = robot late",
    "jerk_rms_rad_s3": "jitter: RMS over rows and joints of the robot's joint jerk "
    "(third finite difference / dt^3) [rad/s^3]",
    "ref_jerk_rms_rad_s3": "the same for the reference's own joint angles [rad/s^3]",
    "jitter_ratio": "jerk_rms_rad_s3 / ref_jerk_rms_rad_s3 (1 = no jitter added; null if the "
    "reference has no jerk)",
    "chatters": "jitter_ratio > chatter_jitter_ratio: the joints shake at the control rate, "
    "which the position errors barely show",
    "success_rate": "share of frames with |x_ee_ref - x_ee| < success_ee_m and "
    "sum_j |q_ref - q| < success_joint_sum_rad",
    "torque_saturation_share": "share of frames where any |torque| >= saturation_frac * limit",
    "reward_terms_mean": "time mean of each logged reward term (unitless, as the env logs it)",
    **imitation.DEFINITIONS,
}

_MEANS = (
    "delta_similarity_rad",
    "delta_end_eff_m",
    "delta_mpjpe_m",
    "joint_mae_mean_rad",
    "lag_s",
    "jerk_rms_rad_s3",
    "ref_jerk_rms_rad_s3",
    "success_rate",
    "torque_saturation_share",
)


def rollout_metrics(
    r: Rollout,
    thresholds: Thresholds = Thresholds(),
    joint_names: Sequence[str] | None = None,
    link_names: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Every metric of one rollout (see :data:`DEFINITIONS`), plain floats."""
    names = list(joint_names) if joint_names is not None else r.meta.get("joint_names")
    if not names or len(names) != r.qpos.shape[1]:
        names = [f"joint{j + 1}" for j in range(r.qpos.shape[1])]
    links = list(link_names) if link_names else []
    if len(links) != r.link_pos.shape[1]:
        links = [f"link{i + 1}" for i in range(r.link_pos.shape[1])]
    ee, ee_ref = r.site_pos[:, EE], r.ref_site_pos[:, EE]
    q_err = M.joint_errors(r.qpos, r.ref_qpos)
    ee_err = M.ee_error_series(ee, ee_ref)
    mae = M.mean_abs_joint_error(r.qpos, r.ref_qpos)
    jerk = M.jerk_rms(r.qpos, r.dt)
    ref_jerk = M.jerk_rms(r.ref_qpos, r.dt)
    return {
        "frames": r.num_steps,
        "dt_s": float(r.dt),
        "duration_s": float(r.num_steps * r.dt),
        "delta_similarity_rad": M.delta_similarity(r.qpos, r.ref_qpos),
        "delta_end_eff_m": float(ee_err.mean()),
        "delta_mpjpe_m": M.delta_mpjpe(r.link_pos, r.ref_link_pos),
        "delta_mpjpe_moving_m": M.delta_mpjpe_moving(r.link_pos, r.ref_link_pos),
        "static_links": [
            links[int(i)] for i in np.flatnonzero(~M.moving_links(r.link_pos, r.ref_link_pos))
        ],
        "joint_mae_rad": {n: float(v) for n, v in zip(names, mae, strict=True)},
        "joint_mae_mean_rad": float(mae.mean()),
        "max_ee_error_m": float(ee_err.max()),
        "lag_s": M.lag(ee, ee_ref, r.dt, thresholds.lag_max_shift_s),
        "jerk_rms_rad_s3": jerk,
        "ref_jerk_rms_rad_s3": ref_jerk,
        "jitter_ratio": jerk / ref_jerk if ref_jerk > 0 else None,
        "chatters": chatters(jerk, ref_jerk, thresholds),
        "success_rate": M.success_rate(
            ee_err, q_err, thresholds.success_ee_m, thresholds.success_joint_sum_rad
        ),
        "torque_saturation_share": M.saturation_share(
            r.torque, r.torque_limit, thresholds.saturation_frac
        ),
        "reward_terms_mean": {k: float(np.mean(v)) for k, v in sorted(r.reward_terms.items())},
    }


def chatters(jerk: float, ref_jerk: float, thresholds: Thresholds = Thresholds()) -> bool:
    """Do the joints chatter: is the jerk above ``chatter_jitter_ratio`` x the reference's?

    False for a reference without jerk (a held pose), where the ratio is undefined.
    """
    return bool(ref_jerk > 0 and jerk > thresholds.chatter_jitter_ratio * ref_jerk)


def overall_metrics(
    per_reference: Mapping[str, Mapping[str, Any]], thresholds: Thresholds = Thresholds()
) -> dict[str, Any]:
    """Combine per-reference metrics, weighting each reference by its number of frames.

    Time means become frame-weighted means (equal to the metric over all frames pooled);
    ``max_ee_error_m`` is the max; lag and jerk are frame-weighted means of the per-reference
    values; ``jitter_ratio`` is recomputed from the pooled jerks.
    """
    items = list(per_reference.values())
    w = np.array([m["frames"] for m in items], float)
    w = w / w.sum()
    out: dict[str, Any] = {
        "references": len(items),
        "frames": int(sum(m["frames"] for m in items)),
        "duration_s": float(sum(m["duration_s"] for m in items)),
        "dt_s": items[0]["dt_s"] if len({m["dt_s"] for m in items}) == 1 else None,
    }
    for k in _MEANS:
        out[k] = float(np.dot(w, [m[k] for m in items]))
    joints = list(items[0]["joint_mae_rad"])
    out["joint_mae_rad"] = {
        j: float(np.dot(w, [m["joint_mae_rad"][j] for m in items])) for j in joints
    }
    out["max_ee_error_m"] = float(max(m["max_ee_error_m"] for m in items))
    out["static_links"] = sorted({n for m in items for n in m["static_links"]})
    ref_jerk = out["ref_jerk_rms_rad_s3"]
    out["jitter_ratio"] = out["jerk_rms_rad_s3"] / ref_jerk if ref_jerk > 0 else None
    out["chatters"] = chatters(out["jerk_rms_rad_s3"], ref_jerk, thresholds)
    return out


def controller_report(
    rollouts: Mapping[str, Rollout],
    thresholds: Thresholds = Thresholds(),
    joint_names: Sequence[str] | None = None,
    link_names: Sequence[str] | None = None,
    people: Mapping[str, PersonRows] | None = None,
) -> dict[str, Any]:
    """``{"per_reference": {name: metrics}, "overall": metrics}`` for one controller.

    ``people``: the person on each rollout's rows (:func:`moim.eval.imitation.person_rows`),
    for the references that store one; their metrics get a ``person`` block
    (:mod:`moim.eval.imitation`), and the overall one pools those references.
    """
    people = people or {}
    per = {
        name: rollout_metrics(r, thresholds, joint_names, link_names)
        for name, r in rollouts.items()
    }
    overall = overall_metrics(per, thresholds)
    shared = [n for n in rollouts if n in people]
    for n in shared:
        r = rollouts[n]
        per[n]["person"] = imitation.person_metrics(
            r.site_pos, r.ref_site_pos, people[n], r.dt, thresholds.lag_max_shift_s
        )
    if shared:
        overall["person"] = imitation.pooled_person_metrics(
            [rollouts[n].site_pos for n in shared],
            [rollouts[n].ref_site_pos for n in shared],
            [people[n] for n in shared],
            [rollouts[n].dt for n in shared],
            thresholds.lag_max_shift_s,
        )
        overall["person"]["references"] = len(shared)
    return {"per_reference": per, "overall": overall}


def compare(policy: Mapping[str, Any], baseline: Mapping[str, Any], name: str) -> dict[str, Any]:
    """Does ``policy`` (an overall or per-reference metrics dict) beat ``baseline``?

    It beats it when both its mean end-effector error and its MPJPE are lower.
    """
    ee_p, ee_b = policy["delta_end_eff_m"], baseline["delta_end_eff_m"]
    mp_p, mp_b = policy["delta_mpjpe_m"], baseline["delta_mpjpe_m"]
    beats = bool(ee_p < ee_b and mp_p < mp_b)
    ratio = ee_b / ee_p if ee_p > 0 else float("inf")
    nums = (
        f"end-effector {100 * ee_p:.2f} cm vs {100 * ee_b:.2f} cm, "
        f"MPJPE {100 * mp_p:.2f} cm vs {100 * mp_b:.2f} cm"
    )
    if beats:
        verdict = f"The policy beats {name} ({nums}; {ratio:.2f}x lower end-effector error)."
    else:
        verdict = f"The policy does NOT beat {name} ({nums})."
        if name == PD_REPLAY:
            verdict += " A policy that does not beat PD replay has learned nothing useful."
    return {"beats": beats, "ee_error_ratio": ratio, "verdict": verdict}


def chatter_warning(report: Mapping[str, Any], thresholds: Thresholds = Thresholds()) -> str:
    """The summary line for a controller whose joints chatter (its :func:`controller_report`)."""
    o = report["overall"]
    shaky = [n for n, m in report["per_reference"].items() if m["chatters"]]
    return (
        f"WARNING: the policy's joints chatter: joint jerk RMS {o['jerk_rms_rad_s3']:.0f} rad/s^3, "
        f"{o['jitter_ratio']:.1f}x the reference's "
        f"{o['ref_jerk_rms_rad_s3']:.1f} (more than {thresholds.chatter_jitter_ratio:g}x; on "
        f"{len(shaky)} of {len(report['per_reference'])} references), which a real arm should "
        "not be sent. Train with a stronger action low-pass (--set env.action.smoothing_on="
        "residual --set env.action.smoothing=0.2) or another seed; with that low-pass, "
        "--set env.reward.scales.joint_acc=0.3 removed it at all five seeds tried, at 1.2x the "
        'error on average: BENCHMARKS.md, "Fourteen training motions".'
    )


def build_report(
    controllers: Mapping[str, Mapping[str, Rollout]],
    policy: str = "policy",
    thresholds: Thresholds = Thresholds(),
    joint_names: Sequence[str] | None = None,
    meta: Mapping[str, Any] | None = None,
    link_names: Sequence[str] | None = None,
    people: Mapping[str, Mapping[str, PersonRows]] | None = None,
) -> dict[str, Any]:
    """The whole report for ``{controller: {reference name: Rollout}}``.

    ``policy`` names the controller under test; every other controller is a baseline it is
    compared with, overall and per reference (on the references both were run on).
    ``people`` (``{controller: {reference name: PersonRows}}``) adds the robot against the
    person (:mod:`moim.eval.imitation`) where a reference stores the person.
    """
    people = people or {}
    reports = {
        c: controller_report(rs, thresholds, joint_names, link_names, people.get(c))
        for c, rs in controllers.items()
    }
    comparisons: dict[str, Any] = {}
    if policy in reports:
        mine = reports[policy]
        order = sorted(reports, key=lambda c: (c != PD_REPLAY, c))  # PD replay first
        for base in order:
            rep = reports[base]
            if base == policy:
                continue
            shared = [n for n in mine["per_reference"] if n in rep["per_reference"]]
            comparisons[base] = {
                "overall": compare(mine["overall"], rep["overall"], base),
                "per_reference": {
                    n: compare(mine["per_reference"][n], rep["per_reference"][n], base)
                    for n in shared
                },
            }
    summary = [c["overall"]["verdict"] for c in comparisons.values()]
    if policy in reports and "person" in reports[policy]["overall"]:
        summary.append(imitation.person_summary(reports[policy]["overall"]["person"]))
    if policy in reports and reports[policy]["overall"]["chatters"]:
        summary.append(chatter_warning(reports[policy], thresholds))
    return {
        "format": FORMAT,
        "version": VERSION,
        "policy": policy,
        "summary": summary,
        "thresholds": asdict(thresholds),
        "definitions": DEFINITIONS,
        "controllers": reports,
        "comparisons": comparisons,
        "meta": dict(meta or {}),
    }
