"""Process setup for training, done in ``main()`` before JAX initialises (never at import).

On CPU, XLA's fusion emitters make vmapped MJX pathologically slow (measured on the 2-core
dev machine: ~100 physics steps/s at batch 128 with default flags, ~40k with
``--xla_cpu_use_fusion_emitters=false``; see benchmarks/bench_env.py), so
:func:`configure` adds that flag when no GPU is to be used. It only takes effect if JAX's
backends have not been initialised yet in this process.
"""

from __future__ import annotations

import importlib.util
import os
import sys

CPU_XLA_FLAG = "--xla_cpu_use_fusion_emitters=false"
# the test suite's addition (tests/conftest.py; measured by benchmarks/bench_test_compile.py):
# LLVM's optimisation off, for programs compiled once and run for seconds; never for training
TEST_XLA_FLAG = "--xla_backend_optimization_level=0"
_CUDA_PLUGINS = (
    "jax_cuda12_plugin",
    "jax_cuda13_plugin",
    "jax_plugins.xla_cuda12",
    "jax_plugins.xla_cuda13",
)


def gpu_available() -> bool:
    """A CUDA JAX plugin is installed and JAX_PLATFORMS does not force the CPU."""
    platforms = os.environ.get("JAX_PLATFORMS", "")
    if platforms and not any(p in platforms for p in ("cuda", "gpu")):
        return False
    for name in _CUDA_PLUGINS:
        try:
            if importlib.util.find_spec(name) is not None:
                return True
        except (ImportError, ValueError):
            continue
    return False


def configure(backend: str = "auto") -> str:
    """Set XLA_FLAGS / MUJOCO_GL for ``backend`` ("auto", "cpu", "gpu"); return "cpu"/"gpu"."""
    chosen = ("gpu" if gpu_available() else "cpu") if backend == "auto" else backend
    if chosen == "cpu":
        flags = os.environ.get("XLA_FLAGS", "")
        if "xla_cpu_use_fusion_emitters" in flags:
            pass  # set already (by an earlier configure or by the user)
        elif "jax" in sys.modules and _backends_initialised():
            print(
                "moim: warning: JAX was initialised before XLA_FLAGS was set; CPU training "
                "will be slow",
                file=sys.stderr,
            )
        else:
            os.environ["XLA_FLAGS"] = f"{flags} {CPU_XLA_FLAG}".strip()
    os.environ.setdefault("MUJOCO_GL", "egl")
    check_gl_backend()
    import_mjx_quietly()
    return chosen


# MUJOCO_GL values ``import mujoco`` accepts on Linux (others make it raise RuntimeError)
GL_BACKENDS = (
    "egl",
    "osmesa",
    "glfw",
    "glx",
    "disable",
    "disabled",
    "off",
    "false",
    "0",
    "enable",
    "enabled",
    "on",
    "true",
    "1",
    "",
)


def check_gl_backend() -> None:
    """A ``MUJOCO_GL`` that MuJoCo rejects, or ``osmesa`` without the OSMesa library, makes
    ``import mujoco`` itself fail deep inside MuJoCo or PyOpenGL; say so plainly instead."""
    value = os.environ.get("MUJOCO_GL", "").lower().strip()
    if "mujoco" in sys.modules:
        return  # imported already: the value was accepted
    from moim.errors import ConfigError

    if sys.platform.startswith("linux") and value not in GL_BACKENDS:
        raise ConfigError(
            f"MUJOCO_GL={os.environ['MUJOCO_GL']!r} is no rendering backend MuJoCo knows; "
            "use MUJOCO_GL=egl (GPU or Mesa, headless), osmesa (software) or glfw (a display)"
        )
    import ctypes.util

    if value == "osmesa" and ctypes.util.find_library("OSMesa") is None:
        raise ConfigError(
            "MUJOCO_GL=osmesa but the OSMesa library is not installed (Debian/Ubuntu: "
            "libosmesa6); install it, or use MUJOCO_GL=egl (libegl1 libegl-mesa0 libgl1)"
        )


_WARP_NOTICES = ("Failed to import warp:", "Failed to import mujoco_warp:")


def import_mjx_quietly() -> None:
    """Import ``mujoco.mjx`` once with its two "Failed to import warp" lines left out: MJX 3.17
    prints them on every import when the optional Warp backend is absent (moim does not use
    it); anything else it prints still shows."""
    if "mujoco.mjx" in sys.modules:
        return
    import contextlib
    import io

    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            import mujoco.mjx  # noqa: F401
    except ModuleNotFoundError:
        pass  # a checkout without MJX: the stages that need it say so themselves
    finally:
        for line in buf.getvalue().splitlines():
            if not line.startswith(_WARP_NOTICES):
                print(line)


# the persistent compilation cache's size bound: past it JAX evicts the least recently used
# programs (a CPU program of a training run is ~10-30 MB)
COMPILE_CACHE_MAX_BYTES = 4 << 30


def enable_compile_cache(path: str | None = None) -> None:
    """Persistent XLA compilation cache (segments of a run recompile the same programs).

    Bounded by ``COMPILE_CACHE_MAX_BYTES``: JAX then reads and writes each entry under a file
    lock (``filelock``, a pinned dependency), so several processes (two trainings, the test
    suite's workers) can share the cache; unbounded, an entry is written in place and a
    process beside it could read it half-written."""
    import jax

    cache = path or os.environ.get(
        "MOIM_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "moim", "jax")
    )
    jax.config.update("jax_compilation_cache_dir", cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    jax.config.update("jax_compilation_cache_max_size", COMPILE_CACHE_MAX_BYTES)


def _backends_initialised() -> bool:
    try:
        from jax._src import xla_bridge

        return bool(getattr(xla_bridge, "_backends", {}))
    except Exception:
        return False


def cpu_model() -> str:
    """The host CPU's model name (Linux: /proc/cpuinfo), else what ``platform`` says."""
    import platform

    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lower().startswith("model name") and ":" in line:
                    return " ".join(line.split(":", 1)[1].split())
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def machine() -> dict[str, object]:
    """What ran a training, for its ``final.json`` and benchmark rows: JAX's backend, version
    and first device, the host CPU's model and core count, and ``XLA_FLAGS`` (timings and, on
    CPU, XLA's code generation differ between hosts and flags: capping the instruction set
    with ``--xla_cpu_max_isa=AVX2`` changed the `make demo` policy's error, BENCHMARKS.md)."""
    import jax

    return {
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "device": jax.devices()[0].device_kind,
        "device_count": jax.device_count(),
        "cpu": cpu_model(),
        "cpu_cores": os.cpu_count(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


def describe_machine(info: dict[str, object] | None = None) -> str:
    """One line for the console: ``cpu (AMD EPYC 7B13, 2 cores)`` or ``gpu (NVIDIA H100 80GB
    HBM3)``."""
    info = info or machine()
    if info["backend"] == "cpu":
        return f"cpu ({info['cpu']}, {info['cpu_cores']} cores)"
    n = info["device_count"]
    return f"{info['backend']} ({info['device']}{f' x{n}' if n != 1 else ''})"
