"""moim export RUN and moim.deploy: the ONNX policy acts as the JAX one, the NumPy controller
sees and commands what the MJX env does, and the exported folder is checked when read."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from conftest import SAMPLE, SHIPPED, reference_slice, sharpest_window

from moim.deploy import Chain, Controller, load_policy
from moim.errors import InputError
from moim.export.policy import export_policy
from moim.robots import get_robot
from moim.robots.registry import SITE_ROLES

WINDOW = sharpest_window(100)  # 2 s of the bundled sample around its sharpest turn


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    return export_policy(SHIPPED, tmp_path_factory.mktemp("deploy") / "policy")


@pytest.fixture(scope="module")
def policy(exported):
    return load_policy(exported)


@pytest.fixture(scope="module")
def env():
    from moim.eval import controllers as C

    run = C.load_run(SHIPPED)
    return C.make_env(run, C.env_config(run), [reference_slice(*WINDOW)], [SAMPLE])


def test_policy_json_names_the_layout(exported, policy):
    meta = json.loads((exported / "policy.json").read_text())
    layout = meta["observation"]["layout"]
    assert [e["name"] for e in layout] == [
        "q", "dq", "q_ref_ahead_minus_q", "dq_ref_next", "ee_error", "elbow_error", "last_action"
    ]  # fmt: skip
    offsets = np.cumsum([0] + [e["size"] for e in layout])
    assert [e["offset"] for e in layout] == offsets[:-1].tolist()
    assert offsets[-1] == meta["observation"]["size"] == policy.observation_size
    assert meta["control_period_s"] == pytest.approx(0.02)
    assert meta["action"] | {"meaning": ""} == {
        "kind": "residual",
        "size": 7,
        "joints": list(get_robot("iiwa14").joints),
        "scale_rad": 0.3,
        "meaning": "",
    }
    assert meta["smoothing"]["factor"] == 0.2 and meta["smoothing"]["on"] == "residual"


def test_forward_kinematics_match_mujoco(policy):
    spec = get_robot("iiwa14")
    model = spec.load_model("robot")
    data = mujoco.MjData(model)
    sites = [model.site(spec.sites[r]).id for r in SITE_ROLES]
    q = np.random.default_rng(0).uniform(*spec.joint_limits.T, size=(30, 7))
    want = []
    for row in q:
        data.qpos[:] = row
        mujoco.mj_kinematics(model, data)
        want.append(data.site_xpos[sites].copy())
    np.testing.assert_allclose(policy.chain.sites(q), np.array(want), atol=1e-12)
    np.testing.assert_allclose(policy.chain.sites(q[3], ["ee"]), want[3][3:], atol=1e-12)


def test_forward_kinematics_of_an_anchored_hinge():
    """A hinge whose axis does not pass through its body's origin turns about its anchor."""
    chain = Chain(
        {
            "num_joints": 1,
            "bodies": [
                {"name": "a", "parent": -1, "pos": [0, 0, 1], "quat": [1, 0, 0, 0],
                 "joint": {"index": 0, "axis": [0, 0, 1], "pos": [1, 0, 0]}},
            ],
            "sites": {"tip": {"body": 0, "pos": [2, 0, 0]}},
        }
    )  # fmt: skip
    # a quarter turn about the vertical axis through (1, 0, 1) moves (2, 0, 1) to (1, 1, 1)
    np.testing.assert_allclose(chain.sites(np.array([np.pi / 2]))[0], [1, 1, 1], atol=1e-12)


def test_onnx_matches_jax_on_recorded_observations(policy, env):
    """Observations the env produced (resets all along the slice) and the deploy
    controller produced in closed loop (MuJoCo C): the ONNX and JAX actions agree."""
    from moim.deploy import Controller
    from moim.sim.config import default_config
    from moim.sim.mujoco_sim import MujocoSim
    from moim.train.policy_io import load_policy as load_jax_policy

    reset = jax.jit(lambda k, key: env.reset_at(0, k, key))
    recorded = [np.asarray(reset(k, jax.random.PRNGKey(k)).obs) for k in range(0, 95, 5)]
    ref = reference_slice(*WINDOW)
    ctrl = Controller(policy, ref.qpos, ref.qvel)
    sim = MujocoSim(get_robot("iiwa14"), default_config().physics_dt)
    sim.reset(ref.qpos[0], ref.qvel[0])
    target = ctrl.reset()
    while not ctrl.done:
        q, dq = sim.joints()
        recorded.append(ctrl.observation(q, dq))
        target = ctrl.step(q, dq)
        for _ in range(20):
            sim.step(target)
    obs = np.stack(recorded).astype(np.float32)
    jax_fn, _ = load_jax_policy(SHIPPED)
    want = np.asarray(jax.vmap(lambda o: jax_fn(o, jax.random.PRNGKey(0)))(jnp.asarray(obs)))
    got = np.stack([policy.act(o) for o in obs])
    assert len(obs) > 100
    np.testing.assert_allclose(got, want, atol=1e-5, rtol=0)


def test_observation_matches_the_env_at_reset(policy, env):
    """Same state, same reference frame: the NumPy observation is the env's (float32)."""
    ref = reference_slice(*WINDOW)
    ctrl = Controller(policy, ref.qpos, ref.qvel)
    reset = jax.jit(lambda k, key: env.reset_at(0, k, key))
    for start in (0, 17, 90, 98):
        state = reset(start, jax.random.PRNGKey(start))  # 0.02 rad of joint noise
        q, dq = np.asarray(state.pipeline_state.qpos), np.asarray(state.pipeline_state.qvel)
        ctrl.reset(start)
        np.testing.assert_allclose(ctrl.observation(q, dq), np.asarray(state.obs), atol=2e-6)


@pytest.mark.slow  # ~20 s: compiling the MJX env step
def test_servo_targets_match_the_env(policy, env):
    """The same actions step by step: the controller's servo targets are the env's (the
    residual low-pass and the reference's advance included), clipped to the joint ranges."""
    ref = reference_slice(*WINDOW)
    ctrl = Controller(policy, ref.qpos, ref.qvel)
    step = jax.jit(env.step)
    state = jax.jit(lambda key: env.reset_at(0, 0, key, noise=False))(jax.random.PRNGKey(0))
    ctrl.reset(0)
    actions = np.random.default_rng(1).uniform(-1.2, 1.2, (12, 7))  # beyond +-1: clipped
    for a in actions:
        q = np.asarray(state.pipeline_state.qpos)
        state = step(state, jnp.asarray(a, jnp.float32))
        want = np.clip(np.asarray(state.pipeline_state.ctrl), *policy.ctrl_range.T)
        np.testing.assert_allclose(ctrl.targets(a, q), want, atol=2e-6)
        assert ctrl.frame == int(state.info["frame"]) - 1


def test_replay_controller_sends_the_reference(policy):
    ref = reference_slice(*WINDOW)
    ctrl = Controller(policy, ref.qpos, ref.qvel, replay=True)
    ctrl.reset()
    sent = [ctrl.step(ref.qpos[k], ref.qvel[k]) for k in range(ref.num_frames - 1)]
    np.testing.assert_allclose(sent, ref.qpos[1:], atol=1e-12)
    assert ctrl.done


def test_exported_folder_is_checked(exported, tmp_path):
    broken = tmp_path / "broken"
    broken.mkdir()
    for f in exported.iterdir():
        (broken / f.name).write_bytes(f.read_bytes())
    (broken / "policy.onnx").write_bytes(b"not onnx")
    with pytest.raises(InputError, match="policy.onnx: onnxruntime cannot load it"):
        load_policy(broken)
    (broken / "normalizer.json").unlink()
    with pytest.raises(InputError, match="normalizer.json is missing"):
        load_policy(broken)


@pytest.mark.slow  # ~30 s: an untrained study-configuration policy, its env and its step
def test_study_configuration_policy(tmp_path):
    """The study's observation (21 z-scored values, step velocities) and absolute actions on
    6 joints with the target low-pass: exported, the controller matches the env."""
    from moim.envs.imitation import make_env
    from moim.train.config import default_config
    from moim.train.policy_io import save_untrained_policy

    cfg = default_config("study", "cpu")
    cfg.env.reference.resample = True
    cfg.env.obs.study_normalise = "none"  # raw values: the z-score is checked below
    env = make_env(cfg.env, [reference_slice(*sharpest_window(300))])
    run = save_untrained_policy(tmp_path / "study", cfg, env)
    policy = load_policy(export_policy(run, tmp_path / "exported"))
    assert policy.meta["observation"]["kind"] == "study" and policy.observation_size == 21
    assert policy.control_period == pytest.approx(1 / 12)
    q_ref = np.asarray(env.bank.qpos, np.float64)
    ctrl = Controller(policy, q_ref, np.asarray(env.bank.qvel, np.float64))
    state = jax.jit(lambda key: env.reset_at(0, 0, key, noise=False))(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    ctrl.reset(0)
    noise = np.random.default_rng(2).uniform(-0.01, 0.01, (8, 6))
    for n, e in enumerate(noise):  # absolute actions near the reference: the arm follows it
        a = q_ref[n, :6] / policy.meta["action"]["scale_rad"] + e
        q = np.asarray(state.pipeline_state.qpos, np.float64)
        dq = np.asarray(state.pipeline_state.qvel, np.float64)
        obs, want_obs = ctrl.observation(q, dq), np.asarray(state.obs)
        np.testing.assert_allclose(obs[:18], want_obs[:18], atol=2e-6)
        # MJX's site positions come from the forward pass before the last physics step of
        # the env's step (1/240 s before its joint angles): the ee error only to 2 mm
        np.testing.assert_allclose(obs[18:], want_obs[18:], atol=2e-3)
        state = step(state, jnp.asarray(a, jnp.float32))
        want = np.clip(np.asarray(state.pipeline_state.ctrl), *policy.ctrl_range.T)
        np.testing.assert_allclose(ctrl.targets(a, q), want, atol=2e-6)


@pytest.mark.parametrize("normalise", ["whole", "per_part", "none"])
def test_study_normalisation_is_the_env_s(normalise):
    from moim.deploy.controller import _zscore
    from moim.envs.observation import study_observation

    rng = np.random.default_rng(3)
    parts = [rng.normal(size=6) for _ in range(4)] + [rng.normal(size=3), rng.normal(size=3)]
    want = np.asarray(study_observation(*map(jnp.asarray, parts), normalise))
    raw = [parts[0], parts[0] - parts[1], parts[2] - parts[3], parts[4] - parts[5]]
    if normalise == "per_part":
        got = np.concatenate([_zscore(p) for p in raw])
    else:
        got = np.concatenate(raw)
        got = _zscore(got) if normalise == "whole" else got
    np.testing.assert_allclose(got, want, atol=1e-5)


def test_deploy_needs_no_jax_or_mujoco(exported):
    """A control loop's process: loading and running the policy imports neither."""
    import subprocess
    import sys

    code = (
        "import sys, numpy as np; from moim.deploy import Controller, load_policy; "
        f"p = load_policy({str(exported)!r}); c = Controller(p, np.zeros((5, 7))); c.reset(); "
        "c.step(np.zeros(7), np.zeros(7)); "
        "print(sorted(m for m in ('jax', 'mujoco', 'brax', 'scipy') if m in sys.modules))"
    )
    from moim.paths import REPO_ROOT

    run = [sys.executable, "-c", code]
    out = subprocess.run(run, capture_output=True, text=True, check=True, cwd=REPO_ROOT)
    assert out.stdout.strip() == "[]"
