"""``moim retarget``: bad outputs, options and settings are refused before any work, with an
error naming the file/option/key, and nothing is written (no traceback, no overwritten input)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from moim.cli import main as moim_main
from moim.errors import ConfigError
from moim.paths import SAMPLES_DIR
from moim.retarget import make_config, retarget, supported_robots
from moim.sources import load_motion

H36M = SAMPLES_DIR / "seed" / "sample_video_h36m17_3d.npz"
FAST = ["--set", "quality.compare_unsmoothed=false"]


@pytest.fixture
def clip(tmp_path) -> Path:
    src = tmp_path / "clip.npz"
    np.savez(src, reconstruction=np.load(H36M)["reconstruction"][:40])
    return src


def _retarget(capsys, *argv) -> tuple[int, str]:
    rc = moim_main(["retarget", *map(str, argv)])
    return rc, capsys.readouterr().err


def _bad_outputs(tmp_path: Path) -> list[tuple[Path, str]]:
    folder = tmp_path / "folder.npz"
    folder.mkdir()
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    cases = [(folder, "is a folder"), (a_file / "out.npz", "is a file, not a folder")]
    if Path("/proc").is_dir():  # even root cannot create files in /proc
        cases.append((Path("/proc/moim_test_out.npz"), "cannot write here"))
    return cases


def test_unwritable_output_refused_before_work(tmp_path, clip, capsys):
    for out, words in _bad_outputs(tmp_path):
        rc, err = _retarget(capsys, clip, "-o", out, *FAST)
        assert rc == 2, out
        assert str(out) in err and words in err, err
        assert not (out.is_file()), out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file", "clip.npz", "folder.npz"]
    assert not list((tmp_path / "folder.npz").iterdir())


def test_output_name_with_a_trailing_slash_is_refused(tmp_path, clip, capsys):
    """``-o y.npz/`` names a folder; it wrote the file y.npz before."""
    rc, err = _retarget(capsys, clip, "-o", f"{tmp_path}/y.npz/", *FAST)
    assert rc == 2 and "ends in a slash" in err, err
    assert not (tmp_path / "y.npz").exists()


def test_an_immutable_output_is_refused_before_work(tmp_path, clip, capsys):
    """``chattr +i``: found only at the final rename, after the retargeting, before."""
    import shutil
    import subprocess

    out = tmp_path / "kept.npz"
    out.write_bytes(b"earlier output")
    if not shutil.which("chattr") or subprocess.run(["chattr", "+i", out]).returncode:
        pytest.skip("chattr +i needs root and a file system with file attributes")
    try:
        rc, err = _retarget(capsys, clip, "-o", out, *FAST)
    finally:
        subprocess.run(["chattr", "-i", out], check=True)
    assert rc == 2 and "is immutable" in err and str(out) in err, err
    assert out.read_bytes() == b"earlier output"


def test_output_is_input_refused(tmp_path, clip, capsys):
    before = clip.read_bytes()
    link = tmp_path / "link.npz"
    link.symlink_to(clip)
    for out in (clip, tmp_path / "." / "clip.npz", link):
        rc, err = _retarget(capsys, clip, "-o", out, *FAST)
        assert rc == 2 and "output is the input file" in err, err
        assert clip.read_bytes() == before  # the input is untouched
    rc, err = _retarget(capsys, link, "-o", clip, *FAST)
    assert rc == 2 and "output is the input file" in err, err
    assert clip.read_bytes() == before


@pytest.mark.parametrize(
    ("settings", "words"),
    [
        (["timing.dt=0"], "timing.dt must be a number > 0"),
        (["timing.dt=NaN"], "timing.dt must be a number > 0"),
        (["timing.dt=null"], "timing.dt must be a number > 0"),
        (["timing.max_time_scale=0"], "timing.max_time_scale must be a number >= 1"),
        (["timing.pace=x0.5"], "timing.pace: 'x0.5': the factor after 'x' must be a number >= 1"),
        (["timing.pace=slow"], "timing.pace: 'slow' is not a pace; valid: fastest, realtime, xF"),
        (["timing.rule=nosuch"], "timing.rule must be one of optimal, uniform, local"),
        (["timing.max_local_slowdown=0.5"], "timing.max_local_slowdown must be a number >= 1"),
        (["timing.speed_percentile=101"], "timing.speed_percentile must be a percentile"),
        (["timing.local_window_s=-1"], "timing.local_window_s must be a number >= 0"),
        (["ik.solver=nosuch"], "ik.solver must be an installed QP solver ("),
        (["ik.max_iters=0"], "ik.max_iters must be an integer >= 1"),
        (["ik.first_frame_iters=-1"], "ik.first_frame_iters must be an integer >= 1"),
        (["ik.wrist_cost=0"], "ik.wrist_cost must be a number > 0"),
        (["ik.damping=-1"], "ik.damping must be a number >= 0"),
        (["ik.branch_restart_tol_m=-0.1"], "ik.branch_restart_tol_m must be a number >= 0"),
        (["smoothing.order=0"], "smoothing.order must be an integer >= 1"),
        (["quality.converged_tol_m=0"], "quality.converged_tol_m must be a number > 0"),
        (["gaps.max_gap_s=-1"], "gaps.max_gap_s must be a number >= 0"),
    ],
)
def test_bad_improved_settings_named(tmp_path, clip, capsys, settings, words):
    out = tmp_path / "out.npz"
    sets = sum((["--set", s] for s in settings), [])
    rc, err = _retarget(capsys, clip, "-o", out, *FAST, *sets)
    assert rc == 2 and words in err, err
    if "QP solver" in words:  # the installed solvers are named, moim's own among them
        assert "daqp" in err.split(words, 1)[1], err
    assert not out.exists() and not list(tmp_path.glob(".out*"))


@pytest.mark.parametrize(
    ("settings", "words"),
    [
        (["timing.dt=0"], "timing.dt must be a number > 0"),
        (["timing.keep_joints=8"], "timing.keep_joints must be an integer in 1..7"),
        (["ik.target_frame=nope"], "ik.target_frame: robot 'iiwa14' has no body named 'nope'"),
        (["ik.target_frame_type=geom"], "ik.target_frame_type must be one of body, site"),
        (["ik.start=middle"], "ik.start must be one of previous, zero"),
        (["ik.max_iters=0"], "ik.max_iters must be an integer >= 1"),
        (["smoothing.lowess_frac=0"], "smoothing.lowess_frac must be in (0, 1]"),
        (["rescale.lengths=tall"], "rescale.lengths must be one of study, model"),
    ],
)
def test_bad_faithful_settings_named(tmp_path, clip, capsys, settings, words):
    out = tmp_path / "out.npz"
    sets = sum((["--set", s] for s in settings), [])
    rc, err = _retarget(capsys, clip, "-o", out, "--mode", "faithful", *sets)
    assert rc == 2 and words in err, err
    assert not out.exists()


def test_gripper_robot_rejected_listing_supported(tmp_path, clip, capsys):
    out = tmp_path / "out.npz"
    rc, err = _retarget(capsys, clip, "-o", out, "--robot", "iiwa14_gripper", *FAST)
    assert rc == 2, err
    assert "'iiwa14_gripper' (--robot) cannot be retargeted" in err
    assert "retargeting supports: iiwa14" in err and "grasp" in err
    assert not out.exists()
    rc, err = _retarget(capsys, clip, "-o", out, "--robot", "nosuch", *FAST)
    assert rc == 2 and "unknown robot 'nosuch'" in err and not out.exists()


def test_supported_robots_and_defaults_validate():
    robots = supported_robots()
    assert "iiwa14" in robots and "iiwa14_gripper" not in robots
    for mode in ("improved", "faithful"):
        assert make_config(mode).mode == mode  # the defaults pass their own checks


def test_api_validates_before_work():
    motion = load_motion(H36M)
    with pytest.raises(ConfigError, match="ik.max_iters must be an integer >= 1, got 0"):
        retarget(motion, "improved", overrides={"ik.max_iters": 0})
    with pytest.raises(ConfigError, match="timing.dt"):
        retarget(motion, "faithful", overrides=["timing.dt=0"])


def test_valid_run_still_writes(tmp_path, clip, capsys):
    out = tmp_path / "sub" / "out.npz"
    rc, err = _retarget(capsys, clip, "-o", out, "--fps", "25", *FAST)
    assert rc == 0, err
    assert out.is_file() and os.path.getsize(out) > 0


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--pace", "x0.5"], "timing.pace: 'x0.5': the factor after 'x' must be a number >= 1"),
        (["--pace", "slow"], "'slow' is not a pace; valid: fastest, realtime, xF"),
        (["--pace", "fastest", "--mode", "faithful"], "--pace applies to --mode improved"),
        (["--pace", "x2", "--set", "timing.pace=x3"], "give the pace once"),
    ],
)
def test_bad_pace_is_one_line_and_nothing_written(tmp_path, clip, capsys, argv, words):
    out = tmp_path / "ref.npz"
    rc, err = _retarget(capsys, clip, "-o", out, *argv)
    assert rc == 2 and words in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1 and not out.exists()


def test_pace_option_sets_the_clock(tmp_path, clip, capsys):
    """--pace realtime plays the person's clock, --pace x2.5 2.5x slower, row for row."""
    for pace, factor in (("realtime", 1.0), ("x2.5", 2.5)):
        out = tmp_path / f"{pace}.npz"
        rc, err = _retarget(capsys, clip, "-o", out, "--pace", pace, *FAST)
        assert rc == 0, err
        from moim.motion.reference import ReferenceMotion

        ref = ReferenceMotion.load(out)
        np.testing.assert_allclose(np.diff(ref.source_time), ref.dt / factor, atol=1e-9)
        assert ref.quality["pace"] == pace and ref.quality["timing_rule"] == "fixed"
        assert (
            ref.quality["max_speed_ratio"] <= 1 + 1e-9 and ref.quality["max_acc_ratio"] <= 1 + 1e-9
        )
