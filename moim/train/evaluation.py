"""Evaluations of a ``ppo.train`` call whose program compiles beside the training step.

Brax's ``ppo.train`` evaluates once before it trains: it compiles the evaluation program
first (on an H100 27 s of the 88 s from start to the first trained epoch) and only then the
training step (25 s), one after the other on one thread. With ``train.overlap_eval_compile``
the trainer calls ``ppo.train`` with ``run_evals=False`` inside :meth:`OverlappedEvaluation.hook`:
Brax's own ``Evaluator`` (its env, policy, key) is then built on a second thread, which also
compiles its evaluation program as soon as the first parameters exist, while the main thread
compiles the training step (XLA releases the GIL while it compiles). The evaluations run in
the trainer's progress callback, the one before training included, in Brax's order and with
its key sequence, so their metrics equal those of Brax's own evaluations. Training does not
wait for the program: an epoch that ends while it still compiles keeps its parameters, and
its evaluation runs at the first epoch's end (or the segment's end) after :meth:`compiled`
turns true; its metrics.jsonl row keeps the wall time of its own epoch's end.

The second thread starts its work once the main thread has lowered the training step
(JAX's lowering event, :data:`LARGE_LOWERING_S`): tracing is Python and holds the GIL, and
traced side by side the training step took 3.1-5.8 s to trace on the GPU hosts against
2.3-3.0 s alone (6.7 s on this 2-core CPU), on the path to the first trained epoch.
"""

from __future__ import annotations

import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

# JAX's monitoring event at the end of each lowering (jaxpr to MLIR), with its duration
LOWERING_EVENT = "/jax/core/compile/jaxpr_to_mlir_module_duration"
# the first program the main thread lowers, after the evaluator is built, that takes this
# long is Brax's training step (0.8-1.9 s on the GPU hosts, 1.2-1.4 s on the CPU); the
# small programs in between (key splits, slices) take 0.001-0.03 s
LARGE_LOWERING_S = 0.1
# the second thread starts at the latest this long after the evaluator is built
MAX_WAIT_S = 20.0


class OverlappedEvaluation:
    """The evaluator of one ``ppo.train`` call, built and compiled on a second thread."""

    def __init__(self, initial: bool):
        self._initial = initial  # Brax would evaluate the parameters it starts from
        self._evaluator: Any = None
        self._thread: threading.Thread | None = None
        self._params: Any = None
        self._have_params = threading.Event()
        self._build_error: BaseException | None = None
        self._pending: Any = None  # the starting parameters, until their evaluation runs
        self._main: int | None = None  # the thread that runs ppo.train (enters hook())
        self._main_lowered = threading.Event()  # it has lowered the training step

    @contextmanager
    def hook(self) -> Iterator[None]:
        """The block's Brax ``Evaluator()`` (one per ``ppo.train``) is built by this object;
        its thread waits for the block's thread to lower its training step."""
        from jax import monitoring

        from moim import compat

        self._main = threading.get_ident()
        monitoring.register_event_duration_secs_listener(self._lowered)
        try:
            with compat.evaluator_hook(self._capture):
                yield
        finally:
            monitoring.unregister_event_duration_listener(self._lowered)

    def _lowered(self, event: str, secs: float, **_kwargs) -> None:
        if (
            event == LOWERING_EVENT
            and secs >= LARGE_LOWERING_S
            and self._thread is not None  # after the evaluator (and the training reset)
            and threading.get_ident() == self._main
        ):
            self._main_lowered.set()

    def _capture(self, evaluator: Any, build) -> None:
        if self._thread is not None:  # a second evaluator: built where it is made
            build()
            return
        self._evaluator = evaluator
        self._thread = threading.Thread(
            target=self._work, args=(build,), name="moim-evaluation-compile", daemon=True
        )
        self._thread.start()

    def _work(self, build) -> None:
        # while the main thread traces the training step, tracing here would slow it
        self._main_lowered.wait(MAX_WAIT_S)
        try:
            build()  # Brax's __init__ (its state to donate: zeros of the reset's shapes)
        except BaseException as e:  # raised again where the evaluation is needed
            self._build_error = e
            return
        self._have_params.wait()
        if self._params is None:
            return  # closed before training started
        try:
            import jax

            from moim.compat import strong_types

            ev = self._evaluator
            # the arguments of the evaluator's first call, typed as it types them
            key = jax.random.split(ev._key)[1]
            params = strong_types(self._params)
            ev._generate_eval_unroll.lower(ev._eval_state_to_donate, params, key).compile()
        except Exception as e:  # only the head start is lost: the first evaluation compiles
            print(f"moim train: evaluation compiled on the main thread ({e})", file=sys.stderr)

    def starting_params(self, params: Any) -> None:
        """The parameters ``ppo.train`` starts from (its first ``policy_params_fn`` call)."""
        if self._initial:
            self._pending = params
        self._params = params
        self._have_params.set()

    def compiled(self) -> bool:
        """Whether the second thread is done: the evaluations then run without waiting."""
        return self._thread is not None and not self._thread.is_alive()

    def take_initial(self) -> Any:
        """The starting parameters if their evaluation is still to run (then only once)."""
        pending, self._pending = self._pending, None
        return pending

    def evaluate(self, params: Any, training_metrics: dict) -> dict:
        """Brax's ``run_evaluation``: evaluation metrics merged into ``training_metrics``."""
        if self._thread is None:
            raise RuntimeError("ppo.train built no evaluator")
        self._thread.join()
        if self._build_error is not None:
            raise self._build_error
        return self._evaluator.run_evaluation(params, training_metrics)

    def close(self) -> None:
        """Let a thread still waiting for parameters end (``ppo.train`` stopped early)."""
        self._main_lowered.set()
        self._have_params.set()
