"""Plots, video and the eval command line on real rollouts; bad input gets clear errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from moim.eval import cli, plots
from moim.eval.kinematic import kinematic_rollout
from moim.io import save_npz
from moim.motion.rollout import Rollout
from moim.paths import REPO_ROOT, SAMPLES_DIR
from moim.sources.study_reference import load_study_reference

SAMPLE = SAMPLES_DIR / "seed" / "sample_video_reference_qpos6.npz"
VIDEO = SAMPLES_DIR / "videos" / "slp_pose_test_video.mp4"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def ref():
    return load_study_reference(SAMPLE)


@pytest.fixture(scope="module")
def rollouts(ref):
    """A lagging 'policy' and a noisy 'PD replay' over the first 3 s of the sample."""
    q = ref.qpos[:36]
    late = np.concatenate([q[:1].repeat(6, axis=0), q[:-6]])  # 0.5 s late
    noisy = q + np.random.default_rng(0).normal(scale=0.01, size=q.shape)
    return {"policy": kinematic_rollout(ref, late), "pd_replay": kinematic_rollout(ref, noisy)}


@pytest.fixture
def saved(rollouts, tmp_path):
    paths = {}
    for name, r in rollouts.items():
        paths[name] = r.save(tmp_path / f"{name}.npz")
    return paths


def _is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == PNG and path.stat().st_size > 5000


def test_plots_are_written(rollouts, tmp_path):
    for fn, name in (
        (plots.deviation_curves, "dev"),
        (plots.joint_differences, "joints"),
        (plots.link_differences, "links"),
        (plots.ee_path_3d, "ee"),
    ):
        out = fn(rollouts, tmp_path / f"{name}.png")
        assert _is_png(out), name
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "dev.png",
        "ee.png",
        "joints.png",
        "links.png",
    ]  # no temporary files left


def test_learning_curve_tolerates_missing_keys(tmp_path):
    # the study's own training log (CSV: episode, timestep, reward)
    assert _is_png(
        plots.learning_curve(SAMPLES_DIR / "seed" / "training_log_run1.csv", tmp_path / "study.png")
    )
    log = tmp_path / "metrics.jsonl"
    log.write_text(
        "\n".join(
            json.dumps(r)
            for r in [
                {"num_steps": 0, "eval/episode_reward": -5.0},
                {"num_steps": 1000, "eval/episode_reward": -3.0, "eval/ee_error_m": 0.2},
                {"num_steps": 2000},  # a record with nothing to plot
            ]
        )
        + "\n"
    )
    assert _is_png(plots.learning_curve(log, tmp_path / "lc.png"))
    log.write_text('{"num_steps": 1}\nnot json\n')
    with pytest.raises(plots.InputError, match="line 2"):
        plots.learning_curve(log, tmp_path / "bad.png")
    assert not (tmp_path / "bad.png").exists()


def test_eval_cli_writes_metrics_plots_and_video(saved, tmp_path):
    """The real command in a fresh process (MUJOCO_GL=egl set by main), video included."""
    out = tmp_path / "out"
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    cmd = [
        sys.executable,
        "-m",
        "moim.eval",
        "--rollout",
        f"policy={saved['policy']}",
        "--rollout",
        f"pd_replay={saved['pd_replay']}",
        "--reference",
        str(SAMPLE),
        "--out",
        str(out),
        "--source-video",
        str(VIDEO),
    ]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO_ROOT, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "does NOT beat pd_replay" in res.stdout
    report = json.loads((out / "metrics.json").read_text())
    assert report["format"] == "moim.eval_report"
    ov = report["controllers"]["policy"]["overall"]
    assert ov["lag_s"] == pytest.approx(0.5, abs=0.03)
    assert set(report["controllers"]) == {"policy", "pd_replay"}
    assert report["comparisons"]["pd_replay"]["overall"]["beats"] is False
    assert all(_is_png(out / p) for p in report["artifacts"]["plots"])
    video = report["artifacts"]["video"]
    assert video["status"] == "written", video
    (info,) = video["videos"].values()
    mp4 = out / info["path"]
    assert mp4.stat().st_size > 10_000 and info["frames"] == 36 and info["fps"] == 12.0
    import cv2

    cap = cv2.VideoCapture(str(mp4))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 36
    ok, frame = cap.read()
    assert ok and frame.shape[0] == 480 and frame.shape[1] > 640  # source video beside it
    assert frame.std() > 10  # not a blank frame


# ---- bad input: clear errors, nothing written ---------------------------------------------


def _main(argv, monkeypatch) -> int:
    monkeypatch.setenv("MUJOCO_GL", "egl")
    return cli.main(argv)


def test_missing_policy_dir(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    assert _main(["--run", str(tmp_path / "nope"), "--out", str(out)], monkeypatch) == 2
    assert "nope: policy or run folder does not exist" in capsys.readouterr().err
    assert not out.exists()


def test_corrupt_rollout_file(saved, tmp_path, monkeypatch, capsys):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 not a zip")
    out = tmp_path / "out"
    argv = [
        "--rollout",
        f"policy={saved['policy']}",
        "--rollout",
        f"pd_replay={bad}",
        "--out",
        str(out),
        "--no-video",
    ]
    assert _main(argv, monkeypatch) == 2
    assert "bad.npz: not a readable .npz" in capsys.readouterr().err
    assert not out.exists()


def test_controllers_at_other_control_rates_are_compared(rollouts, tmp_path, monkeypatch):
    """A baseline at another control period is compared in time units, dt per controller."""
    r = rollouts["pd_replay"]
    other = Rollout(**{**vars(r), "dt": 0.02})
    paths = [rollouts["policy"].save(tmp_path / "a.npz"), other.save(tmp_path / "b.npz")]
    out = tmp_path / "out"
    argv = [
        "--rollout",
        f"policy={paths[0]}",
        "--rollout",
        f"study_run={paths[1]}",
        "--out",
        str(out),
        "--no-video",
    ]
    assert _main(argv, monkeypatch) == 0
    report = json.loads((out / "metrics.json").read_text())
    per = {c: v["overall"] for c, v in report["controllers"].items()}
    assert per["policy"]["dt_s"] == pytest.approx(1 / 12) and per["study_run"]["dt_s"] == 0.02
    assert "study_run" in report["comparisons"]


def test_a_reused_out_folder_keeps_no_stale_outputs(saved, tmp_path, monkeypatch, capsys):
    """Plots of a reference no longer evaluated are removed with the earlier evaluation; the
    user's own files, and rollouts this evaluation reads from the folder, stay."""
    out = tmp_path / "out"
    (out / "rollouts" / "policy").mkdir(parents=True)
    mine = saved["policy"].rename(out / "rollouts" / "policy" / "policy.npz")
    argv = ["--rollout", f"policy={mine}", "--out", str(out), "--no-video"]
    assert _main(argv, monkeypatch) == 0
    (out / "plots" / "old_reference").mkdir()
    (out / "plots" / "old_reference" / "joints.png").write_bytes(PNG)
    (out / "notes.txt").write_text("mine")
    assert _main(argv, monkeypatch) == 0
    assert "replacing the earlier evaluation" in capsys.readouterr().err
    assert not (out / "plots" / "old_reference").exists() and (out / "notes.txt").exists()
    assert mine.exists() and json.loads((out / "metrics.json").read_text())["artifacts"]
    # a folder without an evaluation's metrics.json is not cleared
    other = tmp_path / "other"
    (other / "plots" / "keep").mkdir(parents=True)
    argv = ["--rollout", f"policy={mine}", "--out", str(other), "--no-video"]
    assert _main(argv, monkeypatch) == 0
    assert (other / "plots" / "keep").is_dir()


def test_reference_for_another_robot(ref, saved, tmp_path, monkeypatch, capsys):
    ref.robot = "panda"  # module fixture: restore below
    try:
        path = ref.save(tmp_path / "panda_ref.npz")
    finally:
        ref.robot = "iiwa14"
    out = tmp_path / "out"
    argv = ["--rollout", str(saved["policy"]), "--reference", str(path), "--out", str(out)]
    assert _main(argv, monkeypatch) == 2
    assert "reference is for robot 'panda', not 'iiwa14'" in capsys.readouterr().err
    assert not out.exists()


def test_empty_references(tmp_path):
    study = save_npz(tmp_path / "empty_study.npz", {"qpos": np.zeros((0, 6))})
    with pytest.raises(cli.InputError, match=r"empty_study.npz.*expected \(T, 6\) with T >= 2"):
        cli.load_reference(study, "iiwa14")
    joints = [f"joint{i}" for i in range(1, 8)]
    moim_ref = save_npz(
        tmp_path / "empty_ref.npz",
        {
            "format": "moim.reference_motion",
            "version": 1,
            "robot": "iiwa14",
            "joint_names": np.array(joints),
            "dt": 0.02,
            "qpos": np.zeros((0, 7)),
            "qvel": np.zeros((0, 7)),
            "site_names": np.array(["shoulder", "elbow", "wrist", "ee"]),
            "site_pos": np.zeros((0, 4, 3)),
            "human_points": np.zeros((0, 4, 3)),
            "source_time": np.zeros(0),
            "mode": "improved",
            "source": "x",
            "settings": "{}",
            "quality": "{}",
        },
    )
    with pytest.raises(cli.InputError, match="empty_ref.npz: reference needs at least 2 frames"):
        cli.load_reference(moim_ref, "iiwa14")
    with pytest.raises(cli.InputError, match="not a reference motion"):
        cli.load_reference(save_npz(tmp_path / "x.npz", {"a": np.zeros(3)}), "iiwa14")


def test_bad_options():
    with pytest.raises(cli.ConfigError, match="unknown baseline 'pd'"):
        cli.parse_baselines("replay,pd")
    assert cli.parse_baselines("replay,study_run=runs/x") == {
        "pd_replay": None,
        "study_run": Path("runs/x"),
    }
    for text in (",", "replay,", " , replay"):  # read as no or fewer baselines before
        with pytest.raises(cli.ConfigError, match="has an empty item"):
            cli.parse_baselines(text)
    with pytest.raises(cli.ConfigError, match="'none' cannot be combined"):
        cli.parse_baselines("none,replay")
    assert cli.parse_baselines("none") == {}
    with pytest.raises(cli.ConfigError, match="success_ee_m"):
        cli.parse_thresholds(["success_ee=0.1"])
    assert cli.parse_thresholds(["success_ee_m=0.03"]).success_ee_m == 0.03


def test_video_skipped_without_gl(saved, tmp_path):
    """With rendering disabled, metrics and plots are still written and the skip is stated."""
    out = tmp_path / "out"
    env = {**os.environ, "MUJOCO_GL": "disable"}
    cmd = [sys.executable, "-m", "moim.eval", "--rollout", str(saved["policy"]), "--out", str(out)]
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=REPO_ROOT, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "video skipped: offscreen rendering unavailable" in res.stderr
    report = json.loads((out / "metrics.json").read_text())
    assert report["artifacts"]["video"]["status"] == "skipped"
    assert len(report["artifacts"]["plots"]) == 4 and not (out / "videos").exists()


def test_bad_video_options_fail_before_writing(saved, tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    base = ["--rollout", str(saved["policy"]), "--out", str(out)]
    assert _main([*base, "--source-video", str(tmp_path / "none.mp4")], monkeypatch) == 2
    assert "none.mp4: source video does not exist" in capsys.readouterr().err
    assert _main([*base, "--source-video", str(VIDEO)], monkeypatch) == 2
    assert "needs exactly one --reference" in capsys.readouterr().err
    assert _main([*base, "--video-size", "big"], monkeypatch) == 2
    assert "--video-size must look like 640x480" in capsys.readouterr().err
    assert not out.exists()


def test_protocol_prepare_retargets_the_motions_named_once(tmp_path):
    """``prepare(dir, names)`` makes the references of the motions named (improved
    retargeting), only those, and reuses them afterwards."""
    from moim.eval import protocol
    from moim.motion.reference import ReferenceMotion
    from moim.retarget import retarget
    from moim.sources import load_motion

    made = protocol.prepare(tmp_path, ["deepmimic_walk"])
    assert list(made) == ["deepmimic_walk"]
    assert [p.name for p in tmp_path.iterdir()] == ["deepmimic_walk.npz"]
    ref = ReferenceMotion.load(made["deepmimic_walk"])
    src = protocol.UNSEEN["deepmimic_walk"]
    np.testing.assert_array_equal(ref.qpos, retarget(load_motion(src), mode="improved").qpos)
    stamp = made["deepmimic_walk"].stat().st_mtime_ns
    assert protocol.prepare(tmp_path, ["deepmimic_walk"]) == made
    assert made["deepmimic_walk"].stat().st_mtime_ns == stamp  # reused, not made again


def test_protocol_training_sets_never_hold_an_unseen_motion():
    """Every training set of the protocol is disjoint from its unseen motions, by name and by
    file content (a copied clip under a new name would still be an unseen motion trained on);
    ``eight`` holds ``three`` and ``fourteen`` holds ``eight``."""
    import hashlib

    from moim.eval import protocol

    def digest(path):
        return hashlib.sha256(path.read_bytes()).hexdigest()

    unseen = {digest(p) for p in protocol.UNSEEN.values()}
    assert list(protocol.TRAIN_SETS["eight"])[:3] == list(protocol.TRAIN_SETS["three"])
    assert list(protocol.TRAIN_SETS["fourteen"])[:8] == list(protocol.TRAIN_SETS["eight"])
    for name, motions in protocol.TRAIN_SETS.items():
        assert not set(motions) & set(protocol.UNSEEN), name
        digests = [digest(p) for p in motions.values()]
        assert len(set(digests)) == len(digests), name  # no motion twice
        assert not set(digests) & unseen, name


def test_generalisation_references_prints_a_sets_files(tmp_path):
    """``benchmarks/generalisation.py references SET`` makes the set's missing reference files,
    keeps those there, and prints them on one line in the protocol's order (what ``make
    generalisation`` trains on)."""
    import shutil
    import subprocess
    import sys

    from moim.eval import protocol
    from moim.paths import REPO_ROOT

    # two already there (retargeting the DeepMimic clips again would only cost time)
    for name in ("deepmimic_dance_a", "deepmimic_dance_b"):
        shutil.copyfile(protocol.SAMPLE_REFERENCE, tmp_path / f"{name}.npz")
    out = subprocess.run(
        [sys.executable, str(REPO_ROOT / "benchmarks" / "generalisation.py"), "references"]
        + ["three", "--dir", str(tmp_path)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    printed = out.strip().splitlines()[-1].split()
    assert printed == [str(tmp_path / f"{n}.npz") for n in protocol.TRAIN_SETS["three"]]
    made = (tmp_path / "sample.npz").read_bytes()
    assert made == protocol.SAMPLE_REFERENCE.read_bytes()
    kept = (tmp_path / "deepmimic_dance_a.npz").read_bytes()
    assert kept == made  # the copy there, not a retargeted dance


def test_eval_reports_the_robot_against_the_person(tmp_path, monkeypatch, capsys):
    """On a reference that stores the person: a perfect replay is exactly as far from the
    person as the reference itself; a late robot is farther, and the summary says both."""
    from moim.motion.reference import ReferenceMotion

    path = SAMPLES_DIR / "seed" / "sample_video_reference_improved.npz"
    ref = ReferenceMotion.load(path)
    q = ref.qpos[:200]
    late = np.concatenate([q[:1].repeat(10, axis=0), q[:-10]])  # 0.2 s late
    files = {}
    for name, qs in (("policy", late), ("pd_replay", q)):
        files[name] = kinematic_rollout(ref, qs, meta={"reference_name": path.stem}).save(
            tmp_path / f"{name}.npz"
        )
    out = tmp_path / "out"
    argv = ["--reference", str(path), "--out", str(out), "--no-video"]
    for name, f in files.items():
        argv += ["--rollout", f"{name}={f}"]
    assert _main(argv, monkeypatch) == 0
    stdout = capsys.readouterr().out
    report = json.loads((out / "metrics.json").read_text())
    exact = report["controllers"]["pd_replay"]["per_reference"][path.stem]["person"]
    wrist = np.linalg.norm(ref.site_pos[:200, 2] - ref.human_points[:200, 3], axis=1)
    assert exact["wrist_error_m"]["mean"] == pytest.approx(wrist.mean(), abs=1e-9)
    assert exact["reference_wrist_error_m"]["mean"] == pytest.approx(wrist.mean(), abs=1e-9)
    slow = (199 * ref.dt) / (ref.source_time[199] - ref.source_time[0])
    assert exact["slowdown"]["overall"] == pytest.approx(slow, rel=1e-6)
    mine = report["controllers"]["policy"]["overall"]["person"]
    assert mine["wrist_error_m"]["mean"] > exact["wrist_error_m"]["mean"] + 0.005
    assert mine["lag_s"] == pytest.approx(0.2, abs=0.03)
    assert "Against the person: the policy keeps its wrist" in stdout
    assert "person.wrist_error_m" in report["definitions"]
