"""A second arm is a folder, not code: the Franka Panda (``assets/panda_mjcf/``) goes through
the registry, retargeting and the imitation env with no robot-specific code (its FK against
the URDF and its converter check: ``test_robot.py``).

The Panda differs from the iiwa where the iiwa's numbers could hide in code: its elbow bends
one way only (joint 4 in [-pi, 0]), joint 6's range is not centred on 0, and its elbow and
wrist sites sit beside the shoulder-wrist line (0.0825 / 0.088 m offsets).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from test_retarget import FAST, _human_arm, _smooth_q, _synthetic_motion, _unit

from moim.cli import main as moim_main
from moim.envs import default_config, make_env
from moim.motion.human import HumanMotion
from moim.paths import SAMPLES_DIR
from moim.retarget import retarget
from moim.retarget.ik_improved import SEEDS, seeds_for, shortest_shoulder_wrist
from moim.retarget.settings import supported_robots
from moim.robots import available_robots, get_robot
from moim.robots.kinematics import Kinematics


@pytest.fixture(scope="module")
def panda():
    return get_robot("panda")


def test_the_registry_finds_both_arms_and_retargeting_supports_both():
    assert {"iiwa14", "panda"} <= set(available_robots())
    assert {"iiwa14", "panda"} <= set(supported_robots())


def test_models_agree_with_the_description(panda):
    for role in ("robot", "mjx", "scene", "scene_ghost"):
        m = panda.load_model(role)
        assert m.nu == 7
        np.testing.assert_allclose(m.jnt_range[:7], panda.joint_limits)
        for site in panda.site_names:
            assert m.site(site).id >= 0
    m = panda.load_model("robot")
    np.testing.assert_allclose(m.actuator_forcerange[:, 1], panda.torque_limits)
    assert (m.actuator_ctrlrange == m.jnt_range).all()
    sites = Kinematics(panda).sites(np.zeros(7))[0]
    lengths = panda.link_lengths
    assert np.isclose(sites[0, 2], lengths["base_to_shoulder"])
    assert np.isclose(np.linalg.norm(sites[1] - sites[0]), lengths["upper_arm"])
    assert np.isclose(np.linalg.norm(sites[2] - sites[1]), lengths["forearm"])
    assert np.isclose(np.linalg.norm(sites[3] - sites[2]), lengths["wrist_to_flange"])


def test_ik_helpers_follow_each_robots_limits(panda):
    iiwa = get_robot("iiwa14")
    np.testing.assert_array_equal(seeds_for(iiwa), SEEDS)  # all inside the iiwa's limits
    seeds = seeds_for(panda)
    assert np.all((seeds > panda.joint_limits[:, 0]) & (seeds < panda.joint_limits[:, 1]))
    # the iiwa's closed form: sqrt(a^2 + b^2 + 2ab cos(q4max)), a, b = 0.42, 0.40 m
    a, b = iiwa.link_lengths["upper_arm"], iiwa.link_lengths["forearm"]
    closed = np.sqrt(a * a + b * b + 2 * a * b * np.cos(iiwa.joint_limits[3, 1]))
    assert np.isclose(shortest_shoulder_wrist(iiwa), closed, atol=1e-6)
    # the Panda folds to ~0.18 m at q4 = -pi; stretched it spans 0.316 + 0.384 m
    d = shortest_shoulder_wrist(panda)
    assert 0.17 < d < 0.19
    stretched = Kinematics(panda).sites(np.zeros(7))[0]
    assert np.isclose(np.linalg.norm(stretched[2] - stretched[0]), 0.70)


def _retarget_unfiltered(motion: HumanMotion, fps: float, **settings):
    """Retarget onto the Panda frame for frame: no low-pass, no time scaling, speed limits
    alone (the Panda's acceleration limits would let the arm lag these brisk motions)."""
    overrides = {
        **FAST,
        "smoothing.cutoff_hz": 0.0,
        "timing.pace": "realtime",
        "timing.limit_acceleration": False,
        "timing.dt": 1 / fps,
        **settings,
    }
    return retarget(motion, "improved", robot="panda", overrides=overrides)


@pytest.fixture(scope="module")
def panda_reference(panda):
    """A smooth Panda motion inside its limits (elbow bent the Panda's way, joints 5-7 at
    their range centres) and its retargeted reference."""
    fps = 50.0
    q_star = _smooth_q(
        panda, 150, fps, centre=(0.3, 0.9, 0.0, -1.3), rest=panda.joint_limits.mean(axis=1)
    )
    return q_star, _retarget_unfiltered(_synthetic_motion(panda, q_star, fps), fps)


def test_retargeting_recovers_a_panda_motion(panda, panda_reference):
    q_star, ref = panda_reference
    assert ref.robot == "panda" and ref.num_frames == len(q_star)
    truth = Kinematics(panda).sites(q_star)
    assert np.abs(ref.human_points[:, 1:] - truth[:, :3]).max() < 1e-9  # mapping is exact
    err = np.linalg.norm(ref.site_pos[:, :3] - truth[:, :3], axis=-1)
    # The wrist within the IK's 0.5 mm tolerance; the elbow settles up to ~4 mm off here (on
    # the iiwa < 1 mm): the posture task's damped null space pulls joints 1 and 3 toward
    # their centres (with ik.posture_cost ~0 the elbow error is < 0.5 mm too).
    assert err[:, 2].max() < 1e-3 and err[:, 1].max() < 5e-3
    assert np.abs(ref.qpos[:, :4] - q_star[:, :4]).max() < 0.05
    # the redundant wrist stays at its range centres (joint 6: 1.87 rad, not 0)
    np.testing.assert_allclose(ref.qpos[:, 4:], q_star[:, 4:], atol=1e-3)
    assert ref.quality["reachable_fraction"] == 1.0
    assert ref.quality["max_limit_violation_rad"] == 0.0


def test_the_imitation_env_replays_a_panda_reference(panda_reference):
    _, ref = panda_reference
    cfg = default_config("improved", {"robot": "panda", "reference.init_noise_q": 0.0})
    env = make_env(cfg, [ref])
    step = jax.jit(env.step)
    state = jax.jit(env.reset_at, static_argnames=("noise",))(0, 0, jax.random.PRNGKey(0))
    assert state.obs.shape == (env.observation_size,) and env.action_size == 7
    ee, rewards = [], []
    for _ in range(60):
        state = step(state, jnp.zeros(env.action_size))  # zero residual = PD replay
        assert bool(jnp.all(jnp.isfinite(state.obs)))
        ee.append(float(state.metrics["ee_error_m"]))
        rewards.append(float(state.reward))
    # the servos lag this brisk motion (up to 0.6 rad/s) by a few cm and catch up
    assert np.mean(ee) < 0.06 and ee[-1] < 0.03 and float(state.done) == 0.0
    state = jax.jit(env.reset_at, static_argnames=("noise",))(0, 0, jax.random.PRNGKey(0))
    bad = []
    for _ in range(10):
        state = step(state, jnp.ones(env.action_size))  # every joint pushed off the reference
        bad.append(float(state.reward))
    best = sum(env.config.reward.scales.values())
    assert np.mean(bad) < np.mean(rewards) - 0.2 * best
    m = mujoco.MjModel.from_xml_path(str(get_robot("panda").model_path("mjx")))
    assert m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_CONTACT


def _through_the_straight_arm(fps: float) -> HumanMotion:
    """The elbow straightens, then bends again the other way in the same plane: a one-sided
    elbow must turn its bend plane by pi (joint 3) to follow."""
    bend = np.r_[np.linspace(1.0, 0.0, 100), np.linspace(0.0, -1.0, 300)]  # [rad]
    upper = np.tile(_unit(np.array([1.0, 0.3, 0.8])), (bend.size, 1))
    normal = _unit(np.cross(upper[0], [0.0, 0.0, 1.0]))
    fore = Rotation.from_rotvec(bend[:, None] * normal).apply(upper)
    return _human_arm(upper, fore, fps)


def test_training_takes_the_robot_its_references_were_made_for(panda_reference, tmp_path, capsys):
    """No --set env.robot: a Panda reference trains the Panda; naming another robot, or
    mixing robots, is an error naming the files, before any run folder exists."""
    _, ref = panda_reference
    path = tmp_path / "panda_ref.npz"
    ref.save(path)
    run = tmp_path / "run"

    def train(*argv):
        rc = moim_main(["train", "--quiet", "--out", str(run), "--reference", *map(str, argv)])
        out, err = capsys.readouterr()
        assert rc == 2 and not run.exists() and "Traceback" not in err
        return out, err

    # a 16 ms control dt: the dt check, after the robot check, names the file
    out, err = train(path, "--set", "env.substeps=4")
    assert "env.robot=panda, the robot the references were made for" in out
    assert f"{path}: reference dt 0.02 s differs from the env control dt 0.016 s" in err
    _, err = train(path, "--set", "env.robot=iiwa14")
    assert f"{path}: reference is for robot 'panda', the env simulates 'iiwa14'" in err
    iiwa = SAMPLES_DIR / "seed" / "sample_video_reference_improved.npz"
    _, err = train(path, iiwa)
    assert "--reference: the files were made for different robots: panda_ref.npz (panda), " in err
    assert "sample_video_reference_improved.npz (iiwa14); a policy drives one robot" in err


@pytest.mark.parametrize("restart_tol", [0.02, 0.0])
def test_a_one_sided_elbow_moves_onto_its_mirrored_branch(panda, restart_tol):
    fps = 50.0
    ref = _retarget_unfiltered(
        _through_the_straight_arm(fps), fps, **{"ik.branch_restart_tol_m": restart_tol}
    )
    wrist_err = np.linalg.norm(ref.site_pos[:, 2] - ref.human_points[:, 3], axis=1)
    assert ref.quality["max_limit_violation_rad"] == 0.0
    assert ref.quality["max_speed_ratio"] <= 1.0 + 1e-9  # the move is within the speed limits
    assert wrist_err[:100].max() < 5e-3
    if restart_tol > 0:
        assert ref.quality["branch_restarts"] >= 1
        assert wrist_err[-20:].max() < 1e-3  # on the new branch, tracking again
    else:  # without restarts the IK stays on its branch, the wrist far off
        assert ref.quality["branch_restarts"] == 0
        assert wrist_err[-20:].min() > 0.03


def test_the_source_holds_still_while_a_one_sided_elbow_changes_branch(panda):
    """With the uniform pace rule the source waits while the arm moves onto its mirrored
    branch (its joints at their speed limits), so the motion does not run on without it."""
    fps = 50.0
    motion = _through_the_straight_arm(fps)
    ref = _retarget_unfiltered(motion, fps, **{"timing.pace": "fastest", "timing.rule": "uniform"})
    still = np.diff(ref.source_time) < 1e-5
    assert ref.quality["branch_restarts"] >= 1
    # the move turns joint 3 by ~pi: ~1.4 s at 2.175 rad/s, all of it held
    assert 1.0 / ref.dt < still.sum() < 2.0 / ref.dt
    assert ref.quality["time_scale"] > 1.0 and ref.quality["max_speed_ratio"] <= 1.0 + 1e-9
    assert 0 <= (motion.num_frames - 1) / fps - ref.source_time[-1] < ref.dt  # all of it
    wrist_err = np.linalg.norm(ref.site_pos[:, 2] - ref.human_points[:, 3], axis=1)
    assert wrist_err[-20:].max() < 1e-3
