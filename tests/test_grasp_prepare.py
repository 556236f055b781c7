"""Grasp preparation of a reference (moim.grasp.prepare): the time warp, the top-down
gripper with the flange on its path, the gripper command, and that it makes the replayed
reference grasp."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from moim.errors import ConfigError
from moim.grasp.assets import gripper_assets
from moim.grasp.prepare import PrepareParams, prepare, speed_profile, time_warp
from moim.motion.reference import ReferenceMotion, finite_difference
from moim.paths import REPO_ROOT
from moim.robots import get_robot

BOX_LIFT = REPO_ROOT / "data/samples/mocap/box_lift_reference_improved.npz"


def test_time_warp_stops_at_the_grasp_frame_and_keeps_the_path():
    t, g, n_ramp, n_dwell = 100, 40, 5, 3
    s, dwell = time_warp(t, g, n_ramp, n_dwell)
    assert np.all(np.diff(s) >= 0) and np.all(np.diff(s) <= 1 + 1e-9)  # never faster, never back
    np.testing.assert_allclose(s[dwell : dwell + n_dwell + 1], g)  # stands still at g
    assert np.sum(np.abs(s - g) < 1e-9) == n_dwell + 1
    assert len(s) in (t + n_ramp + n_dwell - 1, t + n_ramp + n_dwell)
    assert s[0] < 1 and s[-1] > t - 2  # the whole clip
    np.testing.assert_allclose(np.diff(s[:30]), 1.0)  # speed 1 away from the grasp
    v = speed_profile(n_ramp, n_dwell)
    assert (
        v.shape == (2 * n_ramp + n_dwell,)
        and v.max() <= 1
        and v[n_ramp : n_ramp + n_dwell].max() == 0
    )


def _flange(q):
    a = gripper_assets()
    model = mujoco.MjModel.from_xml_path(str(a.robot))
    data = mujoco.MjData(model)
    spec = get_robot(a.name)
    adr = [model.jnt_qposadr[model.joint(j).id] for j in spec.joints]
    sid = model.site(spec.sites["ee"]).id
    pos, rot = [], []
    for x in q:
        data.qpos[adr] = x
        mujoco.mj_kinematics(model, data)
        pos.append(data.site_xpos[sid].copy())
        rot.append(data.site_xmat[sid].reshape(3, 3).copy())
    return np.array(pos), np.array(rot)


@pytest.fixture(scope="module")
def box_lift():
    ref = ReferenceMotion.load(BOX_LIFT)
    return ref, prepare(ref, PrepareParams())


def test_prepared_box_lift_points_down_at_the_grasp_and_keeps_the_flange_path(box_lift):
    ref, p = box_lift
    params = PrepareParams()
    q = p.reference.qpos
    n_dwell = round(params.dwell_s / ref.dt)
    assert p.dwell_frames == n_dwell and len(q) > len(ref.qpos)
    # the flange follows the time-warped input path (within IK tolerance)
    s, dwell = time_warp(
        len(ref.qpos), p.source_grasp_frame, round(params.ramp_s / ref.dt), n_dwell
    )
    assert dwell == p.grasp_frame
    warped = CubicSpline(np.arange(len(ref.qpos)), ref.qpos, axis=0)(s)
    pos, rot = _flange(q)
    pos0, _ = _flange(warped)
    assert np.linalg.norm(pos - pos0, axis=1).max() < 2e-3
    # gripper axis straight down from lead_s before the dwell to its end; stands still
    lead = round(params.lead_s / ref.dt)
    window = slice(p.grasp_frame - lead, p.grasp_frame + n_dwell)
    assert np.all(rot[window, :, 2] @ np.array([0.0, 0.0, -1.0]) > 0.99)
    np.testing.assert_allclose(
        np.diff(pos[p.grasp_frame : p.grasp_frame + n_dwell], axis=0), 0, atol=1e-6
    )
    # the closing axis (site y) is horizontal and across the hand's motion into the grasp
    y = rot[p.grasp_frame, :, 1]
    src, _ = _flange(ref.qpos[p.source_grasp_frame - 5 : p.source_grasp_frame + 6])
    move = src[-1] - src[0]
    move[2] = 0
    assert abs(y[2]) < 0.02 and abs(y @ move) / np.linalg.norm(move) < 0.1
    # joint speeds stay under the iiwa's limits
    v = np.abs(finite_difference(q, ref.dt)).max(axis=0)
    assert np.all(v < get_robot("iiwa14").velocity_limits)
    # the gripper command closes at the dwell and stays closed (no hand channel: the last
    # frame is the release)
    closed = p.reference.hand_closed
    assert closed[p.grasp_frame - 1] == 0 and np.all(closed[p.grasp_frame :] == 1)
    p.reference.validate()


def test_reference_orientation_without_dwell_is_the_input(box_lift):
    ref, _ = box_lift
    p = prepare(ref, PrepareParams(orientation="reference", dwell_s=0.0, ramp_s=0.0))
    assert p.grasp_frame == p.source_grasp_frame
    np.testing.assert_allclose(p.reference.qpos[: len(ref.qpos) - 1], ref.qpos[:-1], atol=1e-9)


@pytest.mark.parametrize(
    "kwargs, key",
    [({"orientation": "sideways"}, "prepare.orientation"), ({"dwell_s": -0.1}, "prepare.dwell_s")],
)
def test_bad_preparation_parameters_get_clear_errors(kwargs, key):
    with pytest.raises(ConfigError, match=key):
        PrepareParams(**kwargs)


@pytest.mark.slow
def test_prepared_reference_replayed_grasps_the_box_the_raw_one_does_not():
    """Replay (zero residual) of the bundled box lift with the nominal box on its placement:
    the prepared reference picks it up in every episode, the raw retargeted one (gripper
    closing sideways on the move) in none."""
    from moim.grasp.config import default_config
    from moim.grasp.evaluate import evaluate, make_eval_env

    rates = {}
    for enabled in (True, False):
        cfg = default_config([f"prepare.enabled={str(enabled).lower()}", "object.randomize=false"])
        env = make_eval_env(cfg, [BOX_LIFT])
        summary, _, _ = evaluate(env, None, num_episodes=2)
        rates[enabled] = summary
    assert rates[True]["success_rate"] == 1.0 and rates[True]["carry_ee_error_m"] < 0.03
    assert rates[False]["success_rate"] == 0.0
