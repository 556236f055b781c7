"""Process setup (moim.train.runtime): what a fresh ``moim`` process prints and refuses."""

from __future__ import annotations

import ctypes.util
import os
import signal
import subprocess
import sys

import pytest


def _sigint_default() -> None:
    """In the child before it starts: Ctrl-C handled as in a terminal, also when the tests
    run in the background (where SIGINT is inherited as ignored and Python leaves it so)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _python(code: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, **env},
        preexec_fn=_sigint_default,
    )


def test_mjx_import_notices_are_left_out_but_mjx_loads() -> None:
    r = _python(
        "from moim.train.runtime import configure; configure('cpu'); "
        "import mujoco.mjx as mjx; print('mjx', hasattr(mjx, 'step'))",
        JAX_PLATFORMS="cpu",
    )
    assert r.returncode == 0, r.stderr
    assert "Failed to import" not in r.stdout + r.stderr
    assert "mjx True" in r.stdout


@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is not None, reason="OSMesa installed")
def test_osmesa_without_the_library_is_a_clear_error() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "moim.train", "--set", "ppo.num_timesteps=1"],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "MUJOCO_GL": "osmesa", "JAX_PLATFORMS": "cpu"},
    )
    assert r.returncode == 2
    assert "MUJOCO_GL=osmesa" in r.stderr and "libosmesa6" in r.stderr
    assert "Traceback" not in r.stderr


def test_a_bad_mujoco_gl_is_a_clear_error_in_every_command(tmp_path) -> None:
    """MuJoCo raises from deep inside ``import mujoco`` for a MUJOCO_GL it does not know;
    every command says so first, before anything is written."""
    sample = "data/samples/seed/sample_video_h36m17_3d.npz"
    commands = {
        "moim retarget": ["-m", "moim.cli", "retarget", sample, "-o", str(tmp_path / "r.npz")],
        "moim train": ["-m", "moim.train", "--out", str(tmp_path / "run")],
        "moim eval": ["-m", "moim.eval", "--out", str(tmp_path / "eval"), "--no-video"],
    }
    for name, argv in commands.items():
        r = subprocess.run(
            [sys.executable, *argv],
            capture_output=True,
            text=True,
            timeout=120,
            env={**os.environ, "MUJOCO_GL": "bogus", "JAX_PLATFORMS": "cpu"},
        )
        assert r.returncode == 2, (name, r.stderr)
        assert f"{name}: error: MUJOCO_GL='bogus' is no rendering backend" in r.stderr
        assert "Traceback" not in r.stderr
    assert list(tmp_path.iterdir()) == []


def test_ctrl_c_exits_130_with_one_line(tmp_path) -> None:
    """Ctrl-C during the first compile: "interrupted", rc 130, no traceback (and no crash of
    the interpreter's teardown, which native XLA threads could cause: rc 139)."""
    import time

    argv = ["-m", "moim.eval", "--out", str(tmp_path / "e"), "--no-video"]
    p = subprocess.Popen(
        [sys.executable, *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "JAX_PLATFORMS": "cpu", "MOIM_JAX_CACHE": str(tmp_path / "c")},
        preexec_fn=_sigint_default,
    )
    time.sleep(8)  # imports done, compiling the rollout (a cold cache: ~20 s)
    # Ctrl-C until it ends, as a user would (one that lands in JAX's gc callback is sent
    # again by moim rather than dropped); the ones after the first must not turn the exit
    # into a traceback
    for _ in range(60):
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=1)
            break
        except subprocess.TimeoutExpired:
            continue
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    assert err.strip().endswith("moim eval: interrupted") and "Traceback" not in err
    assert not (tmp_path / "e").exists()


def test_a_ctrl_c_python_cannot_raise_is_sent_again() -> None:
    """A KeyboardInterrupt in a destructor or gc callback is "unraisable": Python prints it
    and drops it. moim's hook sends SIGINT again so the command still stops."""
    r = _python(
        "import gc, time\n"
        "from moim.cli import catch_lost_interrupts\n"
        "catch_lost_interrupts()\n"
        "class C:\n"
        "    def __del__(self):\n"
        "        raise KeyboardInterrupt\n"
        "c = C(); del c\n"
        "try:\n"
        "    time.sleep(5)\n"
        "    print('not stopped')\n"
        "except KeyboardInterrupt:\n"
        "    print('stopped')\n"
    )
    assert r.stdout.strip() == "stopped" and "Exception ignored" not in r.stderr, r.stderr


def test_the_compile_cache_is_bounded_so_processes_can_share_it(pytestconfig) -> None:
    """Bounded, JAX reads and writes the persistent cache under a file lock (filelock), so
    the suite's workers share one (conftest) and two trainings can share ~/.cache/moim."""
    import jax

    from moim.train.runtime import COMPILE_CACHE_MAX_BYTES

    assert jax.config.jax_compilation_cache_max_size == COMPILE_CACHE_MAX_BYTES
    assert jax.config.jax_compilation_cache_dir == pytestconfig.moim_jax_cache


def test_the_machine_description_names_the_host_cpu() -> None:
    """final.json's ``machine`` and the train line name the CPU model and cores: on CPU, XLA
    generates code for the host, so timings and even results differ between hosts."""
    import os

    import jax

    from moim.train.runtime import cpu_model, describe_machine, machine

    info = machine()
    assert info["backend"] == jax.default_backend() == "cpu"
    assert info["jax"] == jax.__version__ and info["cpu_cores"] == os.cpu_count()
    assert info["cpu"] == cpu_model() and info["cpu"] not in ("", "unknown")
    assert info["xla_flags"] == os.environ.get("XLA_FLAGS", "")
    line = describe_machine(info)
    assert line.startswith("cpu (") and f"{os.cpu_count()} cores" in line and info["cpu"] in line
    gpu = {**info, "backend": "gpu", "device": "NVIDIA H100 80GB HBM3", "device_count": 2}
    assert describe_machine(gpu) == "gpu (NVIDIA H100 80GB HBM3 x2)"
