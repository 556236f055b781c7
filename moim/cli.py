"""The ``moim`` command line: ``moim <command> ...``; ``moim --help`` lists the commands.

Each command lives in its stage's ``cli`` module, which defines ``help`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. Those modules import heavy libraries
(JAX, MuJoCo) inside ``run`` so that ``--help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading
from collections.abc import Callable
from typing import NoReturn

from moim import __version__
from moim.errors import MoimError
from moim.train.runtime import check_gl_backend

COMMANDS: dict[str, str] = {
    "extract": "moim.pose.cli",
    "retarget": "moim.retarget.cli",
    "inspect": "moim.inspect",
    "train": "moim.train.cli",
    "eval": "moim.eval.cli",
    "export": "moim.export.cli",
    "run": "moim.pipeline",
    "view": "moim.viewer.cli",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="moim",
        description="Make a robot arm imitate human arm motion (video/mocap -> retarget -> "
        "PPO in MJX -> evaluation).",
    )
    parser.add_argument("--version", action="version", version=f"moim {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as e:
            if e.name and e.name.startswith("moim"):
                continue  # stage not built in this checkout
            raise
        p = sub.add_parser(
            name,
            help=module.help,
            description=module.__doc__,
            formatter_class=argparse.RawDescriptionHelpFormatter,  # keep the examples' lines
        )
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 0
    return run_command(f"moim {args.command}", args._run, args)


def run_command(prog: str, run: Callable[[argparse.Namespace], int | None], args) -> int:
    """Run one command the way every moim entry point does: a bad MUJOCO_GL (which fails
    inside ``import mujoco``) checked first, a MoimError printed as one line (rc 2), Ctrl-C
    as "interrupted" (rc 130; see :func:`exit_with`)."""
    catch_lost_interrupts()
    try:
        check_gl_backend()
        return int(run(args) or 0)
    except MoimError as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # further Ctrl-Cs while exiting
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130


_next_unraisablehook = sys.__unraisablehook__


def _resend_lost_interrupt(unraisable) -> None:
    """``sys.unraisablehook``: a Ctrl-C that lands in a callback Python cannot raise from
    (e.g. JAX's gc callback) would be dropped with an "Exception ignored" traceback; send it
    again a moment later instead, so that it stops the command. Anything else goes to the
    hook that was there before."""
    if issubclass(unraisable.exc_type, KeyboardInterrupt):
        threading.Timer(0.05, os.kill, (os.getpid(), signal.SIGINT)).start()
        return
    _next_unraisablehook(unraisable)


def catch_lost_interrupts() -> None:
    global _next_unraisablehook
    if sys.unraisablehook is not _resend_lost_interrupt:
        _next_unraisablehook = sys.unraisablehook
        sys.unraisablehook = _resend_lost_interrupt


def exit_with(rc: int) -> NoReturn:
    """Exit a command process with ``rc``. After Ctrl-C (130) exit at once, without the
    interpreter's teardown: an interrupt during an XLA compile leaves native threads that can
    crash that teardown (a segfault, rc 139, after "interrupted"). Every output is written
    atomically and training saves whole checkpoints only, so nothing is left half-written."""
    if rc == 130:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    sys.exit(rc)


def entry() -> NoReturn:
    """The ``moim`` console script."""
    exit_with(main())


if __name__ == "__main__":
    entry()
