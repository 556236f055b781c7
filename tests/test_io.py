"""moim.io: atomic writes, up-front output checks and the .npz reader's diagnoses."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from moim.errors import InputError
from moim.io import (
    atomic_write,
    check_distinct_inputs,
    check_output_dir,
    check_output_file,
    read_npz,
    save_npz,
)


def test_read_npz_names_what_the_file_really_is(tmp_path: Path) -> None:
    text = tmp_path / "notes.npz"
    text.write_text("just text\n")
    npy = tmp_path / "array.npz"
    with open(npy, "wb") as f:
        np.save(f, np.zeros(3))
    pickled = tmp_path / "objects.npz"
    np.savez(pickled, a=np.array([{"x": 1}], dtype=object))
    cases = {
        text: "not an .npz file",
        npy: "single .npy array",
        pickled: "pickled (object) arrays",
        tmp_path / "missing.npz": "does not exist",
    }
    for path, words in cases.items():
        with pytest.raises(InputError) as exc:
            read_npz(path)
        assert str(path) in str(exc.value) and words in str(exc.value)
        assert "allow_pickle" not in str(exc.value)
    good = save_npz(tmp_path / "good.npz", {"a": np.arange(3)})
    assert read_npz(good)["a"].tolist() == [0, 1, 2]


def test_output_checks_fail_before_work_and_create_nothing(tmp_path: Path) -> None:
    a_file = tmp_path / "file.txt"
    a_file.write_text("x")
    a_dir = tmp_path / "folder"
    a_dir.mkdir()
    bad_files = {
        a_dir: "is a folder",
        a_file / "out.npz": "is a file, not a folder",
        a_file / "deeper" / "out.npz": "is a file, not a folder",
    }
    for path, words in bad_files.items():
        with pytest.raises(InputError) as exc:
            check_output_file(path)
        assert words in str(exc.value)
    with pytest.raises(InputError, match="exists and is a file"):
        check_output_dir(a_file)
    with pytest.raises(InputError, match="is a file, not a folder"):
        check_output_dir(a_file / "run")
    new = tmp_path / "new" / "deep" / "out.npz"
    assert check_output_file(new) == new and check_output_dir(tmp_path / "run") == tmp_path / "run"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt", "folder"]


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_output_check_needs_write_permission(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    try:
        with pytest.raises(InputError, match="cannot create a file"):
            check_output_file(locked / "out.npz")
    finally:
        locked.chmod(0o700)


def test_atomic_write_errors_name_the_file(tmp_path: Path) -> None:
    blocker = tmp_path / "blocker"
    blocker.write_text("x")
    with pytest.raises(InputError) as exc:
        atomic_write(blocker / "out.json", lambda tmp: tmp.write_text("{}"))
    assert str(blocker / "out.json") in str(exc.value)

    def fail(tmp: Path) -> None:
        tmp.write_text("half")
        raise RuntimeError("writer failed")

    with pytest.raises(RuntimeError):
        atomic_write(tmp_path / "out.json", fail)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["blocker"]


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux /proc")
def test_output_check_refuses_a_place_nobody_can_write() -> None:
    with pytest.raises(InputError, match="cannot create a file in /proc"):
        check_output_file("/proc/moim-out.npz")
    with pytest.raises(InputError, match="cannot create a file in /proc"):
        check_output_dir("/proc/moim-run")


def test_names_at_and_past_the_file_system_limit(tmp_path: Path) -> None:
    """A 255-byte output name is written (its temporary name is shorter); one byte more is
    refused up front, for files and folders, instead of an OSError after the work."""
    longest = tmp_path / ("a" * 251 + ".npz")
    check_output_file(longest)
    save_npz(longest, {"x": np.zeros(2)})
    assert read_npz(longest)["x"].shape == (2,)
    too_long = "b" * 256
    for check, path in (
        (check_output_file, tmp_path / (too_long + ".npz")),
        (check_output_dir, tmp_path / too_long),
        (check_output_file, tmp_path / too_long / "x.npz"),
    ):
        with pytest.raises(InputError, match="is longer than 255 bytes"):
            check(path)
    assert sorted(p.name for p in tmp_path.iterdir()) == [longest.name]


def test_a_file_listed_twice_is_refused(tmp_path: Path) -> None:
    a = tmp_path / "a.npz"
    a.write_bytes(b"x")
    (tmp_path / "link.npz").symlink_to(a)
    check_distinct_inputs([a, tmp_path / "b.npz"], "--reference")  # distinct (one missing)
    for twice in ([a, a], [a, tmp_path / "link.npz"], [a, tmp_path / "." / "a.npz"]):
        with pytest.raises(InputError, match="listed twice in --reference"):
            check_distinct_inputs(twice, "--reference")


def test_an_output_folder_that_is_a_broken_link_is_refused(tmp_path: Path) -> None:
    """Writing below a dangling link or a link loop fails only at the first file (eval: after
    its rollouts); say so up front."""
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    (tmp_path / "loop_a").symlink_to(tmp_path / "loop_b")
    (tmp_path / "loop_b").symlink_to(tmp_path / "loop_a")
    for name in ("dangling", "loop_a"):
        with pytest.raises(InputError, match="which does not exist or loops"):
            check_output_dir(tmp_path / name)
    (tmp_path / "real").mkdir()
    (tmp_path / "good").symlink_to(tmp_path / "real")
    check_output_dir(tmp_path / "good")  # a link to a folder is a folder
