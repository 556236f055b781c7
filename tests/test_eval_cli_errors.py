"""Bad input to ``moim eval``: clear errors before any rollout, and nothing written."""

from __future__ import annotations

import pytest
from conftest import bad_output_dirs

from moim.eval import cli
from moim.eval.kinematic import kinematic_rollout
from moim.paths import POLICIES_DIR, SAMPLES_DIR
from moim.sources.study_reference import load_study_reference

SAMPLE = SAMPLES_DIR / "seed" / "sample_video_reference_qpos6.npz"  # dt 1/12 s
VIDEO = SAMPLES_DIR / "videos" / "slp_pose_test_video.mp4"
GRASP = POLICIES_DIR / "iiwa14_gripper_grasp_box_lift"


@pytest.fixture(scope="module")
def rollout_file(tmp_path_factory):
    ref = load_study_reference(SAMPLE)
    return kinematic_rollout(ref, ref.qpos[:36]).save(
        tmp_path_factory.mktemp("rollouts") / "policy.npz"
    )


def _eval(argv: list[str], monkeypatch, capsys) -> tuple[int, str]:
    monkeypatch.setenv("MUJOCO_GL", "egl")
    rc = cli.main(argv)
    return rc, capsys.readouterr().err


def test_unwritable_out_is_refused_before_any_rollout(rollout_file, tmp_path, monkeypatch, capsys):
    afile, cases = bad_output_dirs(tmp_path)
    for out, words in cases.items():
        for how in (["--rollout", str(rollout_file)], [], ["--run", str(GRASP)]):
            rc, err = _eval([*how, "--out", str(out), "--no-video"], monkeypatch, capsys)
            assert rc == 2 and f"{out}: " in err and words in err, (how, err)
    assert afile.read_text() == "x" and sorted(tmp_path.iterdir()) == [afile]


def test_unreadable_source_video_is_refused_before_any_rollout(
    rollout_file, tmp_path, monkeypatch, capsys
):
    junk = tmp_path / "corrupt.mp4"
    junk.write_bytes(bytes(range(256)) * 20)
    truncated = tmp_path / "truncated.mp4"  # a real video's first 3 kB: opens, no frame
    truncated.write_bytes(VIDEO.read_bytes()[:3000])
    out = tmp_path / "out"
    for video in (junk, truncated):
        argv = ["--rollout", str(rollout_file), "--reference", str(SAMPLE), "--out", str(out)]
        rc, err = _eval([*argv, "--source-video", str(video)], monkeypatch, capsys)
        assert rc == 2 and f"{video}: cannot open the source video" in err
        assert not out.exists()
    # running a policy: refused before its rollouts, too
    argv = ["--reference", str(SAMPLE), "--source-video", str(junk), "--out", str(out)]
    rc, err = _eval(argv, monkeypatch, capsys)
    assert rc == 2 and f"{junk}: cannot open the source video" in err and not out.exists()


@pytest.mark.parametrize("run", [None, GRASP])
def test_dt_mismatch_advises_evals_own_option(run, tmp_path, monkeypatch, capsys):
    """The advice is eval's --resample (eval's --set does not take env keys)."""
    out = tmp_path / "out"
    argv = ["--reference", str(SAMPLE), "--out", str(out), "--no-video"]
    rc, err = _eval([*(["--run", str(run)] if run else []), *argv], monkeypatch, capsys)
    assert rc == 2 and f"{SAMPLE}: reference dt 0.0833333 s differs" in err
    assert "pass --resample" in err and "env.reference.resample" not in err
    assert not out.exists()


def test_unknown_robot_is_refused_with_or_without_rollouts(
    rollout_file, tmp_path, monkeypatch, capsys
):
    out = tmp_path / "out"
    for how in ([], ["--rollout", str(rollout_file), "--reference", str(SAMPLE)]):
        argv = [*how, "--robot", "nosuch", "--out", str(out), "--no-video"]
        rc, err = _eval(argv, monkeypatch, capsys)
        assert rc == 2 and "--robot: unknown robot 'nosuch'; known: iiwa14" in err, err
    assert not out.exists()
    # a known robot other than the policy's is ignored, and said to be
    argv = ["--robot", "iiwa14_gripper", "--reference", str(SAMPLE), "--out", str(out)]
    rc, err = _eval([*argv, "--no-video"], monkeypatch, capsys)
    assert rc == 2 and "--robot iiwa14_gripper ignored" in err  # then the dt error above


def test_bad_numbers_are_refused_before_any_rollout(tmp_path, monkeypatch, capsys):
    """nan passes a `<= 0` test; a huge frame is no GL fault; --episodes is checked for every
    policy (a tracking policy ignores it, but a typo should not pass unseen)."""
    out = tmp_path / "out"
    cases = {
        ("--video-fps", "nan"): "--video-fps must be a positive number, got nan",
        ("--video-seconds", "nan"): "--video-seconds must be a positive number, got nan",
        ("--video-seconds", "inf"): "--video-seconds must be a positive number, got inf",
        ("--video-size", "100000x100000"): "at most 8192 pixels a side",
        ("--episodes", "-3"): "--episodes must be >= 1, got -3",
    }
    for (flag, value), words in cases.items():
        for how in ([], ["--run", str(GRASP)]):
            rc, err = _eval([*how, flag, value, "--out", str(out)], monkeypatch, capsys)
            assert rc == 2 and words in err and "Traceback" not in err, (flag, err)
    rc, err = _eval(["--rollout", "policy", "--out", str(out)], monkeypatch, capsys)
    assert rc == 2 and "policy: file does not exist (--rollout takes CONTROLLER=FILE.npz" in err
    rc, err = _eval(["--rollout", f"={SAMPLE}", "--out", str(out)], monkeypatch, capsys)
    assert rc == 2 and "names no controller" in err
    assert not out.exists()
