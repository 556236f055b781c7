"""``moim view OUT_DIR | FILE.npz``: the 3D replay in the browser, from a local server.

``OUT_DIR`` is an evaluation folder (``python -m moim.eval --out``, or a ``moim run`` folder,
whose ``eval/`` is used): its ``report.html`` is served, or made from its ``metrics.json`` and
``rollouts/`` when an older moim wrote none. ``FILE.npz`` is any reference
(``moim.reference_motion``: the robot at its joint angles beside the person) or rollout
(``moim.rollout``: the robot, its reference as a ghost, and the person when the reference is
found: ``--reference``, else the file its ``meta`` names).

The server listens on 127.0.0.1 only, serves that one page (and, for a folder, the files
beside it, e.g. its MP4s) and runs until Ctrl-C; the browser is opened on it unless
``--no-browser``, which prints the address only (e.g. to forward it with ``ssh -L``). A
report needs no server (open ``report.html`` itself); this is for a person at a desktop.

Examples::

    moim view runs/eval/iiwa14_improved_general
    moim view out/sample                       # a moim run folder
    moim view data/samples/seed/sample_video_reference_improved.npz
    moim view rollout.npz --reference ref.npz --no-browser --port 8765
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from moim.errors import ConfigError, InputError

help = "open the 3D replay of an evaluation, a reference or a rollout in the browser"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("target", type=Path, metavar="OUT_DIR|FILE.npz", help="what to replay")
    p.add_argument(
        "--reference",
        type=Path,
        default=None,
        metavar="REF.npz",
        help="the reference of a rollout file (draws the person; default: the one its meta "
        "names, where that file exists)",
    )
    p.add_argument(
        "--robot",
        default=None,
        help="robot of a rollout file, as python -m moim.eval --rollout takes it (default "
        "iiwa14); a reference of another robot is refused",
    )
    p.add_argument("--source-video", type=Path, default=None, help="show this video in step")
    p.add_argument("--port", type=int, default=0, help="port on 127.0.0.1 (default: a free one)")
    p.add_argument(
        "--no-browser", action="store_true", help="print the address instead of opening a browser"
    )


def run(args: argparse.Namespace) -> int:
    from moim.viewer.server import serve

    if not 0 <= args.port <= 65535:
        raise ConfigError(f"--port must be in 0..65535, got {args.port}")
    if args.source_video is not None and not args.source_video.is_file():
        raise InputError(args.source_video, "source video does not exist")
    page, folder, what = load_target(args)
    return serve(page, folder, what, port=args.port, open_browser=not args.no_browser)


def load_target(args: argparse.Namespace) -> tuple[bytes, Path | None, str]:
    """(the page, the folder served beside it or None, what it shows) for ``args.target``."""
    t: Path = args.target
    if t.is_dir():
        return _folder_page(t)
    if not t.exists():
        raise InputError(t, "does not exist (expected an evaluation folder or a moim .npz file)")
    if args.reference is not None and args.reference.suffix != ".npz":
        raise InputError(args.reference, "expected a reference .npz file")
    from moim.viewer.replay import file_page

    return file_page(t, args.reference, args.robot, args.source_video), None, str(t)


def _folder_page(folder: Path) -> tuple[bytes, Path, str]:
    from moim.eval.report_page import PAGE, page_from_folder

    for d in (folder, folder / "eval"):  # an evaluation folder, or a moim run folder
        if (d / PAGE).is_file():
            return (d / PAGE).read_bytes(), d, str(d / PAGE)
        if (d / "metrics.json").is_file():
            return page_from_folder(d).encode("utf-8"), d, f"{d} (made from metrics.json)"
    raise InputError(
        folder,
        "no report.html or metrics.json here or in eval/ (expected the --out folder of "
        "python -m moim.eval, or a moim run folder)",
    )


def main(argv: list[str] | None = None) -> int:
    from moim.cli import main as cli_main

    return cli_main(["view", *(sys.argv[1:] if argv is None else argv)])
