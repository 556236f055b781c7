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
