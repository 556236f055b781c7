"""Metrics and the report on rollouts built from the study's real reference by FK."""

from __future__ import annotations

import numpy as np
import pytest

from moim.eval import metrics as M
from moim.eval.kinematic import kinematic_rollout
from moim.eval.report import Thresholds, build_report, overall_metrics, rollout_metrics
from moim.paths import SAMPLES_DIR
from moim.robots import get_robot
from moim.robots.kinematics import Kinematics
from moim.sources.study_reference import load_study_reference

SAMPLE = SAMPLES_DIR / "seed" / "sample_video_reference_qpos6.npz"
ROWS = 600  # 50 s of the study's sample at 12 Hz


@pytest.fixture(scope="module")
def ref():
    return load_study_reference(SAMPLE)


@pytest.fixture(scope="module")
def kin():
    return Kinematics(get_robot("iiwa14"))


def _delayed(q: np.ndarray, k: int) -> np.ndarray:
    """q delayed by k rows: row t shows q[t - k] (the first row repeated before the start)."""
    return np.concatenate([np.repeat(q[:1], k, axis=0), q[:-k]]) if k > 0 else q.copy()


# ---- pure metrics ------------------------------------------------------------------------


def test_identical_trajectories_give_zero(ref, kin):
    r = kinematic_rollout(ref, ref.qpos[:ROWS], kinematics=kin)
    m = rollout_metrics(r)
    for key in (
        "delta_similarity_rad",
        "delta_end_eff_m",
        "delta_mpjpe_m",
        "max_ee_error_m",
        "joint_mae_mean_rad",
        "lag_s",
        "torque_saturation_share",
    ):
        assert m[key] == pytest.approx(0.0, abs=1e-12), key
    assert m["success_rate"] == 1.0
    assert m["jitter_ratio"] == pytest.approx(1.0)


def test_known_offsets_give_known_values():
    t = 50
    rng = np.random.default_rng(0)
    ee_ref = rng.normal(size=(t, 3))
    ee = ee_ref + np.array([0.0, 0.03, 0.04])  # |offset| = 0.05 m
    assert M.delta_end_eff(ee, ee_ref) == pytest.approx(0.05)
    assert M.max_ee_error(ee, ee_ref) == pytest.approx(0.05)
    links_ref = rng.normal(size=(t, 7, 3))
    links = links_ref.copy()
    links[:, 0, 2] += 0.07  # one link of seven off by 7 cm
    assert M.delta_mpjpe(links, links_ref) == pytest.approx(0.01)
    q_ref = rng.normal(size=(t, 6))
    q = q_ref - np.array([0.1, 0.2, 0.0, 0.0, 0.0, -0.05])
    assert M.mean_abs_joint_error(q, q_ref) == pytest.approx([0.1, 0.2, 0, 0, 0, 0.05])


def test_similarity_sums_every_joint_with_sign():
    q_ref = np.zeros((10, 6))
    q = np.zeros((10, 6))
    q[:, 0] = -0.1  # robot below the reference on joint 1: +0.1
    q[:, 5] = 0.3  # above on the last joint: -0.3
    assert M.delta_similarity(q, q_ref) == pytest.approx(0.1 - 0.3)
    # the study's code would have counted only the last joint (-0.3): ours does not
    assert M.delta_similarity(q, q_ref) != pytest.approx(-0.3)
    q[:, 1] = 0.1  # signed errors cancel
    assert M.delta_similarity(q[:, :2], q_ref[:, :2]) == pytest.approx(0.0)


@pytest.mark.parametrize("k", [3, 7, -4])
def test_lag_of_a_shifted_copy_is_found(ref, kin, k):
    ee_ref = kin.sites(ref.qpos[:ROWS])[:, 3]
    ee = _delayed(ee_ref, k) if k > 0 else np.concatenate([ee_ref[-k:], ee_ref[-1:].repeat(-k, 0)])
    lag = M.lag(ee, ee_ref, ref.dt)
    assert lag == pytest.approx(k * ref.dt, abs=0.25 * ref.dt)
    assert M.lag(ee_ref, ee_ref, ref.dt) == 0.0


def test_lag_search_is_bounded():
    t = np.arange(400) * 0.02
    x = np.sin(2 * np.pi * 0.2 * t)[:, None]
    late = np.sin(2 * np.pi * 0.2 * (t - 2.0))[:, None]  # 2 s late: outside +-1 s
    assert abs(M.lag(late, x, 0.02, max_shift_s=1.0)) <= 1.0 + 1e-9
    assert M.lag(late, x, 0.02, max_shift_s=2.5) == pytest.approx(2.0, abs=0.01)


def test_jerk_of_a_cubic_is_its_constant_third_derivative():
    dt = 0.01
    t = np.arange(100)[:, None] * dt
    q = 2.0 * t**3  # d3q/dt3 = 12 rad/s^3
    assert M.jerk_rms(q, dt) == pytest.approx(12.0, rel=1e-6)
    noisy = q + 1e-3 * np.random.default_rng(1).normal(size=q.shape)
    assert M.jerk_rms(noisy, dt) > 10 * M.jerk_rms(q, dt)


def test_success_and_saturation_thresholds():
    ee_err = np.array([0.01, 0.019, 0.021, 0.0])
    q_err = np.zeros((4, 7))
    q_err[3, :] = 0.1 / 7 + 1e-6  # summed |error| just over 0.1 rad
    assert M.success_mask(ee_err, q_err).tolist() == [True, True, False, False]
    assert M.success_rate(ee_err, q_err) == 0.5
    limit = np.array([100.0, 10.0])
    torque = np.array([[0.0, 9.89], [-99.0, 0.0], [0.0, -9.95], [50.0, np.inf * 0]])
    torque[3, 1] = 0.0
    assert M.saturation_mask(torque, limit).tolist() == [False, True, True, False]
    assert M.saturation_share(torque, np.array([0.0, np.inf])) == 0.0  # no valid limits


# ---- report ------------------------------------------------------------------------------


def test_report_on_a_lagging_robot(ref, kin):
    q_ref = ref.qpos[:ROWS]
    good = kinematic_rollout(ref, _delayed(q_ref, 2), kinematics=kin)
    bad = kinematic_rollout(ref, _delayed(q_ref, 10), kinematics=kin)
    m_good, m_bad = rollout_metrics(good), rollout_metrics(bad)
    assert m_good["lag_s"] == pytest.approx(2 * ref.dt, abs=0.25 * ref.dt)
    assert m_bad["lag_s"] == pytest.approx(10 * ref.dt, abs=0.25 * ref.dt)
    assert 0 < m_good["delta_end_eff_m"] < m_bad["delta_end_eff_m"]
    assert m_good["success_rate"] > m_bad["success_rate"]
    rep = build_report({"policy": {"s": good}, "pd_replay": {"s": bad}}, "policy")
    verdict = rep["comparisons"]["pd_replay"]["overall"]
    assert verdict["beats"] and "beats pd_replay" in verdict["verdict"]
    rep = build_report({"policy": {"s": bad}, "pd_replay": {"s": good}}, "policy")
    verdict = rep["comparisons"]["pd_replay"]["overall"]
    assert not verdict["beats"] and "learned nothing useful" in verdict["verdict"]
    assert rep["thresholds"] == {
        "success_ee_m": 0.02,
        "success_joint_sum_rad": 0.1,
        "saturation_frac": 0.99,
        "lag_max_shift_s": 1.0,
        "chatter_jitter_ratio": 5.0,
    }


def test_report_warns_of_a_policy_whose_joints_chatter(ref, kin):
    """0.2 mrad of joint shake at the control rate: invisible in the errors, loud in the jerk."""
    q_ref = ref.qpos[:ROWS]
    shake = 2e-4 * (-1.0) ** np.arange(ROWS)[:, None] * np.ones(q_ref.shape[1])
    smooth = kinematic_rollout(ref, _delayed(q_ref, 2), kinematics=kin)
    shaky = kinematic_rollout(ref, _delayed(q_ref, 2) + shake, kinematics=kin)
    m_smooth, m_shaky = rollout_metrics(smooth), rollout_metrics(shaky)
    assert m_shaky["delta_end_eff_m"] == pytest.approx(m_smooth["delta_end_eff_m"], abs=5e-4)
    assert not m_smooth["chatters"] and m_shaky["chatters"]
    quiet = build_report({"policy": {"s": smooth}, "pd_replay": {"s": shaky}}, "policy")
    assert not any("chatter" in line for line in quiet["summary"])  # only the policy's counts
    loud = build_report({"policy": {"s": shaky}, "pd_replay": {"s": smooth}}, "policy")
    assert loud["controllers"]["policy"]["overall"]["chatters"]
    assert "joints chatter" in loud["summary"][-1] and "on 1 of 1 references" in loud["summary"][-1]
    lenient = Thresholds(chatter_jitter_ratio=1.5 * m_shaky["jitter_ratio"])
    assert not rollout_metrics(shaky, lenient)["chatters"]


def test_static_links_are_found_and_left_out(ref, kin):
    """The iiwa's link1 and link2 origins sit on fixed axes: 0 error whatever the robot does."""
    q = ref.qpos[:ROWS]
    r = kinematic_rollout(ref, _delayed(q, 5), kinematics=kin)
    names = get_robot("iiwa14").link_bodies
    m = rollout_metrics(r, link_names=names)
    assert m["static_links"] == ["link1", "link2"]
    assert m["delta_mpjpe_moving_m"] == pytest.approx(m["delta_mpjpe_m"] * 7 / 5)


def test_overall_weights_references_by_frames(ref, kin):
    q = ref.qpos[:ROWS]
    a = kinematic_rollout(ref, _delayed(q[:100], 3), kinematics=kin)
    b = kinematic_rollout(ref, _delayed(q[100:400], 6), start_frame=100, kinematics=kin)
    ma, mb = rollout_metrics(a), rollout_metrics(b)
    o = overall_metrics({"a": ma, "b": mb})
    assert o["frames"] == 400
    pooled = np.concatenate(
        [M.ee_error_series(r.site_pos[:, 3], r.ref_site_pos[:, 3]) for r in (a, b)]
    )
    assert o["delta_end_eff_m"] == pytest.approx(pooled.mean())
    assert o["max_ee_error_m"] == max(ma["max_ee_error_m"], mb["max_ee_error_m"])


def test_torque_saturation_in_report(ref, kin):
    q = ref.qpos[:100]
    limits = get_robot("iiwa14").torque_limits
    torque = np.zeros_like(q)
    torque[:25, 1] = limits[1]  # joint 2 at its limit for a quarter of the frames
    r = kinematic_rollout(ref, q, torque=torque, kinematics=kin)
    assert rollout_metrics(r)["torque_saturation_share"] == pytest.approx(0.25)
    th = Thresholds(saturation_frac=1.01)
    assert rollout_metrics(r, th)["torque_saturation_share"] == 0.0
