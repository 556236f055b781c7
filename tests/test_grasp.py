"""Grasping: the gripper robot, the scripted pick, grasp detection, object parameters, the
MJX grasp scene and the grasp env."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from moim.errors import ConfigError
from moim.grasp.assets import gripper_assets
from moim.grasp.detection import GraspIds, grasp_state_c
from moim.grasp.scene import ObjectParams, ObjectRanges, build_scene, grasp_frames, sample_object
from moim.grasp.scripted import scripted_pick
from moim.motion.reference import ReferenceMotion
from moim.robots import get_robot

REST_Z = 0.225  # centre of the default 5 cm tall box on the 0.2 m table


@pytest.fixture(scope="module")
def pick():
    """A scripted pick of the default box in the MJX scene's geometry, run in MuJoCo C."""
    model = build_scene(ObjectParams(), table_height=0.2, mjx=True, timestep=0.004)
    return model, scripted_pick(model)


def test_gripper_robot_keeps_the_iiwa_arm():
    arm, grip = get_robot("iiwa14"), get_robot("iiwa14_gripper")
    assert grip.joints == arm.joints and grip.actuators == arm.actuators
    np.testing.assert_allclose(grip.joint_limits, arm.joint_limits)
    a = gripper_assets()
    m = mujoco.MjModel.from_xml_path(str(a.robot))
    assert m.nu == 8 and m.actuator(a.actuator).id == 7
    lo, hi = m.actuator_forcerange[m.actuator(a.actuator).id]
    assert hi == a.force_limit > 0 and lo == -a.force_limit


def test_scripted_pick_lifts_the_box(pick):
    _, log = pick
    z0 = log.object_pos[log.of("close")][2]
    lifted = log.object_pos[log.of("hold")]
    assert lifted[2] - z0 > 0.05
    # still between the fingers: near the grasp site, fingers closed on it (not shut)
    site = log.grasp_site[log.of("hold")]
    assert np.linalg.norm((lifted - site)[:2]) < 0.01
    assert abs(lifted[2] - site[2]) < 0.03
    assert 0.01 < log.finger_opening[log.of("hold")] < 0.03
    assert log.state[log.of("hold")]["grasped"]


def test_detection_needs_both_fingers_and_off_the_table(pick):
    model, log = pick
    # closed on the box but still on the table: both touch, not grasped
    s = log.state[log.of("close")]
    assert s["left"] and s["right"] and s["on_table"] and not s["grasped"]
    # open and above the box: nothing touches
    assert not log.state[log.of("pre_grasp")]["left"]
    # lifted with one finger pulled away: not grasped
    data = log.data
    ids = GraspIds.from_model(model)
    assert grasp_state_c(model, data, ids, REST_Z)["grasped"]
    a = gripper_assets()
    right = model.jnt_qposadr[model.joint(a.finger_joints[1]).id]
    data.qpos[right] = a.ctrl_open
    mujoco.mj_forward(model, data)
    s = grasp_state_c(model, data, ids, REST_Z)
    assert s["left"] and not s["right"] and s["lifted"] and not s["grasped"]


def test_mjx_detection_matches_c(pick):
    from mujoco import mjx

    from moim.grasp.detection import grasp_state_mjx

    model, log = pick
    ids = GraspIds.from_model(model)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    mujoco.mj_forward(model, data)  # box resting on the table, gripper open above
    for d in (data, log.data):
        c = grasp_state_c(model, d, ids, REST_Z)
        j = grasp_state_mjx(mjx.put_data(model, d), ids, REST_Z)
        assert {k: bool(v) for k, v in j.items()} == c


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"size": (-0.01, 0.04, 0.05)}, "object.size"),
        ({"size": (0.0, 0.04, 0.05)}, "object.size"),
        ({"mass": 0.0}, "object.mass"),
        ({"mass": -1.0}, "object.mass"),
        ({"friction": 0.0}, "object.friction"),
        ({"mass": float("nan")}, "object.mass"),
        ({"size": (0.04, float("nan"), 0.05)}, "object.size"),
        ({"shape": "cylinder", "size": (0.04, 0.04, 0.05)}, "object.size"),
        ({"shape": "sphere"}, "object.shape"),
    ],
)
def test_bad_object_parameters_get_clear_errors(kwargs, field):
    with pytest.raises(ConfigError, match=field):
        ObjectParams(**kwargs)


def test_bad_object_config_is_rejected():
    from moim.grasp.config import default_config

    with pytest.raises(ConfigError, match="object.mass"):
        default_config(["object.mass=0"])
    with pytest.raises(ConfigError, match="object.size"):
        default_config(["object.size=[-0.04, 0.04, 0.05]"])


def test_sampled_objects_stay_in_range_and_rest_on_the_table():
    rng = np.random.default_rng(0)
    ranges = ObjectRanges(shapes=("box", "cylinder"))
    for _ in range(20):
        p = sample_object(rng, np.array([0.6, 0.0, 0.3]), table_height=0.25, ranges=ranges)
        assert ranges.mass[0] <= p.mass <= ranges.mass[1]
        assert abs(p.position[0] - 0.6) <= 0.02 and abs(p.position[1]) <= 0.02
        assert p.position[2] == pytest.approx(0.25 + p.half_extents[2])


def _ref(hand=None, t=40):
    q = np.zeros((t, 7))
    return ReferenceMotion(
        robot="iiwa14",
        joint_names=get_robot().joints,
        dt=0.02,
        qpos=q,
        site_names=("shoulder", "elbow", "wrist", "ee"),
        site_pos=np.zeros((t, 4, 3)),
        human_points=np.zeros((t, 4, 3)),
        mode="imported",
        source="synthetic",
        hand_closed=hand,
    )


def test_placement_rules():
    t = 40
    path = np.zeros((t, 3))
    path[:, 0] = np.linspace(0.1, 0.7, t)  # reaching forward
    path[:, 2] = 0.5 - 0.3 * np.sin(np.linspace(0, np.pi, t))  # down and up, lowest at t/2
    path[5, 2] = 0.0  # a low frame behind min_reach_x must not count
    p = grasp_frames(_ref(), site_path=path)
    assert p.rule == "lowest_reach" and p.grasp_frame in (19, 20) and p.release_frame == t - 1
    np.testing.assert_allclose(p.grasp_pos, path[p.grasp_frame])
    hand = np.full(t, np.nan)
    hand[10:30] = 1.0
    hand[30:] = 0.0
    p = grasp_frames(_ref(hand), site_path=path)
    assert (p.rule, p.grasp_frame, p.release_frame) == ("hand_closed", 10, 30)
    assert p.closed[10:30].all() and not p.closed[:10].any() and not p.closed[30:].any()


@pytest.mark.slow
def test_mjx_grasp_scene_steps_finite_under_jit():
    import jax
    from mujoco import mjx

    model = build_scene(ObjectParams(), table_height=0.2, mjx=True, timestep=0.004)
    mx = mjx.put_model(model)
    d = mjx.make_data(mx).replace(
        qpos=jax.numpy.asarray(model.key("home").qpos),
        ctrl=jax.numpy.asarray(model.key("home").ctrl),
    )
    step = jax.jit(lambda d: jax.lax.fori_loop(0, 10, lambda _, x: mjx.step(mx, x), d))
    d = step(d)
    assert np.isfinite(np.asarray(d.qpos)).all()
    assert int((np.asarray(d._impl.contact.dist) <= 0).sum()) >= 1  # box on the table
    obj = model.body("object").id
    assert abs(float(d.xpos[obj, 2]) - REST_Z) < 2e-3  # rests, does not sink or jump


@pytest.mark.slow
def test_grasp_env_jit_reset_step_finite():
    import jax

    from moim.grasp.config import default_config
    from moim.grasp.env import GraspEnv
    from moim.grasp.scripted import top_down_ik

    q_up, _ = top_down_ik([0.6, 0.0, 0.4])
    q_down, _ = top_down_ik([0.6, 0.0, 0.25], seed=q_up)
    t = 40
    s = np.minimum(np.linspace(0, 2, t), np.linspace(2, 0, t))[:, None]
    ref = _ref(t=t)
    ref = ReferenceMotion(**{**ref.__dict__, "qpos": q_up + s * (q_down - q_up), "qvel": None})
    env = GraspEnv(default_config(["episode_length=10"]), [ref])
    # the env plays the prepared reference: grasp frame = the start of its dwell
    from moim.grasp.prepare import PrepareParams, prepare

    prep = prepare(ref, PrepareParams())
    assert prep.source_grasp_frame in (19, 20)  # the lowest reach
    assert env.action_size == 7 and int(env.grasp_frame[0]) == prep.grasp_frame
    assert GraspEnv(default_config(["action.gripper=policy"]), [ref]).action_size == 8
    g = int(env.grasp_frame[0])
    reset = jax.jit(env.reset)  # one program for every key below
    starts = [int(reset(jax.random.PRNGKey(i)).info["frame"]) - 1 for i in range(8)]
    assert all(max(g - 100, 0) <= f <= g - 10 for f in starts)
    state = reset(jax.random.PRNGKey(0))
    assert state.obs.shape == (env.observation_size,)
    step = jax.jit(env.step)
    for _ in range(3):
        state = step(state, np.zeros(env.action_size, np.float32))
    assert state.obs.shape == (env.observation_size,)
    assert np.isfinite(np.asarray(state.obs)).all() and np.isfinite(float(state.reward))
    assert set(env.reward_names) <= {k.removeprefix("reward/") for k in state.metrics}
    assert float(state.metrics["diverged"]) == 0.0
    # diverged physics: the step ends the episode with finite reward, observation and metrics
    bad = state.replace(
        pipeline_state=state.pipeline_state.replace(
            qvel=state.pipeline_state.qvel.at[0].set(np.nan)
        )
    )
    out = step(bad, np.zeros(env.action_size, np.float32))
    assert float(out.done) == 1.0 and float(out.metrics["diverged"]) == 1.0
    assert float(out.reward) == 0.0 and np.isfinite(np.asarray(out.obs)).all()
    assert all(np.isfinite(float(v)) for v in out.metrics.values())
    # the object's y edge (its held width) faces the fingers at the grasp frame
    from moim.grasp.scene import grasp_yaw

    yaw = grasp_yaw(np.asarray(env.bank.qpos[env.bank.row(0, g)]))
    q0 = np.asarray(reset(jax.random.PRNGKey(3)).pipeline_state.qpos)
    quat = q0[env._obj_qadr + 3 : env._obj_qadr + 7]
    assert abs(2 * np.arctan2(quat[3], quat[0]) - yaw) <= 0.2 + 1e-5  # +- yaw_noise_rad


def test_grasp_episode_metrics_by_hand():
    """success = held at some step, never dropped, still held at the last alive step of the
    carry window (hand closed after the first grasp); errors are means over held steps."""
    from moim.grasp.evaluate import episode_metrics, summarise

    T = 6
    z = np.zeros((3, T))
    r = {
        "alive": np.array([[1, 1, 1, 1, 1, 1], [1, 1, 1, 1, 0, 0], [1, 1, 1, 1, 1, 1]], float),
        "grasped": np.array([[0, 1, 1, 1, 1, 1], [0, 1, 1, 0, 0, 0], [0, 0, 0, 0, 0, 0]], float),
        "dropped": np.array([[0, 0, 0, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 0, 0]], float),
        "closed_ref": np.ones((3, T)),
        "ee_error_m": np.full((3, T), 0.01) + np.array([[0, 0.02, 0, 0, 0, 0]] * 3),
        "place_error_m": z + 0.05,
        "object_lift_m": z + 0.1,
        "frame": np.tile(np.arange(T), (3, 1)),
        "clip": np.zeros(3, int),
    }
    m = episode_metrics(r, release_frames=np.array([100]))
    assert m["success"].tolist() == [True, False, False]
    assert m["grasped"].tolist() == [True, True, False]
    assert m["dropped"].tolist() == [False, True, False]
    np.testing.assert_allclose(m["carry_ee_error_m"][0], (0.03 + 4 * 0.01) / 5)
    assert np.isnan(m["carry_ee_error_m"][2]) and np.isnan(m["place_error_m"]).all()
    s = summarise(m)
    assert s["success_rate"] == pytest.approx(1 / 3) and s["drop_rate"] == pytest.approx(1 / 3)


@pytest.mark.slow
def test_eval_command_on_a_grasp_policy_writes_grasp_metrics(tmp_path):
    """``moim.eval`` on a (real, untrained) grasp policy folder: the grasp report, with the
    policy and replay on held-out placements of the bundled box lift, goals and per-episode
    values; nothing of the imitation report."""
    import json

    from moim.eval import cli
    from moim.grasp.env import make_env
    from moim.train.cli import GRASP_REFERENCE
    from moim.train.config import default_config
    from moim.train.policy_io import save_untrained_policy

    cfg = default_config(
        "grasp", "cpu", ["env.episode_length=60", "env.reference.eval_lead_frames=20"]
    )
    env = make_env(cfg.env, [GRASP_REFERENCE])
    folder = save_untrained_policy(tmp_path / "grasp_policy", cfg, env)
    assert cli.run_task(folder) == "grasp"
    out = tmp_path / "eval"
    assert cli.main(["--run", str(folder), "--episodes", "3", "--no-video", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["task"] == "grasp" and set(m["controllers"]) == {"policy", "replay"}
    for s in m["controllers"].values():
        assert s["episodes"] == 3 and 0.0 <= s["success_rate"] <= s["grasp_rate"] <= 1.0
        assert 0.0 < s["ee_error_m"] < 0.3  # tracking the box lift, not diverging
    assert len(m["policy_episodes"]["success"]) == 3
    assert m["goals"]["success_rate_min"] == 0.9 and isinstance(m["goals"]["success_met"], bool)
    assert cli.main(["--run", str(folder), "--episodes", "0", "--no-video", "--out", str(out)]) == 2
