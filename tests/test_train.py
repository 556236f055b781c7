"""Training orchestration: configs, segment plan, policy files, and a tiny real PPO run."""

from __future__ import annotations

import importlib.util
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from moim.errors import ConfigError, InputError, UnknownNameError
from moim.motion.reference import ReferenceMotion
from moim.robots import get_robot
from moim.robots.kinematics import Kinematics
from moim.train.config import SMOKE_SIZES, default_config, steps_per_update
from moim.train.policy_io import load_policy
from moim.train.trainer import segment_plan

SPEC = get_robot("iiwa14")

TINY = [
    *SMOKE_SIZES,
    "ppo.num_timesteps=2048",
    "train.checkpoint_every=1024",
    "train.log_every=0",  # no host callback: the persistent cache keeps the training step
    "ppo.network.policy_hidden_layer_sizes=[16]",
    "ppo.network.value_hidden_layer_sizes=[16]",
    "train.final_rollout=false",
]


def _reference(frames: int = 30) -> ReferenceMotion:
    t = np.arange(frames) * 0.02
    q = 0.3 * np.sin(2 * np.pi * 0.5 * t[:, None] + np.arange(7))
    return ReferenceMotion(
        robot="iiwa14",
        joint_names=SPEC.joints,
        dt=0.02,
        qpos=q,
        site_names=SPEC.site_names,
        site_pos=Kinematics(SPEC).sites(q),
        human_points=np.full((frames, 4, 3), np.nan),
        mode="imported",
        source="<sinusoid>",
    )


def test_backend_defaults_and_validation():
    cpu, gpu = default_config("improved", "cpu"), default_config("improved", "gpu")
    assert gpu.ppo.num_envs > cpu.ppo.num_envs
    assert default_config("study").env.substeps == 20
    with pytest.raises(ConfigError, match="multiple of ppo.num_envs"):
        default_config("improved", "cpu", ["ppo.num_envs=100"])
    with pytest.raises(ConfigError, match="unknown config key"):
        default_config("improved", "cpu", ["ppo.lr=1"])
    with pytest.raises(ConfigError, match="expects int"):
        default_config("improved", "cpu", ["ppo.num_envs=1.5"])
    # a whole number written as a float is the int (2e6 steps, as the study writes it)
    assert (
        default_config("improved", "cpu", ["ppo.num_timesteps=2e6"]).ppo.num_timesteps == 2_000_000
    )


def test_grasp_preset_is_the_grasp_task_with_imitation_ppo():
    from moim.train.tasks import task_of

    g = default_config("grasp", "cpu")
    assert task_of(g.env) == "grasp" and g.env.robot == "iiwa14_gripper"
    assert task_of(default_config("improved").env) == "imitate"
    assert g.ppo.discounting == default_config("improved").ppo.discounting
    with pytest.raises(ConfigError, match="max_lead_frames"):
        default_config("grasp", "cpu", ["env.reference.max_lead_frames=5"])  # < min_lead 10
    with pytest.raises(UnknownNameError, match="config preset"):
        default_config("grasping")


@pytest.mark.parametrize(
    "preset, mean_below, std_range",
    [("grasp", 0.05, (0.099, 0.101)), ("improved", None, None)],
)
def test_initial_policy_matches_its_network_settings(preset, mean_below, std_range):
    """The grasp preset's Gaussian policy starts as the replay (action mean ~0) with the
    configured noise std; the imitation presets' tanh-Gaussian is Brax's plain MLP. Their
    networks initialise in one compiled program each (Brax's eager init compiled ~30 small
    ones, 2.9 s on an H200); the grasp preset's normal mean init keeps Brax's eager one. The
    values are Brax's, and Brax's checkpoints record the same settings."""
    import functools

    import jax
    from brax.training import checkpoint
    from brax.training.acme import running_statistics
    from brax.training.agents.ppo import networks as ppo_networks
    from conftest import xla_compiles

    from moim.train.policy_io import network_factory

    net = default_config(preset, "gpu").ppo.network
    obs_size, act = 40, 7
    factory = network_factory(net)
    brax_factory = functools.partial(ppo_networks.make_ppo_networks, **factory.keywords)
    assert checkpoint.network_config(obs_size, act, True, factory) == checkpoint.network_config(
        obs_size, act, True, brax_factory
    )
    made = [
        f(obs_size, act, preprocess_observations_fn=running_statistics.normalize)
        for f in (factory, brax_factory)
    ]
    key = jax.random.PRNGKey(3)
    with xla_compiles() as compiles:
        inits = [(made[0].policy_network.init(key), made[0].value_network.init(key))]
    if preset != "grasp":
        assert len(compiles) == 2  # one program per network
    inits.append((made[1].policy_network.init(key), made[1].value_network.init(key)))
    for a, b in zip(*(jax.tree_util.tree_leaves(i) for i in inits), strict=True):
        np.testing.assert_array_equal(a, b)
    nets = made[0]
    params = nets.policy_network.init(jax.random.PRNGKey(0))
    norm = running_statistics.init_state(jax.ShapeDtypeStruct((obs_size,), np.float32))
    obs = jax.random.normal(jax.random.PRNGKey(1), (64, obs_size))
    out = nets.policy_network.apply(norm, params, obs)
    if net.distribution == "normal":
        mean, std = out
        assert float(np.abs(mean).max()) < mean_below and float(np.abs(mean).mean()) < 0.01
        assert np.all((std > std_range[0]) & (std < std_range[1]))
    else:
        assert out.shape == (64, 2 * act)  # loc and raw scale from one MLP
    with pytest.raises(ConfigError, match="distribution"):
        default_config(preset, "cpu", ["ppo.network.distribution=beta"])


def test_segment_plan_covers_the_budget_in_whole_updates():
    cfg = default_config("improved", "cpu", TINY)
    per = steps_per_update(cfg)
    assert per == 8 * 4 * 8
    plan = segment_plan(cfg)
    assert plan == [1024, 1024] and all(s % per == 0 for s in plan)
    cfg = default_config("improved", "cpu", [*TINY, "ppo.num_timesteps=2500"])
    assert sum(segment_plan(cfg)) >= 2500 and all(s % per == 0 for s in segment_plan(cfg))


def test_late_learning_rate_starts_at_the_first_segment_past_its_step():
    from moim.train.config import segment_learning_rate

    cfg = default_config("improved", "cpu")
    assert segment_learning_rate(cfg.ppo, 3_000_000) == cfg.ppo.learning_rate  # none by default
    late = default_config(
        "improved",
        "cpu",
        ["ppo.num_timesteps=4e6", "ppo.late_learning_rate=1e-4", "ppo.late_learning_rate_from=2e6"],
    )
    starts = [int(s) for s in np.cumsum([0, *segment_plan(late)[:-1]])]
    assert starts[3:5] == [1_536_000, 2_048_000]  # 512,000 env steps a segment
    rates = [segment_learning_rate(late.ppo, s) for s in starts]
    assert rates == [3e-4] * 4 + [1e-4] * 4
    # a config written before the key trains at ppo.learning_rate throughout
    old = default_config("improved", "cpu")
    del old.ppo["late_learning_rate"]
    assert segment_learning_rate(old.ppo, 10**9) == old.ppo.learning_rate
    with pytest.raises(ConfigError, match="ppo.late_learning_rate must be >= 0"):
        default_config("improved", "cpu", ["ppo.late_learning_rate=-1e-4"])
    with pytest.raises(ConfigError, match="ppo.late_learning_rate_from must be >= 0"):
        default_config("improved", "cpu", ["ppo.late_learning_rate_from=-1"])


def test_load_policy_rejects_non_policy_folders(tmp_path):
    with pytest.raises(InputError, match="policy.json is missing"):
        load_policy(tmp_path)
    for name in ("policy.json", "config.json"):
        (tmp_path / name).write_text("{}")
    (tmp_path / "policy.msgpack").write_bytes(b"")
    with pytest.raises(InputError, match="expected moim.policy"):
        load_policy(tmp_path)


def test_resume_changes_only_the_runs_length_and_checks_before_writing(tmp_path):
    from moim.train.trainer import train

    cfg = default_config("improved", "cpu", TINY)
    run = tmp_path / "run"
    (run / "checkpoints" / f"{1024:012d}").mkdir(parents=True)
    (run / "checkpoints" / f"{1024:012d}" / "ppo_network_config.json").write_text("{}")
    (run / "config.json").write_text(cfg.to_json())
    (run / "references.json").write_text('["<sinusoid>"]')
    other = replace(_reference(), source="other.npz")
    with pytest.raises(InputError, match="trained on <sinusoid>; resume it with the same"):
        train(cfg, [other], run, progress=False, resume=True)
    changed = default_config("improved", "cpu", [*TINY, "ppo.learning_rate=0.001"])
    with pytest.raises(ConfigError, match="differs in ppo.learning_rate"):
        train(changed, [_reference()], run, progress=False, resume=True)
    # 1024 ends a segment of the run; a plan of 1536 + ... steps per segment has no end there
    odd = default_config(
        "improved", "cpu", [*TINY, "train.checkpoint_every=1536", "ppo.num_timesteps=4096"]
    )
    with pytest.raises(ConfigError, match="differs in train.checkpoint_every"):
        train(odd, [_reference()], run, progress=False, resume=True)
    short = default_config("improved", "cpu", [*TINY, "ppo.num_timesteps=1536"])
    (run / "config.json").write_text(short.to_json())
    (run / "checkpoints" / f"{1536:012d}").mkdir()
    (run / "checkpoints" / f"{1536:012d}" / "ppo_network_config.json").write_text("{}")
    # a longer plan continues from the last segment end both plans share (1024: the run's last
    # segment, 1024-1536, is trained again); that checkpoint is checked before anything is
    # written, so the run's config stays as it was
    longer = default_config("improved", "cpu", [*TINY, "ppo.num_timesteps=4096"])
    with pytest.raises(InputError, match=f"{1024:012d}: cannot restore the checkpoint"):
        train(longer, [_reference()], run, progress=False, resume=True)
    assert json.loads((run / "config.json").read_text())["ppo"]["num_timesteps"] == 1536


def test_train_cli_resume_errors_name_the_run_folder(tmp_path, capsys):
    from moim.cli import main

    assert main(["train", "--resume"]) != 0
    assert "--resume needs --out" in capsys.readouterr().err
    assert main(["train", "--resume", "--out", str(tmp_path)]) != 0
    err = capsys.readouterr().err
    assert str(tmp_path / "config.json") in err and "nothing to resume" in err
    (tmp_path / "config.json").write_text("{")
    assert main(["train", "--resume", "--config", "grasp", "--out", str(tmp_path)]) != 0
    assert "drop --config" in capsys.readouterr().err


def test_train_warns_when_the_final_evaluation_finds_chatter():
    """final.json rows (policy jerk beside the reference's) -> the train CLI's warning line."""
    from moim.train.cli import chatter_line

    def row(name, jerk, ref_jerk=20.0):
        return {
            "reference": f"refs/{name}.npz",
            "policy": {"jerk_rms_rad_s3": jerk, "ref_jerk_rms_rad_s3": ref_jerk},
        }

    assert chatter_line([row("a", 30.0), row("b", 99.0)]) is None  # under 5x the reference
    assert chatter_line([{"reference": "old", "policy": {"ee_error_m": 0.01}}]) is None
    assert chatter_line([row("still", 0.0, ref_jerk=0.0)]) is None  # a held pose: no ratio
    line = chatter_line([row("a", 30.0), row("b", 150.0), row("c", 400.0), row("d", 1e-3, 0.0)])
    assert line is not None and "chatter on 2 of 4 references" in line
    assert "c.npz: 400 vs 20.0 rad/s^3" in line  # the worst one


def test_segments_hold_whole_updates_per_evaluation():
    """Brax trains equal epochs between evaluations, each rounded up to whole PPO updates:
    a segment of 49 updates with 10 evaluations trained 50 (1,024,000 env steps where the
    run counted 1,003,520, and metrics.jsonl's steps went back at the next segment)."""
    from moim.train.trainer import segment_evals, segment_plan

    grasp = default_config(
        "grasp",
        "cpu",
        [
            "train.checkpoint_every=1000000",
            "train.evals_per_segment=10",
            "ppo.num_timesteps=3000000",
        ],
    )
    assert segment_plan(grasp) == [1_024_000, 1_024_000, 962_560]  # 20,480 per update
    # the short last segment (47 updates, a prime) is evaluated at its end only
    assert [segment_evals(n, 10) for n in (50, 50, 47)] == [11, 11, 1]
    assert segment_evals(49, 10) == 8  # 7 x 7: 7 evaluations and Brax's start one
    assert segment_evals(31, 5) == 1 and segment_evals(27, 5) == 4 and segment_evals(1, 5) == 1
    one = default_config("improved", "cpu", ["train.evals_per_segment=1"])
    assert sum(segment_plan(one)) >= one.ppo.num_timesteps
    assert segment_plan(one)[0] == 512_000  # the CPU default as before: 25 updates of 20,480


def test_progress_bar_moves_at_each_evaluation_and_at_epochs_waiting_for_theirs(tmp_path, capsys):
    """The GPU defaults log no training rows (train.log_every=0): the bar must move at each
    evaluation, not only at segment ends, and at an epoch whose evaluation still compiles
    (no row yet; it comes with the evaluation)."""
    from moim.train.run_log import RunLogger

    log = RunLogger(tmp_path, total_steps=2048, start_step=0, reward_names=("ee_pos",))

    def evaluation(ee_sum):
        return {"eval/episode_ee_error_m": ee_sum, "eval/avg_episode_length": 10.0}

    log.progress_fn(0, evaluation(1.0))
    log.epoch_end(512, {"training/sps": 1234.0})
    shown = capsys.readouterr().err
    assert "512/2.05k" in shown.rsplit("\r", 1)[-1] and "eval=compiling, sps=1234" in shown
    assert len((tmp_path / "metrics.jsonl").read_text().splitlines()) == 1
    log.progress_fn(512, evaluation(0.5))  # the waiting evaluation: its row, the bar stays
    log.begin_segment(1024)
    log.progress_fn(512, evaluation(0.2))  # the second segment's first evaluation
    last = capsys.readouterr().err.rsplit("\r", 1)[-1]
    assert "1.54k/2.05k" in last and "ee_cm=2.0" in last
    log.close()
    rows = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["steps"] for r in rows] == [0, 512, 1536]


@pytest.mark.slow
def test_tiny_ppo_run_saves_reloads_and_resumes_exactly(tmp_path, caplog):
    import logging

    import jax

    from moim import compat
    from moim.train.trainer import train

    compat.install()
    caplog.set_level(logging.DEBUG, logger="jax._src.compiler")
    two_evals = [*TINY, "train.evals_per_segment=2"]  # segments of 4 updates: 2 evaluations
    cfg = default_config("improved", "cpu", two_evals)
    refs = [_reference()]
    full = train(cfg, refs, tmp_path / "full", progress=False)
    assert full.env_steps == 2048
    # a "killed" run: one segment, then resumed
    part = train(cfg, refs, tmp_path / "part", progress=False, max_segments=1)
    assert part.env_steps == 1024 and not (tmp_path / "part" / "policy.msgpack").exists()
    with pytest.raises(InputError, match="already exists"):
        train(cfg, refs, tmp_path / "part", progress=False)
    # resumed as a run of 1024 steps (done: only its policy), then lengthened to 2048
    short = default_config("improved", "cpu", [*two_evals, "ppo.num_timesteps=1024"])
    assert train(short, refs, tmp_path / "part", progress=False, resume=True).env_steps == 1024
    assert (tmp_path / "part" / "policy.msgpack").exists()
    # its second segment evaluated by Brax itself (train.overlap_eval_compile=false), the
    # first by moim beside the training step's compile: the metrics must not tell them apart
    brax_evals = default_config("improved", "cpu", [*two_evals, "train.overlap_eval_compile=false"])
    resumed = train(brax_evals, refs, tmp_path / "part", progress=False, resume=True)
    assert resumed.env_steps == 2048
    a = (tmp_path / "full" / "policy.msgpack").read_bytes()
    b = (tmp_path / "part" / "policy.msgpack").read_bytes()
    assert a == b  # identical parameters after resume
    saved = json.loads((tmp_path / "part" / "config.json").read_text())
    assert saved["ppo"]["num_timesteps"] == 2048
    lines = [json.loads(x) for x in (tmp_path / "full" / "metrics.jsonl").read_text().splitlines()]
    # Brax's evaluation at the start of the second segment repeats the first one's last
    # (same parameters) and is not logged again
    assert [x["steps"] for x in lines] == [0, 512, 1024, 1536, 2048]
    part_lines = (tmp_path / "part" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["steps"] for x in part_lines] == [0, 512, 1024, 1536, 2048]
    for a_row, b_row in zip(lines, map(json.loads, part_lines), strict=True):
        assert (a_row["ee_error_m"], a_row["reward"]) == (b_row["ee_error_m"], b_row["reward"])
    # training wall time to each checkpoint, summed over the calls (here two)
    walls = json.loads((tmp_path / "part" / "wall_times.json").read_text())
    assert set(walls) == {"1024", "2048"} and 0 < walls["1024"] < walls["2048"]
    # metrics.jsonl's wall_time_s counts the same way: the resumed row continues the first
    part_rows = [json.loads(x) for x in part_lines]
    assert walls["1024"] <= part_rows[3]["wall_time_s"] <= walls["2048"] + 1.0
    assert all("ee_error_m" in x and "joint_pos" in x["reward"] for x in lines)
    assert list((tmp_path / "full" / "tb").iterdir())
    policy, run_cfg = load_policy(tmp_path / "full")
    obs = np.zeros(
        int(json.loads((tmp_path / "full" / "policy.json").read_text())["observation_size"]),
        np.float32,
    )
    act = np.asarray(policy(obs, jax.random.PRNGKey(0)))
    assert act.shape == (7,) and np.all(np.abs(act) <= 1)
    assert run_cfg.env.preset == "improved"
    # train.log_every=0: no program of the runs is refused by the persistent compilation
    # cache, so segments, resumes and later runs reuse the training step's compile
    assert not [r for r in caplog.records if "uses host callbacks" in r.getMessage()]


@pytest.mark.slow
def test_time_limit_stops_at_the_first_evaluation_past_it_and_keeps_its_policy(tmp_path, caplog):
    import logging

    from moim import compat
    from moim.train.trainer import train

    compat.install()
    with pytest.raises(ConfigError, match="time_limit_s"):
        default_config("improved", "cpu", ["train.time_limit_s=-1"])
    # one segment of 2048 steps with evaluations at 0, 1024, 2048; a limit any step exceeds
    cfg = default_config(
        "improved",
        "cpu",
        [
            *TINY,
            "train.checkpoint_every=2048",
            "train.evals_per_segment=2",
            "train.time_limit_s=0.001",
            "train.log_every=512",  # training metrics between evaluations (CPU default)
        ],
    )
    caplog.set_level(logging.DEBUG, logger="jax._src.compiler")
    result = train(cfg, [_reference()], tmp_path / "run", progress=False)
    # Brax reports them from a host callback in the training step, which XLA's persistent
    # cache does not keep (the reason the GPU default has train.log_every=0)
    assert [r for r in caplog.records if "uses host callbacks" in r.getMessage()]
    assert result.stopped == "time_limit" and result.env_steps == 1024
    assert (tmp_path / "run" / "checkpoints" / f"{1024:012d}").is_dir()
    lines = (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(x)["steps"] for x in lines] == [0, 1024]  # the starting policy + one
    policy, _ = load_policy(tmp_path / "run")
    assert policy is not None


@pytest.mark.slow
def test_late_learning_rate_reaches_the_late_segments_training(tmp_path, capsys):
    """A late rate of 1e-12 from the second segment on: that segment still updates the
    observation normaliser but leaves the policy's weights where the first left them."""
    import jax
    from brax.training.agents.ppo import checkpoint as ppo_checkpoint

    from moim import compat
    from moim.train.trainer import train

    compat.install()
    cfg = default_config(
        "improved", "cpu", [*TINY, "ppo.late_learning_rate=1e-12", "ppo.late_learning_rate_from=1"]
    )
    train(cfg, [_reference()], tmp_path / "run", progress=False)
    assert "learning rate 1e-12 from 1,024 env steps" in capsys.readouterr().out
    first, second = (
        ppo_checkpoint.load(tmp_path / "run" / "checkpoints" / f"{n:012d}") for n in (1024, 2048)
    )
    moved = [
        float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
        for a, b in zip(jax.tree.leaves(first[1]), jax.tree.leaves(second[1]), strict=True)
    ]
    assert max(moved) < 1e-9  # the policy: Adam steps of ~1e-12
    assert int(second[0].count) > int(first[0].count)  # the normaliser saw the second segment
    # benchmarks/checkpoint_policy.py: a checkpoint as a policy folder; the last one is the
    # run's own policy, the first one another
    spec = importlib.util.spec_from_file_location(
        "checkpoint_policy", Path(__file__).parents[1] / "benchmarks" / "checkpoint_policy.py"
    )
    assert spec is not None and spec.loader is not None
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    final = (tmp_path / "run" / "policy.msgpack").read_bytes()
    for n in (1024, 2048):
        tool.write_checkpoint_policy(tmp_path / "run", n, tmp_path / f"at_{n}")
        assert ((tmp_path / f"at_{n}" / "policy.msgpack").read_bytes() == final) == (n == 2048)
        assert json.loads((tmp_path / f"at_{n}" / "policy.json").read_text())["env_steps"] == n
    load_policy(tmp_path / "at_1024")
    with pytest.raises(
        InputError, match="no complete checkpoint at 1,000 env steps; there are: 1024, 2048$"
    ):
        tool.write_checkpoint_policy(tmp_path / "run", 1000, tmp_path / "at_1000")
    assert not (tmp_path / "at_1000").exists()


_TWO_DEVICES = """
import json, sys
from moim.train.runtime import configure, enable_compile_cache
configure("cpu")
enable_compile_cache({cache!r})  # the suite's: its second segment reuses the first's programs
import jax
from moim import compat
from moim.train.config import default_config
from moim.train.trainer import train
sys.path.insert(0, {tests!r})
from test_train import TINY, _reference
compat.install()
assert jax.local_device_count() == 2, jax.devices()
cfg = default_config("improved", "cpu", TINY)
train(cfg, [_reference()], {out!r}, progress=False)
print(json.dumps({{"devices": jax.local_device_count()}}))
"""


@pytest.mark.slow
def test_training_spreads_over_two_host_devices_and_loads_on_one(tmp_path, pytestconfig):
    """The multi-device path (Brax pmaps over local devices) on 2 CPU host devices; the
    policy it saves loads and acts in a 1-device process (this one)."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    import jax

    env = dict(os.environ)
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=2"
    code = _TWO_DEVICES.format(
        tests=str(Path(__file__).parent),
        out=str(tmp_path / "run"),
        cache=pytestconfig.moim_jax_cache,
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=900
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == {"devices": 2}
    assert jax.local_device_count() == 1
    policy, _ = load_policy(tmp_path / "run")
    size = json.loads((tmp_path / "run" / "policy.json").read_text())["observation_size"]
    act = np.asarray(policy(np.zeros(int(size), np.float32), jax.random.PRNGKey(0)))
    assert act.shape == (7,) and np.all(np.isfinite(act))


@pytest.mark.parametrize("preset", ["improved", "study"])
def test_each_imitation_preset_trains_on_its_bundled_reference_without_overrides(preset):
    from moim.train.cli import default_references
    from moim.train.tasks import make_env

    refs, extra = default_references(preset)
    cfg = default_config(preset, "cpu", extra)
    env = make_env(cfg.env, refs)  # the reference's dt must be the preset's control period
    assert env.observation_size > 0
