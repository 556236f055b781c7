"""The cross-simulator checks: MuJoCo C agrees with MJX on the bundled sample, latency delays
the servo targets as configured, PyBullet runs the study's URDF, and bad settings are refused."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import SHIPPED, reference_slice, sharpest_window

from moim.deploy import Controller, load_policy
from moim.errors import ConfigError, InputError
from moim.eval import cli
from moim.export.policy import export_policy
from moim.robots import get_robot
from moim.sim.config import deploy_config
from moim.sim.mujoco_sim import MujocoSim
from moim.sim.pybullet_sim import PybulletSim
from moim.sim.rollout import run_episode

SPEC = get_robot("iiwa14")


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    return load_policy(export_policy(SHIPPED, tmp_path_factory.mktemp("sim") / "policy"))


@pytest.mark.slow  # ~60 s: the MJX evaluation compiles its rollout
def test_mujoco_c_matches_the_mjx_rollout(tmp_path):
    """Policy and PD replay on the bundled sample: MuJoCo C at 1 kHz through moim.deploy
    gives the MJX rollout's end-effector errors within 20 %.

    Both from the forward kinematics of the rollouts' joint angles: MJX's rollouts record the
    site positions of the forward pass before their last physics step (4 ms before their
    joint angles), which at the sample's pace reads the policy's error 23 % low (0.55 cm
    against 0.72 cm from its joint angles, 2026-12-24)."""
    from moim.envs.reference_bank import forward_kinematics
    from moim.motion.rollout import Rollout

    model = SPEC.load_model("mjx")
    errors = {}
    for sim in ("mjx", "mujoco"):
        out = tmp_path / sim
        assert cli.main(["--out", str(out), "--no-video", "--sim", sim]) == 0
        m = json.loads((out / "metrics.json").read_text())
        assert m["meta"]["sim"]["sim"] == sim
        for controller in ("policy", "pd_replay"):
            (file,) = (out / "rollouts" / controller).glob("*.npz")
            r = Rollout.load(file)
            sites, _ = forward_kinematics(model, SPEC, r.qpos)
            ee = np.linalg.norm(sites[:, 3] - r.ref_site_pos[:, 3], axis=1).mean()
            errors[sim, controller] = ee
    for controller in ("policy", "pd_replay"):
        mjx, mj = errors["mjx", controller], errors["mujoco", controller]
        assert abs(mj - mjx) <= 0.2 * mjx, (controller, mjx, mj)
    assert errors["mujoco", "policy"] < errors["mujoco", "pd_replay"] / 2, errors


def test_latency_delays_the_targets_by_its_length(policy):
    """PD replay with one control period of latency = without latency on the reference
    delayed by one frame: the same servo targets reach the same arm (to rounding: the
    low-pass adds the reference's steps in another order)."""
    ref = reference_slice(*sharpest_window(60))
    delayed_ref = np.concatenate([ref.qpos[:1], ref.qpos])
    delayed_vel = np.concatenate([ref.qvel[:1], ref.qvel])
    sim = MujocoSim(SPEC, 0.001)
    lagged = run_episode(
        Controller(policy, ref.qpos, ref.qvel, replay=True),
        sim,
        deploy_config(["latency_s=0.02"]),
    )
    shifted = run_episode(
        Controller(policy, delayed_ref, delayed_vel, replay=True), sim, deploy_config()
    )
    n = len(lagged["qpos"])
    np.testing.assert_allclose(lagged["qpos"], shifted["qpos"][:n], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(lagged["frame"], np.arange(1, n + 1))


def test_noise_and_gains_change_the_run_reproducibly(policy):
    ref = reference_slice(*sharpest_window(30))
    runs = []
    for sets in ([], ["noise_q_rad=0.001"], ["noise_q_rad=0.001"], ["kp_scale=0.8"]):
        cfg = deploy_config(sets)
        from moim.sim.rollout import gain_factors

        sim = MujocoSim(SPEC, cfg.physics_dt, *gain_factors(SPEC, cfg))
        runs.append(run_episode(Controller(policy, ref.qpos, ref.qvel), sim, cfg)["qpos"])
    assert not np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[3])
    np.testing.assert_array_equal(runs[1], runs[2])  # seeded


@pytest.mark.parametrize("servo", ["pd", "position"])
def test_pybullet_tracks_the_reference(policy, servo):
    """The study's URDF in PyBullet: PD replay follows the sample's sharpest 0.6 s within a
    few cm (its servo lags: 2 cm on average over the sample)."""
    from moim.sim.rollout import sim_rollout

    ref = reference_slice(*sharpest_window(30))
    sim = PybulletSim(SPEC, 0.001, servo=servo)
    try:
        model = SPEC.load_model("robot")
        from moim.envs.reference_bank import forward_kinematics

        def fk(q):
            return forward_kinematics(model, SPEC, q)

        sites, links = fk(ref.qpos)
        ctrl = Controller(policy, ref.qpos, ref.qvel, replay=True)
        r = sim_rollout(ctrl, sim, deploy_config(), sites, links, fk)
    finally:
        sim.close()
    ee = np.linalg.norm(r.site_pos[:, 3] - r.ref_site_pos[:, 3], axis=1)
    assert r.num_steps == 29 and r.meta["sim"] == "pybullet"
    assert ee.mean() < 0.05 and ee.max() < 0.1
    assert np.all(np.abs(r.torque) <= SPEC.torque_limits + 1e-6)


def test_pybullet_simulates_the_iiwa_only():
    with pytest.raises(InputError, match="iiwa14 only, not panda"):
        PybulletSim(get_robot("panda"), 0.001)


@pytest.mark.parametrize(
    "args, words",
    [
        (["--set", "deploy.latency=0.02"], "unknown config key 'latency'"),
        (["--set", "deploy.latency_s=0.05"], "deploy.latency_s must be in [0, 0.04]"),
        (["--set", "deploy.noise_q_rad=0.001"], "deploy.noise_q_rad has no MJX counterpart"),
        (["--set", "deploy.latency_s=0.01"], "deploy.latency_s must be 0 or 0.02 s"),
        (["--sim", "mujoco", "--rollout", "x.npz"], "--sim runs policies"),
    ],
)
def test_bad_deploy_settings_are_refused(tmp_path, capsys, args, words):
    assert cli.main(["--out", str(tmp_path / "out"), "--no-video", *args]) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_deploy_config_checks_values():
    with pytest.raises(ConfigError, match="deploy.pybullet_servo must be pd or position"):
        deploy_config(["pybullet_servo=stiff"])
    with pytest.raises(ConfigError, match="deploy.gain_error must be in"):
        deploy_config(["gain_error=1.5"])


def test_pybullet_urdf_has_the_mjcf_kinematics():
    """The URDF's link frames where the MJCF (converted from it) puts its link bodies: the
    forward kinematics of PyBullet's joint angles are the MJCF's."""
    import mujoco

    sim = PybulletSim(SPEC, 0.001)
    model = SPEC.load_model("robot")
    data = mujoco.MjData(model)
    bodies = [model.body(b).id for b in SPEC.link_bodies]
    try:
        for q in np.random.default_rng(4).uniform(*SPEC.joint_limits.T, size=(5, 7)):
            sim.reset(q, np.zeros(7))
            p = sim._p
            states = p.getLinkStates(
                sim._body, sim._joints, computeForwardKinematics=True,
                physicsClientId=sim._client,
            )  # fmt: skip
            data.qpos[:] = q
            mujoco.mj_kinematics(model, data)
            urdf = np.array([s[4] for s in states])  # the link frames' world positions
            np.testing.assert_allclose(urdf, data.xpos[bodies], atol=1e-6)
    finally:
        sim.close()
