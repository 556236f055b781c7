"""Test session setup: the test suite runs on the CPU backend.

XLA's CPU fusion emitters make vmapped MJX pathologically slow (see BENCHMARKS.md), so the
flag that training sets in its ``main()`` is set here, before any test imports JAX.
"""

import os
from contextlib import contextmanager

import pytest

from moim.paths import POLICIES_DIR, SAMPLES_DIR
from moim.train.runtime import TEST_XLA_FLAG, configure

# The tests compile many small programs and run each briefly: LLVM's optimisation of the
# generated CPU code is a third of a tiny training run's wall time and buys nothing here
# (BENCHMARKS.md, "Test suite"). Users' runs (`make demo`, `make train`) keep XLA's default.
if TEST_XLA_FLAG not in os.environ.get("XLA_FLAGS", ""):  # the workers inherit it
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {TEST_XLA_FLAG}".strip()
configure("cpu")


def pytest_configure(config):
    """One persistent XLA compilation cache for the session, shared by the pytest-xdist
    workers (the controller makes it and hands it to them): the tiny PPO runs compile the
    same programs in every ``ppo.train`` call, on whichever worker runs them."""
    import tempfile

    from moim.train.runtime import enable_compile_cache

    worker = getattr(config, "workerinput", None)
    if worker is not None:
        config.moim_jax_cache = worker["moim_jax_cache"]
    else:
        config.moim_jax_cache = tempfile.mkdtemp(prefix="moim-jax-cache-")
    # the commands a test runs in-process (moim train) enable the cache again: the same one
    os.environ["MOIM_JAX_CACHE"] = config.moim_jax_cache
    enable_compile_cache(config.moim_jax_cache)


@pytest.hookimpl(optionalhook=True)  # an xdist hook: unknown when xdist is not loaded
def pytest_configure_node(node):
    """pytest-xdist (controller): each worker gets the controller's cache folder."""
    node.workerinput["moim_jax_cache"] = node.config.moim_jax_cache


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


@contextmanager
def xla_compiles():
    """The programs XLA compiles inside the block (their names, in order), from JAX's
    monitoring events."""
    from jax import monitoring

    names: list[str] = []

    def listener(event, _secs, fun_name="", **_kw):
        if event.endswith("backend_compile_duration"):
            names.append(str(fun_name))

    monitoring.register_event_duration_secs_listener(listener)
    try:
        yield names
    finally:
        monitoring.unregister_event_duration_listener(listener)


def pytest_collection_modifyitems(config, items):
    """The slow tests first, so pytest-xdist's workers (which take the first tests in turns)
    share them instead of one worker ending the run alone on a long one."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


# The bundled sample (a real retargeted motion at 0.02 s) and the shipped tracking policy, for
# the export, deploy and cross-simulator tests.
SHIPPED = POLICIES_DIR / "iiwa14_improved_general"
SAMPLE = SAMPLES_DIR / "seed" / "sample_video_reference_improved.npz"


def reference_slice(first: int, last: int, time_scale: float = 1.0):
    """Rows [first, last) of the bundled sample, played ``time_scale`` times as fast."""
    from moim.motion.reference import ReferenceMotion

    r = ReferenceMotion.load(SAMPLE)
    rows = slice(first, last)
    return ReferenceMotion(
        robot=r.robot,
        joint_names=r.joint_names,
        dt=r.dt / time_scale,
        qpos=r.qpos[rows],
        qvel=r.qvel[rows] * time_scale,
        site_names=r.site_names,
        site_pos=r.site_pos[rows],
        human_points=r.human_points[rows],
        source_time=r.source_time[rows],
        mode=r.mode,
        source=f"{SAMPLE} rows {first}-{last}",
    )


def sharpest_window(frames: int) -> tuple[int, int]:
    """(first, last) of the ``frames`` rows of the bundled sample centred on its largest
    joint acceleration (second difference): its hardest part to track and to export."""
    import numpy as np

    from moim.motion.reference import ReferenceMotion

    q = ReferenceMotion.load(SAMPLE).qpos
    turn = int(np.argmax(np.abs(np.diff(q, 2, axis=0)).max(axis=1))) + 1
    first = min(max(turn - frames // 2, 0), len(q) - frames)
    return first, first + frames
