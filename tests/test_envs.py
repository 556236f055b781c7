"""The MJX imitation env: shapes, determinism, rewards, the study observation, bad inputs.

Compiled envs are shared per module (JAX compiles on 2 cores take ~10 s each).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from moim import compat
from moim.config import apply_overrides
from moim.envs import default_config, make_env
from moim.envs import rewards as rw
from moim.envs.observation import study_observation
from moim.errors import ConfigError, InputError, UnknownNameError
from moim.motion.reference import ReferenceMotion
from moim.robots import get_robot
from moim.robots.kinematics import Kinematics

SPEC = get_robot("iiwa14")


def smooth_reference(
    dt: float, frames: int = 40, joints: int = 7, robot: str = "iiwa14"
) -> ReferenceMotion:
    """A slow sinusoid inside the joint limits, positions from the robot's own FK."""
    t = np.arange(frames) * dt
    q = np.zeros((frames, 7))
    amp = np.array([0.3, 0.2, 0.2, 0.3, 0.2, 0.2, 0.1])[:joints]
    q[:, :joints] = amp * np.sin(2 * np.pi * 0.25 * t[:, None] + np.arange(joints))
    q[:, 3] -= 0.8  # bent elbow
    return ReferenceMotion(
        robot=robot,
        joint_names=SPEC.joints,
        dt=dt,
        qpos=q,
        site_names=SPEC.site_names,
        site_pos=Kinematics(SPEC).sites(q),
        human_points=np.full((frames, 4, 3), np.nan),
        mode="imported",
        source=f"<sinusoid dt={dt}>",
    )


_STARTS: dict[int, object] = {}


def _start(env, clip: int, frame: int, key, noise: bool = False):
    """env.reset_at, jitted once per env."""
    if id(env) not in _STARTS:
        _STARTS[id(env)] = jax.jit(env.reset_at, static_argnames=("noise",))
    return _STARTS[id(env)](clip, frame, key, noise=noise)


@pytest.fixture(scope="module")
def improved():
    cfg = default_config("improved", {"reference.init_noise_q": 0.0})
    env = make_env(cfg, [smooth_reference(0.02), smooth_reference(0.02, frames=25)])
    return env, jax.jit(env.reset), jax.jit(env.step)


@pytest.fixture(scope="module")
def study():
    cfg = default_config("study")
    env = make_env(cfg, [smooth_reference(20 / 240, joints=6)])
    return env, jax.jit(env.reset), jax.jit(env.step)


@pytest.mark.parametrize("name", ["improved", "study"])
def test_reset_step_finite_with_declared_size(name, request):
    env, reset, step = request.getfixturevalue(name)
    state = reset(jax.random.PRNGKey(0))
    assert state.obs.shape == (env.observation_size,)
    for i in range(3):
        state = step(state, 0.3 * jnp.sin(jnp.arange(env.action_size) + i))
        assert state.obs.shape == (env.observation_size,)
        assert bool(jnp.all(jnp.isfinite(state.obs))) and bool(jnp.isfinite(state.reward))
    assert set(state.metrics) >= {f"reward/{n}" for n in env.reward_names} | {"ee_error_m"}
    assert set(reset(jax.random.PRNGKey(1)).metrics) == set(state.metrics)
    assert int(state.info["step_count"]) == 3


def test_sizes_are_derived(improved, study):
    env, _, _ = improved
    nj, f = 7, len(env.config.obs.future_frames)
    assert env.observation_size == nj + nj + f * nj + nj + 3 + 3 + env.action_size
    assert env.action_size == 7
    assert study[0].observation_size == 21 and study[0].action_size == 6


def test_determinism_for_a_fixed_key(improved):
    env, reset, step = improved
    a, b = reset(jax.random.PRNGKey(7)), reset(jax.random.PRNGKey(7))
    action = jnp.full(env.action_size, 0.2)
    a, b = step(a, action), step(b, action)
    np.testing.assert_array_equal(a.obs, b.obs)
    np.testing.assert_array_equal(a.info["rng"], b.info["rng"])
    assert int(a.info["frame"]) == int(b.info["frame"])


def test_random_start_frames_cover_the_clips(improved):
    env, reset, _ = improved
    starts = {
        (int(s.info["clip"]), int(s.info["frame"]))
        for s in (reset(jax.random.PRNGKey(i)) for i in range(12))
    }
    assert len(starts) > 6
    for clip, frame in starts:
        assert 1 <= frame <= int(env.bank.lengths[clip]) - 1


def test_improved_reward_terms_max_at_zero_and_decreasing():
    sig = default_config("improved").reward.sigmas
    w = jnp.ones(7)

    def terms(e: float):
        return rw.improved_terms(
            jnp.full(7, e),
            jnp.full(7, 10 * e),
            jnp.full(3, e / 10),
            jnp.full((2, 3), e / 10),
            jnp.full(7, e),
            jnp.full(7, 100 * e),
            w,
            dict(sig),
        )

    zero = terms(0.0)
    assert all(float(v) == pytest.approx(1.0) for v in zero.values())
    prev = zero
    for e in (0.01, 0.05, 0.2, 1.0):
        cur = terms(e)
        for name in zero:
            assert 0.0 <= float(cur[name]) < float(prev[name]), name
        prev = cur


def test_joint_acc_term_penalises_a_servo_that_chatters():
    """reward.scales.joint_acc weighs the joint-acceleration kernel: an action alternating
    every control step (chatter at the control rate) scores far below a steady one."""
    cfg = default_config(
        "improved", {"reference.init_noise_q": 0.0, "reward.scales.joint_acc": 1.0}
    )
    env = make_env(cfg, [smooth_reference(0.02)])
    step = jax.jit(env.step)
    steady = chatter = _start(env, 0, 0, jax.random.PRNGKey(0))
    got = {"steady": [], "chatter": []}
    for i in range(12):
        steady = step(steady, jnp.zeros(env.action_size))
        chatter = step(chatter, jnp.full(env.action_size, 0.5 * (-1) ** i))
        got["steady"].append(float(steady.metrics["reward/joint_acc"]))
        got["chatter"].append(float(chatter.metrics["reward/joint_acc"]))
    assert np.mean(got["steady"][2:]) > 0.9  # the replay of a slow reference: ~reference's
    assert np.mean(got["chatter"][2:]) < 0.5 * np.mean(got["steady"][2:])


def test_servo_target_observation_and_residual_smoothing(improved):
    """obs.servo_target appends the low-passed servo targets minus q, the filter's state that
    the last action alone does not give; action.smoothing_on=residual low-passes the policy's
    residual only, so that with zero actions the servos aim at the reference itself (no lag).
    One env has both options (one compile); the study test covers smoothing the whole target."""
    cfg = default_config(
        "improved",
        {
            "reference.init_noise_q": 0.0,
            "obs.servo_target": True,
            "action.smoothing_on": "residual",
        },
    )
    env = make_env(cfg, [smooth_reference(0.02)])
    step = jax.jit(env.step)
    state = _start(env, 0, 0, jax.random.PRNGKey(0))
    nj = SPEC.num_joints
    base = improved[0].observation_size  # the same env without the option
    assert env.observation_size == base + nj
    s, scale = cfg.action.smoothing, cfg.action.scale
    for _ in range(3):  # the reference moves: a filtered target would trail it
        state = step(state, jnp.zeros(env.action_size))
        q_ref = env.bank.qpos[env.bank.row(0, int(state.info["frame"]) - 1)]
        np.testing.assert_allclose(state.info["target"], q_ref, atol=1e-6)
    for action in (0.5, -0.5):
        state = step(state, jnp.full(env.action_size, action))
        q = state.pipeline_state.qpos[:nj]
        assert state.obs.shape == (env.observation_size,)
        np.testing.assert_allclose(state.obs[-nj:], state.info["target"] - q, atol=1e-6)
    np.testing.assert_allclose(state.obs[base - env.action_size : base], -0.5)  # last action
    # smoothing 0.5: the residual is a blend of both actions' (the filter started from 0)
    q_ref = env.bank.qpos[env.bank.row(0, int(state.info["frame"]) - 1)]
    residual = scale * (s * -0.5 + (1 - s) * s * 0.5)
    np.testing.assert_allclose(state.info["target"], q_ref + residual, atol=1e-5)


def test_study_reward_terms_max_at_zero_and_decreasing():
    c = jnp.asarray(default_config("study").reward.joint_weights)
    prev = rw.study_terms(jnp.zeros(6), jnp.zeros(6), jnp.zeros(3), c)
    assert all(float(v) == 0.0 for v in prev.values())
    for e in (0.01, 0.1, 1.0):
        cur = rw.study_terms(jnp.full(6, e), jnp.full(6, e), jnp.full(3, e), c)
        assert all(float(cur[n]) < float(prev[n]) for n in cur)
        prev = cur
    # the study's numbers: -1 * sum c |e| - 0.1 * sum c |e| - 100 |e_ee|
    e = rw.study_terms(jnp.full(6, 0.1), jnp.full(6, 0.2), jnp.array([0.03, 0.0, 0.04]), c)
    assert float(e["joint_pos"]) == pytest.approx(-3.21, rel=1e-5)
    assert float(e["joint_vel"]) == pytest.approx(-6.42, rel=1e-5)
    assert float(e["ee_pos"]) == pytest.approx(-0.05, rel=1e-5)


def test_playing_the_reference_scores_near_the_maximum(improved):
    env, _, step = improved
    state = _start(env, 0, 0, jax.random.PRNGKey(0))
    rewards, ee = [], []
    for _ in range(int(env.bank.lengths[0]) - 1):
        state = step(state, jnp.zeros(env.action_size))  # zero residual = PD replay
        rewards.append(float(state.reward))
        ee.append(float(state.metrics["ee_error_m"]))
    best = sum(env.config.reward.scales.values())
    assert np.mean(rewards) > 0.6 * best  # PD servos lag and sag under gravity a little
    assert np.mean(ee) < 0.03
    # a policy that pushes every joint off the reference scores clearly worse
    state = _start(env, 0, 0, jax.random.PRNGKey(0))
    bad = []
    for _ in range(10):
        state = step(state, jnp.ones(env.action_size))
        bad.append(float(state.reward))
    assert np.mean(bad) < np.mean(rewards) - 0.3 * best


def _zscore(x: np.ndarray) -> np.ndarray:
    return (x - x.mean()) / x.std()


def test_study_observation_equals_hand_computed_on_a_known_state(study):
    env, _, step = study
    k = 5
    state = _start(env, 0, k, jax.random.PRNGKey(0))
    q_ref = np.asarray(env.bank.qpos[env.bank.row(0, k), :6])
    # on the reference, at rest relative to it: [q_ref, 0, 0, 0] z-scored as one vector
    want = _zscore(np.concatenate([q_ref, np.zeros(15)]))
    np.testing.assert_allclose(state.obs, want, rtol=1e-5, atol=1e-5)
    # after a step: robot values read back from the MJX data
    q_prev = np.asarray(state.pipeline_state.qpos[:6])
    new = step(state, jnp.full(6, 0.05))
    d = new.pipeline_state
    q = np.asarray(d.qpos[:6])
    ee = np.asarray(d.site_xpos[env._sites[3]])
    ref_ee = np.asarray(
        env.bank.site_pos[env.bank.row(0, k), 3]
    )  # the study scores the shown frame first
    parts = np.concatenate([q_ref, q_ref - q, (q_ref - q_ref) - (q - q_prev), ref_ee - ee])
    np.testing.assert_allclose(new.obs, _zscore(parts), rtol=1e-4, atol=1e-4)
    assert int(new.info["frame"]) == k + 1
    # the per-part variant and the unnormalised one
    args = [jnp.asarray(v) for v in (q_ref, q, q_ref - q_ref, q - q_prev, ref_ee, ee)]
    raw = study_observation(*args, normalise="none")
    np.testing.assert_allclose(raw, parts, rtol=1e-5, atol=1e-6)
    per = np.asarray(study_observation(*args, normalise="per_part"))
    np.testing.assert_allclose(per[18:], _zscore(ref_ee - ee), rtol=1e-4, atol=1e-4)


def test_study_smoothing_and_joint7_hold(study):
    env, _, step = study
    state = _start(env, 0, 3, jax.random.PRNGKey(0))
    a1, a2 = jnp.full(6, 0.1), jnp.full(6, -0.1)
    s1 = step(state, a1)
    np.testing.assert_allclose(s1.info["target"][:6], 2 * np.pi * 0.1, rtol=1e-6)  # first: a
    s2 = step(s1, a2)
    want = 0.03 * (2 * np.pi * -0.1) + 0.97 * (2 * np.pi * 0.1)
    np.testing.assert_allclose(s2.info["target"][:6], want, rtol=1e-5)
    assert float(s2.pipeline_state.ctrl[6]) == 0.0  # joint 7: reference value 0, not driven


def test_reward_ablation_is_a_config_override():
    cfg = default_config("improved", {"reward.scales.joint_vel": 0.0})
    assert cfg.reward.scales.joint_vel == 0.0
    with pytest.raises(ConfigError, match="unknown config key 'reward.scales.speed'"):
        default_config("improved", ["reward.scales.speed=1"])
    with pytest.raises(ConfigError, match=r"unknown terms \['action_rate', 'links'\]"):
        default_config("improved", ["reward.kind=study"])


def test_bad_configs_get_clear_errors():
    with pytest.raises(ConfigError, match="unknown config key 'reward.scale'"):
        default_config("improved", ["reward.scale=1"])
    with pytest.raises(ConfigError, match="expects int"):
        default_config("improved", ["substeps=fast"])
    with pytest.raises(ConfigError, match="must be true or false"):
        default_config("improved", ["randomize.enabled=3"])
    with pytest.raises(ConfigError, match="action.kind must be one of"):
        default_config("improved", ["action.kind=torque"])
    with pytest.raises(ConfigError, match="smoothing"):
        default_config("study", ["action.smoothing=0"])
    with pytest.raises(UnknownNameError, match="known: improved, study"):
        default_config("fast")
    cfg = apply_overrides(default_config("study"), ["obs.kind=improved"])
    assert cfg.obs.kind == "improved"  # apply_overrides does not validate; the env does
    with pytest.raises(ConfigError):
        default_config("study", ["action.num_joints=7"])
    with pytest.raises(ConfigError, match="obs.servo_target"):
        default_config("study", ["obs.servo_target=true"])
    with pytest.raises(ConfigError, match="action.smoothing_on must be one of target, residual"):
        default_config("improved", ["action.smoothing_on=servo"])
    with pytest.raises(ConfigError, match="smoothing_on=residual needs action.kind=residual"):
        default_config("study", ["action.smoothing_on=residual"])
    for bounds in ("[0.9]", "[0.9,1.0,1.1]", "[1.1,0.9]", "[0,1]"):  # [low, high], 0 < low <= high
        with pytest.raises(ConfigError, match=r"randomize.mass_scale must be \[low, high\]"):
            default_config("improved", [f"randomize.mass_scale={bounds}"])


def test_reference_for_another_robot_is_rejected(tmp_path):
    ref = smooth_reference(0.02)
    ref.robot = "panda"
    path = ref.save(tmp_path / "panda.npz")
    with pytest.raises(InputError, match="panda.npz.*robot 'panda'"):
        make_env(default_config("improved"), [str(path)])
    with pytest.raises(InputError, match="robot 'panda'"):
        make_env(default_config("improved"), [ref])


def test_reference_past_the_joint_limits_is_rejected(tmp_path):
    ref = smooth_reference(0.02)
    q = np.array(ref.qpos)
    q[7, 2] = 10.0  # joint 3 of the iiwa ends at 2.967 rad
    ref.qpos = q
    path = ref.save(tmp_path / "wild.npz")
    with pytest.raises(
        InputError, match=r"wild.npz: reference joint \S+ is at 10.000 rad in frame 7"
    ):
        make_env(default_config("improved"), [str(path)])
    q[7, 2] = get_robot("iiwa14").joint_limits[2, 1] + 0.005  # within the tolerance: a rounding
    ref.qpos = q
    make_env(default_config("improved"), [ref])


def test_reference_dt_must_match_or_be_resampled(tmp_path):
    path = smooth_reference(0.05).save(tmp_path / "slow.npz")
    with pytest.raises(InputError, match=r"slow.npz: reference dt 0.05 s differs .*resample"):
        make_env(default_config("improved"), [str(path)])
    env = make_env(default_config("improved", {"reference.resample": True}), [str(path)])
    assert int(env.bank.lengths[0]) == 98  # 39 x 0.05 s / 0.02 s + 1
    q = np.asarray(env.bank.qpos[env.bank.clip_rows(0)])
    np.testing.assert_allclose(q[::5], smooth_reference(0.05).qpos[::2], atol=1e-5)


def test_compat_device_put_replicated_stacks_copies_on_local_devices():
    from conftest import xla_compiles

    x = {"a": jnp.arange(6.0).reshape(2, 3), "b": jnp.int32(4), "c": jnp.zeros((5, 7), jnp.int8)}
    devices = jax.local_devices()
    with xla_compiles() as compiles:
        out = compat.device_put_replicated(x, devices)
    assert len(compiles) == 1  # one program copies every leaf
    np.testing.assert_array_equal(out["c"], np.zeros((len(devices), 5, 7), np.int8))
    np.testing.assert_array_equal(out["a"], np.stack([np.asarray(x["a"])] * len(devices)))
    np.testing.assert_array_equal(out["b"], np.full(len(devices), 4))
    assert out["a"].dtype == x["a"].dtype
    assert {s.device for s in out["a"].addressable_shards} == set(devices)
    assert all(s.data.shape == (1, 2, 3) for s in out["a"].addressable_shards)
    added = compat.install()
    assert hasattr(jax, "device_put_replicated")
    assert compat.install() == []  # idempotent
    assert set(added) <= {"jax.device_put_replicated", "brax.training.acting.Evaluator"}


def _toy_brax_env(resets: list | None = None):
    """A batched toy Brax env (2 observations, 1 action, 5-step episodes) for evaluators;
    each executed reset appends to ``resets`` when given."""
    from brax.envs.base import Env, State
    from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

    class Toy(Env):
        observation_size, action_size, backend = 2, 1, "toy"

        def reset(self, rng):
            x = jax.random.normal(rng, (2,))
            zero = jnp.zeros(())
            if resets is not None:
                jax.debug.callback(lambda: resets.append(1))
            return State(x, x, zero, zero, {"x": zero}, {})

        def step(self, state, action):
            x = state.obs + action[0]
            metrics = {**state.metrics, "x": x[0]}  # keep the wrappers' keys
            return state.replace(pipeline_state=x, obs=x, reward=-jnp.sum(x**2), metrics=metrics)

    return EpisodeWrapper(VmapWrapper(Toy()), episode_length=5, action_repeat=1)


def _toy_evaluator(resets: list | None = None):
    from brax.training import acting

    return acting.Evaluator(
        _toy_brax_env(resets),
        lambda p: lambda obs, key: (obs[..., :1] * p["w"], {}),
        num_eval_envs=4,
        episode_length=5,
        action_repeat=1,
        key=jax.random.PRNGKey(0),
    )


def _brax_ppo_params(w: float, weak_eps: bool) -> dict:
    """Parameters as Brax's PPO hands them to its evaluator: slice 0 of a pmap output (axis
    name "i"); the first evaluation's normaliser holds a weakly typed float (std_eps)."""
    rep = jax.pmap(lambda t: t, axis_name=compat.BRAX_PMAP_AXIS)
    wv = rep(jnp.full((jax.local_device_count(), 1), w))[0]
    eps = rep(jnp.stack([jnp.asarray(0.0)] * jax.local_device_count()))[0]
    return {"w": wv, "eps": eps if weak_eps else eps.astype(jnp.float32)}


def test_brax_evaluator_compiles_its_program_once():
    """Brax's evaluator donates its last state to the next evaluation; with the first state
    from jit(reset) and later ones typed by the pmapped parameters, the evaluation program
    compiled twice (~50 s of a tiny grasp run on CPU). A toy env shows the program count.
    The state to donate first is made without running (or compiling) a reset of its own."""
    compat.install()
    resets: list = []
    ev = _toy_evaluator(resets)
    jax.effects_barrier()
    assert resets == []
    ev.run_evaluation(_brax_ppo_params(0.5, weak_eps=True), training_metrics={})
    jax.effects_barrier()
    assert resets  # the evaluation program resets its envs itself
    for _ in range(2):
        ev.run_evaluation(_brax_ppo_params(0.5, weak_eps=False), training_metrics={})
    assert ev._generate_eval_unroll._cache_size() == 1


def test_overlapped_evaluation_gives_brax_metrics_and_compiles_on_its_own_thread():
    """train.overlap_eval_compile: Brax's evaluator is built, and its program compiled, on a
    second thread; the evaluations then give the metrics of an evaluator built in place (same
    key sequence, starting parameters first), and the main thread compiles no evaluation.
    The second thread traces nothing before the main thread has lowered a large program (in
    training, Brax's training step: traced side by side, it took ~2x as long to trace)."""
    import threading
    import time

    from jax import monitoring

    from moim.train.evaluation import LARGE_LOWERING_S, LOWERING_EVENT, OverlappedEvaluation

    def training_step_like(x):  # ~6000 ops: its lowering takes > LARGE_LOWERING_S
        for i in range(2000):
            x = jnp.sin(x) * 1.0001 + i
        return x

    compat.install()
    params = [
        _brax_ppo_params(0.5, weak_eps=True),
        _brax_ppo_params(-0.25, weak_eps=False),
        _brax_ppo_params(0.1, weak_eps=False),
    ]
    ref = _toy_evaluator()
    timing = ("eval/walltime", "eval/epoch_eval_time", "eval/sps")
    expected = [ref.run_evaluation(p, {"training/x": 1.0}) for p in params]

    compiled_on, traced_at, lowered_at = [], [], []

    def listener(event, secs, fun_name="", **_kw):
        name = threading.current_thread().name
        if event.endswith("backend_compile_duration") and "eval_unroll" in str(fun_name):
            compiled_on.append(name)
        if event.endswith("jaxpr_trace_duration") and name == "moim-evaluation-compile":
            traced_at.append(time.monotonic())
        if event == LOWERING_EVENT and secs >= LARGE_LOWERING_S and name == "MainThread":
            lowered_at.append(time.monotonic())

    monitoring.register_event_duration_secs_listener(listener)
    overlapped = OverlappedEvaluation(initial=True)
    try:
        with overlapped.hook():  # as around ppo.train
            ev = _toy_evaluator()  # returns at once: Brax's __init__ runs on the thread
            assert not hasattr(ev, "_generate_eval_unroll") or overlapped._thread.is_alive()
            overlapped.starting_params(params[0])
            overlapped._thread.join(0.5)
            assert not overlapped.compiled() and not traced_at  # waits for the main thread
            jax.jit(training_step_like).lower(1.0)  # the training step's lowering
            overlapped._thread.join()
        assert lowered_at and traced_at and min(traced_at) > lowered_at[0]
        assert overlapped.compiled()
        got = [overlapped.evaluate(overlapped.take_initial(), {"training/x": 1.0})]
        assert overlapped.take_initial() is None  # the starting parameters are evaluated once
        got += [overlapped.evaluate(p, {"training/x": 1.0}) for p in params[1:]]
    finally:
        monitoring.unregister_event_duration_listener(listener)
    for g, e in zip(got, expected, strict=True):
        assert g.keys() == e.keys() and "training/x" in g
        assert {k: v for k, v in g.items() if k not in timing} == {
            k: v for k, v in e.items() if k not in timing
        }
    assert compiled_on == ["moim-evaluation-compile"]  # once, on the second thread


def test_replicated_state_has_the_type_of_brax_pmap_outputs():
    """Brax's training step is pmapped with axis name BRAX_PMAP_AXIS; if the replicated
    initial state's type (sharding included) differed from the step's outputs, the step
    would compile twice (measured: +23 s on CPU, ~+70 s on an H100)."""
    x = {"w": jnp.ones((3, 2)), "n": jnp.uint32(7)}
    rep = compat.device_put_replicated(x, jax.local_devices())
    step = jax.pmap(lambda t: jax.tree.map(lambda v: v + 1, t), axis_name=compat.BRAX_PMAP_AXIS)
    out = step(rep)
    for k in x:
        assert jax.typeof(rep[k]) == jax.typeof(out[k])
        assert rep[k].sharding == out[k].sharding


def test_offset_augmentation_keeps_speeds_and_limits_and_the_originals_first():
    from moim.envs.reference_bank import build_bank

    ref = smooth_reference(0.02)
    model = SPEC.load_model("mjx")
    bank = build_bank(
        [ref], SPEC, model, 0.02, augment_copies=3, augment_offset_rad=0.4, augment_seed=1
    )
    assert bank.num_clips == 4 and bank.names[1].endswith("#offset1")
    q = np.stack([np.asarray(bank.qpos[bank.clip_rows(c)]) for c in range(4)])
    q0 = np.asarray(ref.qpos)
    np.testing.assert_allclose(q[0], q0, atol=1e-6)  # the reference itself is clip 0
    lo, hi = SPEC.joint_limits[:, 0], SPEC.joint_limits[:, 1]
    assert np.all(q >= lo - 1e-6) and np.all(q <= hi + 1e-6)
    for c in range(1, 4):
        shift = q[c] - q0
        inside = (q0 + shift.mean(0) > lo + 0.05) & (q0 + shift.mean(0) < hi - 0.05)
        assert np.ptp(shift[:, inside.all(0)], axis=0).max() < 1e-5  # a constant offset
        assert 0 < np.abs(shift.mean(0)).max() <= 0.4 + 1e-6
    qvel = [np.asarray(bank.qvel[bank.clip_rows(c)]) for c in (0, 1)]
    np.testing.assert_allclose(qvel[1], qvel[0])  # same speeds
    # positions come from FK of the shifted angles
    np.testing.assert_allclose(
        np.asarray(bank.site_pos[bank.clip_rows(2)]), Kinematics(SPEC).sites(q[2]), atol=1e-5
    )


def test_bank_stores_clips_end_to_end_and_reads_past_the_end_as_the_last_frame():
    """Clips of different lengths take their own frames only (no padding to the longest);
    a frame past a clip's end reads its last frame, never the next clip's first."""
    from moim.envs.reference_bank import build_bank

    short, long = smooth_reference(0.02, frames=12), smooth_reference(0.02, frames=40)
    bank = build_bank([long, short], SPEC, SPEC.load_model("mjx"), 0.02)
    assert bank.qpos.shape[0] == 52 and bank.max_length == 40
    assert bank.clip_rows(1) == slice(40, 52)
    np.testing.assert_allclose(bank.qpos[bank.clip_rows(1)], short.qpos, atol=1e-6)
    rows = np.asarray(jax.jit(bank.row)(jnp.array([1, 1, 0, 0]), jnp.array([3, 30, 39, 45])))
    np.testing.assert_array_equal(rows, [43, 51, 39, 39])


def test_rollout_compiles_once_per_policy(improved, monkeypatch):
    """Clips of different lengths run in fixed chunks through one compiled scan that takes
    the reference bank as an argument, and the chunked rollout equals one scan over the whole
    clip."""
    import moim.envs.rollout as ro

    env, _, _ = improved
    monkeypatch.setattr(ro, "CHUNK_STEPS", 16)  # 24 and 39 steps: 2 and 3 chunks, cut
    policy = ro.replay_policy(env)
    a = ro.rollout(env, policy, reference_index=1)
    assert ro._scan_fn(env, policy) is ro._scan_fn(env, policy)
    b = ro.rollout(env, policy, reference_index=1)
    np.testing.assert_array_equal(a.qpos, b.qpos)
    assert a.num_steps == 24
    c = ro.rollout(env, policy, reference_index=0)
    assert c.num_steps == 39
    # recorded positions are those of the recorded joint angles (mjx.step leaves site_xpos
    # at the start of its last physics step)
    from moim.robots import get_robot
    from moim.robots.kinematics import Kinematics

    kin = Kinematics(get_robot(env.config.robot))
    np.testing.assert_allclose(c.site_pos, kin.sites(c.qpos), atol=1e-5)
    assert ro._scan_fn(env, policy)._cache_size() == 1  # one program for both lengths
    # the same scan over the whole clip at once (a program of its own)
    state0 = env.reset_at(0, 0, jax.random.PRNGKey(0), noise=False)
    keys = jax.random.split(jax.random.PRNGKey(0), 39)
    scan = ro._scan_fn(env, policy)
    _, whole = scan(env.bank, state0, keys)
    np.testing.assert_array_equal(np.asarray(whole["qpos"]), c.qpos)
    np.testing.assert_array_equal(np.asarray(whole["site_pos"]), c.site_pos)
    # the reference bank is the program's argument, not a constant embedded in it
    shape = "x".join(map(str, env.bank.qpos.shape))
    text = scan.lower(env.bank, state0, keys[:16]).as_text()
    main = next(line for line in text.splitlines() if "func.func public @main" in line)
    assert f"%arg0: tensor<{shape}xf32>" in main, main[:300]
    assert not [line for line in text.splitlines() if "constant" in line and f"<{shape}x" in line]
