"""Bad input to ``moim train``: clear errors before any work, and no run folder left behind."""

from __future__ import annotations

import json
import shutil
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from moim.cli import main
from moim.errors import ConfigError, InputError
from moim.paths import SAMPLES_DIR
from moim.train.config import default_config

sys.path.insert(0, str(Path(__file__).parent))
from conftest import bad_output_dirs  # noqa: E402
from test_train import TINY, _reference  # noqa: E402

IMPROVED = SAMPLES_DIR / "seed" / "sample_video_reference_improved.npz"


def _train(argv: list[str], capsys) -> tuple[int, str]:
    rc = main(["train", "--quiet", *argv])
    return rc, capsys.readouterr().err


def _sets(items: list[str]) -> list[str]:
    return [a for s in items for a in ("--set", s)]


def test_unwritable_out_is_refused_before_any_work(tmp_path, capsys):
    afile, cases = bad_output_dirs(tmp_path)
    for out, words in cases.items():
        rc, err = _train(["--out", str(out)], capsys)
        assert rc == 2 and f"{out}: " in err and words in err, err
        assert "Traceback" not in err
    assert afile.read_text() == "x" and sorted(tmp_path.iterdir()) == [afile]


def test_config_errors_leave_no_run_folder(tmp_path, capsys):
    """Errors found while building the env (robot, reference dt) come before anything is
    written, so a retry with the same --out is not told the run folder exists."""
    run = tmp_path / "run"
    rc, err = _train(["--out", str(run), "--set", "env.robot=nosuch"], capsys)
    assert rc == 2 and "env.robot: unknown robot 'nosuch'" in err
    assert not run.exists()
    # the study preset controls at 1/12 s; the improved reference is at 0.02 s: the error
    # names the file passed (not the motion it was retargeted from)
    ref = tmp_path / "improved.npz"
    ref.write_bytes(IMPROVED.read_bytes())
    rc, err = _train(["--out", str(run), "--config", "study", "--reference", str(ref)], capsys)
    assert rc == 2 and f"{ref}: reference dt 0.02 s differs" in err
    assert "h36m17" not in err and not run.exists()
    run.mkdir()  # a folder that was there stays, empty
    rc, err = _train(["--out", str(run), "--set", "ppo.learning_rate=-1"], capsys)
    assert rc == 2 and "ppo.learning_rate must be > 0" in err
    rc, err = _train(["--out", str(run), "--config", "study", "--reference", str(ref)], capsys)
    assert rc == 2 and list(run.iterdir()) == []


@pytest.mark.parametrize(
    "override, words",
    [
        ("ppo.learning_rate=-1", "ppo.learning_rate must be > 0"),
        ("ppo.learning_rate=0", "ppo.learning_rate must be > 0"),
        ("ppo.discounting=1.5", "ppo.discounting must be in (0, 1]"),
        ("ppo.gae_lambda=-0.1", "ppo.gae_lambda must be in [0, 1]"),
        ("ppo.entropy_cost=-1", "ppo.entropy_cost must be >= 0"),
        ("ppo.clipping_epsilon=0", "ppo.clipping_epsilon must be > 0"),
        ("ppo.reward_scaling=0", "ppo.reward_scaling must be > 0"),
        ("ppo.max_grad_norm=-1", "ppo.max_grad_norm must be > 0"),
        ("ppo.num_envs=0", "ppo.num_envs must be >= 1"),
        ("ppo.batch_size=-8", "ppo.batch_size must be >= 1"),
        ("ppo.num_timesteps=0", "ppo.num_timesteps must be >= 1"),
        ("ppo.network.activation='nosuch'", "ppo.network.activation must be one of"),
        ("ppo.network.policy_hidden_layer_sizes=[0]", "ppo.network.policy_hidden_layer_sizes"),
        ("train.log_every=-1", "train.log_every must be >= 1 env step, or 0"),
    ],
)
def test_invalid_ppo_numbers_name_the_key(override, words):
    with pytest.raises(ConfigError, match=words.replace("(", r"\(").replace("[", r"\[")):
        default_config("improved", "cpu", [override])


def _fake_run(run: Path, ref_file: Path | None, *, old_format: bool = False) -> None:
    """A run folder of the TINY config trained to its end (a checkpoint at 2048 that cannot
    be restored: a resume that passes every check stops there, before training)."""
    from moim.train.trainer import reference_entries

    cfg = default_config("improved", "cpu", TINY)
    ckpt = run / "checkpoints" / f"{2048:012d}"
    ckpt.mkdir(parents=True)
    (ckpt / "ppo_network_config.json").write_text("{}")
    (run / "config.json").write_text(cfg.to_json())
    if old_format:  # references.json of runs made before it recorded the files
        (run / "references.json").write_text(json.dumps(["<sinusoid>"]))
    else:
        entries = reference_entries([str(ref_file)])
        entries[0]["source"] = "<sinusoid>"
        (run / "references.json").write_text(json.dumps(entries))


def test_resume_compares_the_reference_files_not_their_source(tmp_path, capsys):
    trained = _reference().save(tmp_path / "trained.npz")
    # another retargeting of the same motion: same source, other rows
    other = replace(_reference(40), source="<sinusoid>").save(tmp_path / "other.npz")
    run = tmp_path / "run"
    _fake_run(run, trained)
    entries = json.loads((run / "references.json").read_text())
    assert entries[0]["path"] == str(trained) and len(entries[0]["sha256"]) == 64
    rc, err = _train(["--out", str(run), "--resume", "--reference", str(other)], capsys)
    assert rc == 2 and f"trained on {trained}; resume it with the same references" in err
    assert f"not {other}" in err
    # the same contents under another name pass the check (and stop at the checkpoint)
    copy = tmp_path / "copy.npz"
    copy.write_bytes(trained.read_bytes())
    rc, err = _train(["--out", str(run), "--resume", "--reference", str(copy)], capsys)
    assert rc == 2 and "cannot restore the checkpoint" in err and "trained on" not in err
    assert json.loads((run / "config.json").read_text())["ppo"]["num_timesteps"] == 2048


def test_resume_of_a_run_without_reference_hashes_compares_sources(tmp_path, capsys):
    run = tmp_path / "run"
    _fake_run(run, None, old_format=True)
    same = _reference().save(tmp_path / "same_source.npz")
    rc, err = _train(["--out", str(run), "--resume", "--reference", str(same)], capsys)
    assert rc == 2 and "cannot restore the checkpoint" in err  # the check passed
    elsewhere = replace(_reference(), source="elsewhere.bvh").save(tmp_path / "elsewhere.npz")
    rc, err = _train(["--out", str(run), "--resume", "--reference", str(elsewhere)], capsys)
    assert rc == 2 and "trained on <sinusoid>;" in err and f"not {elsewhere}" in err
    assert "pass the reference .npz files made from them" in err


def _fake_checkpoints(run: Path, *steps: int) -> Path:
    for n in steps:
        ckpt = run / "checkpoints" / f"{n:012d}"
        ckpt.mkdir(parents=True)
        (ckpt / "ppo_network_config.json").write_text("{}")
    return run


def _tiny(steps: int):
    return default_config("improved", "cpu", [*TINY, f"ppo.num_timesteps={steps}"])


def test_a_lengthened_run_restarts_its_short_last_segment(tmp_path):
    """A run whose last segment was short (here any run shorter than train.checkpoint_every)
    has no checkpoint at a segment end of a longer plan there: a resume trains again from the
    last one that is and says so (it was refused, for every longer ppo.num_timesteps)."""
    from moim.train.trainer import _resume_note

    one_segment = _fake_checkpoints(tmp_path / "a", 512)  # a run of 512 steps
    for n in (768, 1024, 2048, 1_000_000):
        note = _resume_note(_tiny(512), _tiny(n), one_segment)
        assert note and "checkpoint at 512 env steps" in note
        assert "training again from 0 env steps" in note
    short_last = _fake_checkpoints(tmp_path / "b", 1024, 1536)  # 1536 = 1024 + 512
    note = _resume_note(_tiny(1536), _tiny(4096), short_last)
    assert note and "training again from 1,024 env steps" in note
    whole = _fake_checkpoints(tmp_path / "c", 1024, 2048)  # ends at a segment end: continues
    assert _resume_note(_tiny(2048), _tiny(4096), whole) is None


def test_help_names_the_command_as_it_was_started():
    import subprocess

    from moim.paths import REPO_ROOT

    res = subprocess.run(
        [sys.executable, "-m", "moim.train", "--help"],
        capture_output=True,
        text=True,
        cwd=REPO_ROOT,
        timeout=120,
    )
    assert res.returncode == 0 and res.stdout.startswith("usage: python -m moim.train ")
    from moim.cli import build_parser

    help_text = build_parser()._subparsers._group_actions[0].choices["train"].format_usage()
    assert help_text.startswith("usage: moim train ")  # the `moim train` entry point


def test_a_start_that_cannot_write_its_run_files_leaves_nothing_of_its_own(tmp_path):
    from moim.train.trainer import train

    run = tmp_path / "run"
    run.mkdir()
    (run / "tb").write_text("in the way")  # TensorBoard's folder cannot be made
    with pytest.raises(InputError, match="cannot write"):
        train(default_config("improved", "cpu", TINY), [_reference()], run, progress=False)
    assert sorted(p.name for p in run.iterdir()) == ["tb"]  # config.json etc. removed


def test_a_resume_drops_the_log_rows_past_its_restart(tmp_path):
    """Rows a killed or retrained segment logged past the restart step are logged again by
    the resumed run: they are left out, so metrics.jsonl reads like an uninterrupted run's."""
    from moim.train.run_log import _drop_rows_after

    log = tmp_path / "metrics.jsonl"
    rows = [{"steps": 1024}, {"steps": 1536}, {"steps": 2048}]
    log.write_text("".join(json.dumps(r) + "\n" for r in rows) + "not json\n")
    _drop_rows_after(log, 1024)
    assert log.read_text().splitlines() == [json.dumps({"steps": 1024}), "not json"]
    _drop_rows_after(tmp_path / "missing.jsonl", 0)  # a fresh run: nothing to do
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.jsonl"]


def test_a_resume_never_shortens_a_run_below_its_last_checkpoint(tmp_path):
    """Shortening would train anew from an earlier checkpoint and replace the run's policy."""
    from moim.train.trainer import train

    cfg = _tiny(4096)
    run = _fake_checkpoints(tmp_path / "run", 1024, 2048, 3072, 4096)
    (run / "config.json").write_text(cfg.to_json())
    for n in (1000, 2048, 3840):  # 4000 would round up to 4096 (whole PPO updates of 256)
        with pytest.raises(ConfigError, match="has trained 4,096 env steps"):
            train(_tiny(n), [_reference()], run, progress=False, resume=True)
    assert json.loads((run / "config.json").read_text())["ppo"]["num_timesteps"] == 4096


def test_copies_beside_the_checkpoints_are_not_checkpoints(tmp_path):
    """A user's backup copy (``000000004096.bak``) or a stray folder is not read as one."""
    from moim.train.trainer import completed_checkpoints

    run = _fake_checkpoints(tmp_path / "run", 1024, 2048)
    for name in ("000000004096.bak", "latest", "٣"):  # the last: a non-ASCII digit
        shutil.copytree(run / "checkpoints" / f"{2048:012d}", run / "checkpoints" / name)
    assert [c.name for c in completed_checkpoints(run)] == [f"{1024:012d}", f"{2048:012d}"]


def test_a_run_folder_in_use_is_refused(tmp_path):
    """Two trainings of one run folder at once would both write its checkpoints and log."""
    import fcntl
    import os

    from moim.train.trainer import train

    run = _fake_checkpoints(tmp_path / "run", 1024)
    (run / "config.json").write_text(_tiny(2048).to_json())
    fd = os.open(run, os.O_RDONLY)  # as a training process holds it
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(InputError, match="another moim train is running in this run folder"):
            train(_tiny(2048), [_reference()], run, progress=False, resume=True)
    finally:
        os.close(fd)
    assert sorted(p.name for p in run.iterdir()) == ["checkpoints", "config.json"]


def test_a_new_run_folder_another_fresh_training_just_made_is_refused(tmp_path):
    """Two fresh trainings into one new folder: the first makes and locks it before its
    checks, the second is refused (before, both found no config.json and both trained)."""
    import fcntl
    import os

    from moim.train.trainer import train

    run = tmp_path / "new" / "run"
    run.mkdir(parents=True)
    fd = os.open(run, os.O_RDONLY)  # as the first training holds it, still empty
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(InputError, match="another moim train is running in this run folder"):
            train(_tiny(2048), [_reference()], run, progress=False)
    finally:
        os.close(fd)
    assert run.is_dir() and not list(run.iterdir())  # the first one's folder is left to it


def test_a_failed_fresh_start_removes_the_folders_it_made(tmp_path):
    from moim.train.trainer import train

    bad = _tiny(2048)
    bad.ppo.learning_rate = -1.0
    with pytest.raises(ConfigError):
        train(bad, [_reference()], tmp_path / "a" / "b" / "run", progress=False)
    assert not (tmp_path / "a").exists()
    (tmp_path / "kept").mkdir()  # a folder that was there stays, empty
    with pytest.raises(ConfigError):
        train(bad, [_reference()], tmp_path / "kept", progress=False)
    assert (tmp_path / "kept").is_dir()


def test_a_grasp_reference_with_nowhere_for_the_object_names_the_file(tmp_path):
    """No hand channel and no frame reaching forward: the error (raised by the checks
    ``moim train`` runs before anything) names the file passed, not the motion's source."""
    from moim.robots import get_robot
    from moim.robots.kinematics import Kinematics
    from moim.sources.study_reference import load_any_reference
    from moim.train.trainer import check_references

    sys.path.insert(0, str(Path(__file__).parent))
    from test_envs import smooth_reference

    ref = smooth_reference(0.02, frames=60)
    q = np.array(ref.qpos)
    q[:, 3] = 0.0  # a straight arm swaying upright: never 0.3 m in front of the base
    ref.qpos, ref.site_pos = q, Kinematics(get_robot("iiwa14")).sites(q)
    ref.source = "some_capture.bvh"
    path = ref.save(tmp_path / "upright.npz")
    cfg = default_config("grasp", "cpu")
    with pytest.raises(InputError) as e:
        check_references(cfg.env, [load_any_reference(path)], [path])
    assert str(e.value).startswith(f"{path}: no frame puts the grasp site >= 0.3 m in front")
    assert "some_capture" not in str(e.value)
