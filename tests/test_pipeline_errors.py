"""``moim run``: every option and override is checked before the first stage, with an error
naming it, and a run that fails before writing anything leaves no (empty) output folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from moim.cli import main as moim_main
from moim.paths import SAMPLES_DIR

H36M = SAMPLES_DIR / "seed" / "sample_video_h36m17_3d.npz"


@pytest.fixture
def clip(tmp_path) -> Path:
    src = tmp_path / "clip.npz"
    np.savez(src, reconstruction=np.load(H36M)["reconstruction"][:40])
    return src


@pytest.fixture
def not_npz(tmp_path) -> Path:
    """A motion file that fails to load: with it, the old code failed at the first stage, so
    an option error reported instead shows that the options are checked first."""
    bad = tmp_path / "bad.npz"
    bad.write_text("not an npz\n")
    return bad


def _run(capsys, *argv) -> tuple[int, str]:
    rc = moim_main(["run", *map(str, argv)])
    return rc, capsys.readouterr().err


OPTION_ERRORS = [
    (["--train-set", "nosuch=1"], "--train-set: unknown config key 'nosuch'"),
    (["--train-set", "ppo.num_envs=0"], "--train-set: ppo.num_envs must be >= 1"),
    (["--train-set", "env.robot=nosuch"], "unknown robot (--train-set env.robot) 'nosuch'"),
    (["--train-set", "env.robot=iiwa14_gripper"], "--train-set env.robot=iiwa14_gripper"),
    (["--video-seconds", "-1"], "--video-seconds must be positive"),
    (["--video-seconds", "nan"], "--video-seconds must be positive"),
    (["--retarget-set", "ik.max_iters=0"], "--retarget-set: retarget setting ik.max_iters"),
    (["--retarget-set", "nosuch=1"], "--retarget-set: unknown config key 'nosuch'"),
    (["--mode", "faithful"], "--mode faithful makes references at dt 0.0833333 s"),
    (["--format", "nope"], "unknown motion format (--format) 'nope'"),
    (["--robot", "nosuch"], "unknown robot (--robot) 'nosuch'"),
    (["--robot", "iiwa14_gripper"], "--robot: robot 'iiwa14_gripper' (--robot) cannot be"),
    (["--robot", "panda", "--mode", "faithful"], "--robot: robot 'panda' has no 'study' link"),
    (["--robot", "panda", "--train-set", "env.robot=iiwa14"], "but --robot panda makes 'panda'"),
    (["--retarget-set", "robot=panda"], "set 'robot' with the robot argument (--robot)"),
]


@pytest.mark.parametrize(("extra", "words"), OPTION_ERRORS)
def test_options_checked_before_any_stage(tmp_path, capsys, not_npz, extra, words):
    out = tmp_path / "out"
    rc, err = _run(capsys, not_npz, "--out", out, *extra)
    assert rc == 2 and words in err, err
    assert not out.exists()


@pytest.mark.parametrize(("extra", "words"), OPTION_ERRORS[:3])
def test_valid_input_bad_option_writes_nothing(tmp_path, capsys, clip, extra, words):
    out = tmp_path / "out"
    rc, err = _run(capsys, clip, "--out", out, *extra)
    assert rc == 2 and words in err, err
    assert not out.exists()


def test_bad_out_refused(tmp_path, capsys, clip):
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    for out, words in ((a_file, "exists and is a file"), (a_file / "run", "is a file")):
        rc, err = _run(capsys, clip, "--out", out)
        assert rc == 2 and str(out) in err and words in err, err
    assert a_file.read_text() == "x"


def test_bad_input_leaves_no_empty_out(tmp_path, capsys, not_npz):
    out = tmp_path / "new" / "out"  # both folders made by the run, both removed
    rc, err = _run(capsys, not_npz, "--out", out)
    assert rc == 2 and "bad.npz" in err, err
    assert not (tmp_path / "new").exists()
    mine = tmp_path / "mine"  # a folder the user made stays
    mine.mkdir()
    rc, _ = _run(capsys, not_npz, "--out", mine)
    assert rc == 2 and mine.is_dir()
    rc, err = _run(capsys, tmp_path / "missing.npz", "--out", out)
    assert rc == 2 and "does not exist" in err and not (tmp_path / "new").exists()
    rc, err = _run(capsys, mine, "--out", out)
    assert rc == 2 and "is a folder" in err and not (tmp_path / "new").exists()
