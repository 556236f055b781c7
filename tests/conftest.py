"""Test session setup: the test suite runs on the CPU backend.

XLA's CPU fusion emitters make vmapped MJX pathologically slow (see BENCHMARKS.md), so the
flag that training sets in its ``main()`` is set here, before any test imports JAX.
"""

from moim.train.runtime import configure

configure("cpu")


def pytest_configure(config):
    """One persistent XLA compilation cache for the session: the tiny PPO runs compile the
    same programs in every ``ppo.train`` call."""
    import tempfile

    from moim.train.runtime import enable_compile_cache

    enable_compile_cache(tempfile.mkdtemp(prefix="moim-jax-cache-"))


def bad_output_dirs(tmp_path):
    """Output folders no command may use, -> the words of their error: a file in the way, a
    path under a file and (on Linux) a place nobody can write; tmp_path then holds ``afile``."""
    from pathlib import Path

    afile = tmp_path / "afile"
    afile.write_text("x")
    cases = {afile: "output folder exists and is a file", afile / "out": "is a file, not a folder"}
    if Path("/proc").is_dir():
        cases[Path("/proc/moim-out")] = "cannot write here"
    return afile, cases


def pytest_collection_modifyitems(config, items):
    """The slow tests first, so pytest-xdist's workers (which take the first tests in turns)
    share them instead of one worker ending the run alone on a long one."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)
