"""The eval command on a real (untrained) policy folder in the MJX env, and bad policies."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from moim.eval import cli
from moim.motion.reference import ReferenceMotion
from moim.paths import REPO_ROOT, SAMPLES_DIR
from moim.robots import get_robot
from moim.robots.kinematics import Kinematics
from moim.sources.study_reference import load_study_reference

SAMPLE = SAMPLES_DIR / "seed" / "sample_video_reference_qpos6.npz"


def _policy_folder(folder: Path) -> Path:
    """An untrained policy (initial network parameters) saved the way training saves one."""
    from moim.envs.imitation import make_env
    from moim.train.config import default_config
    from moim.train.policy_io import save_untrained_policy

    cfg = default_config("improved", "cpu")
    return save_untrained_policy(folder, cfg, make_env(cfg.env, [_short_reference(0.02, 20)]))


def _short_reference(dt: float, rows: int) -> ReferenceMotion:
    """The start of the study's sample, re-timed at ``dt`` (a real arm motion)."""
    ref = load_study_reference(SAMPLE)
    t = np.arange(rows) * dt
    q = np.stack([np.interp(t, np.arange(ref.num_frames) * ref.dt, c) for c in ref.qpos.T], 1)
    spec = get_robot("iiwa14")
    return ReferenceMotion(
        robot="iiwa14",
        joint_names=spec.joints,
        dt=dt,
        qpos=q,
        site_names=spec.site_names,
        site_pos=Kinematics(spec).sites(q),
        human_points=np.full((rows, 4, 3), np.nan),
        mode="imported",
        source=str(SAMPLE),
        source_time=t,
    )


@pytest.fixture(scope="module")
def policy(tmp_path_factory):
    return _policy_folder(tmp_path_factory.mktemp("policy") / "untrained")


def test_corrupt_checkpoint(policy, tmp_path, monkeypatch, capsys):
    broken = tmp_path / "broken"
    broken.mkdir()
    for f in policy.iterdir():
        (broken / f.name).write_bytes(f.read_bytes())
    (broken / "policy.msgpack").write_bytes(b"\x00garbage")
    monkeypatch.setenv("MUJOCO_GL", "egl")
    out = tmp_path / "out"
    assert cli.main(["--run", str(broken), "--out", str(out), "--no-video"]) == 2
    assert "policy.msgpack: cannot restore parameters" in capsys.readouterr().err
    (broken / "policy.msgpack").unlink()
    assert cli.main(["--run", str(broken), "--out", str(out), "--no-video"]) == 2
    assert "policy.msgpack is missing" in capsys.readouterr().err
    assert not out.exists()


def test_reference_dt_differs_from_the_policy(policy, tmp_path, monkeypatch, capsys):
    """The study's sample is at 1/12 s; the improved policy controls at 0.02 s."""
    monkeypatch.setenv("MUJOCO_GL", "egl")
    out = tmp_path / "out"
    assert (
        cli.main(
            ["--run", str(policy), "--reference", str(SAMPLE), "--out", str(out), "--no-video"]
        )
        == 2
    )
    err = capsys.readouterr().err
    assert "reference dt 0.0833333 s differs from the env control dt 0.02 s" in err
    assert not out.exists()


@pytest.mark.slow
def test_eval_of_a_policy_against_pd_replay(policy, tmp_path):
    """Real MJX rollouts of the policy and of PD replay; an untrained policy must lose."""
    ref_path = _short_reference(0.02, 60).save(tmp_path / "short.npz")
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-m",
        "moim.eval",
        "--run",
        str(policy),
        "--reference",
        str(ref_path),
        "--out",
        str(out),
        "--video-seconds",
        "0.5",
    ]
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO_ROOT, timeout=600)
    assert res.returncode == 0, res.stderr
    report = json.loads((out / "metrics.json").read_text())
    pol, rep = (report["controllers"][c]["per_reference"]["short"] for c in ("policy", "pd_replay"))
    assert pol["frames"] == rep["frames"] >= 58
    assert rep["delta_end_eff_m"] < 0.03  # the servos follow the reference closely
    assert abs(rep["lag_s"]) < 0.3
    assert report["comparisons"]["pd_replay"]["overall"]["beats"] is False
    assert "learned nothing useful" in res.stdout
    for c in ("policy", "pd_replay"):
        assert (out / "rollouts" / c / "short.npz").stat().st_size > 0
    assert report["artifacts"]["video"]["status"] == "written"
    assert (out / "videos" / "short.mp4").stat().st_size > 1000


def test_shipped_policies_load_and_the_tracking_one_is_the_default():
    import jax

    from moim.paths import POLICIES_DIR
    from moim.train.policy_io import load_policy

    assert cli.default_policy() == POLICIES_DIR / "iiwa14_improved_general"
    assert cli.run_task(cli.default_policy()) == "imitate"
    grasp = POLICIES_DIR / "iiwa14_gripper_grasp_box_lift"
    assert cli.run_task(grasp) == "grasp"
    policy, cfg = load_policy(grasp)
    assert cfg.env.robot == "iiwa14_gripper" and cfg.ppo.network.distribution == "normal"
    size = json.loads((grasp / "policy.json").read_text())["observation_size"]
    act = np.asarray(policy(np.zeros(size, np.float32), jax.random.PRNGKey(0)))
    assert act.shape == (json.loads((grasp / "policy.json").read_text())["action_size"],)
    assert np.all(np.isfinite(act))
