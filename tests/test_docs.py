"""The documentation (README.md, docs/*.md): what it shows works, and its links resolve.

A fenced shell block whose info string holds ``runnable`` (```` ```bash runnable ````) is run:
each page's runnable blocks in order, in one temporary folder that links ``data/`` and
``assets/`` of the repository (so a block may read what an earlier one on the page wrote),
``moim`` and ``python`` those of the test's interpreter. ``slow`` beside it marks a block of
more than ~20 s on the 2-core CPU, and its page's test slow. The other shell blocks are shown,
not run (training, a GPU, minutes): their ``moim ...`` and ``python -m moim.train|eval ...``
commands must parse with the commands' own parsers, the scripts they name must exist, and
their ``make`` targets must be the Makefile's.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
SHELLS = ("bash", "sh", "shell", "console")
RUNNABLE_TIMEOUT_S = 600  # a block, on a loaded 2-core CPU
# size targets [bytes] of issue 61: a README read in five minutes, pages of one concern
MAX_BYTES = {"README.md": 8_000, "BENCHMARKS.md": 40_000, "docs": 10_000}
# pages linked before they exist: other work provides them (the report page, the export page)
PENDING = {"docs/report.md", "docs/report.png", "docs/deploy.md"}


@dataclass(frozen=True)
class Block:
    page: Path
    line: int  # of the opening fence, 1-based
    words: tuple[str, ...]  # the info string: language first
    text: str

    @property
    def shell(self) -> bool:
        return bool(self.words) and self.words[0] in SHELLS

    @property
    def runnable(self) -> bool:
        return self.shell and "runnable" in self.words

    def where(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def fenced_blocks(page: Path) -> list[Block]:
    """The fenced code blocks of a Markdown page, indented ones (in lists) dedented."""
    blocks, lines = [], page.read_text().splitlines()
    i = 0
    while i < len(lines):
        m = re.match(r"^(\s*)(```+)(.*)$", lines[i])
        if not m:
            i += 1
            continue
        indent, fence, words = len(m[1]), m[2], tuple(m[3].split())
        body, j = [], i + 1
        while j < len(lines) and lines[j].strip() != fence:
            body.append(lines[j][indent:] if lines[j][:indent].isspace() else lines[j].lstrip())
            j += 1
        blocks.append(Block(page, i + 1, words, "\n".join(body)))
        i = j + 1
    return blocks


def commands(text: str) -> list[list[str]]:
    """The commands of a shell block, as argument lists: continuation lines joined, comments,
    ``VAR=value`` prefixes and ``$(...)`` substitutions (as one word) taken out."""
    out = []
    for line in re.sub(r"\\\n\s*", " ", text).splitlines():
        line = re.sub(r"\$\([^)]*\)", "SUBSTITUTED", line)
        words = shlex.split(line, comments=True)
        while words and re.match(r"^[A-Z_][A-Z0-9_]*=", words[0]):
            words.pop(0)
        if words:
            out.append(words)
    return out


def all_blocks() -> list[Block]:
    return [b for page in PAGES for b in fenced_blocks(page)]


def _page_param(page: Path):
    blocks = [b for b in fenced_blocks(page) if b.runnable]
    slow = [pytest.mark.slow] if any("slow" in b.words for b in blocks) else []
    return pytest.param(page, marks=slow, id=str(page.relative_to(ROOT)))


RUNNABLE_PAGES = [_page_param(p) for p in PAGES if any(b.runnable for b in fenced_blocks(p))]


def test_the_docs_mark_blocks_runnable():
    assert len(RUNNABLE_PAGES) >= 5, [p.id for p in RUNNABLE_PAGES]


@pytest.mark.parametrize("page", RUNNABLE_PAGES)
def test_runnable_blocks_run(page, tmp_path):
    for name in ("data", "assets"):
        (tmp_path / name).symlink_to(ROOT / name)
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    env["MPLBACKEND"] = "Agg"
    for block in (b for b in fenced_blocks(page) if b.runnable):
        done = subprocess.run(
            ["bash", "-e", "-o", "pipefail", "-c", block.text],
            cwd=tmp_path,
            env=env,
            capture_output=True,
            text=True,
            timeout=RUNNABLE_TIMEOUT_S,
        )
        assert done.returncode == 0, (
            f"{block.where()}: exit {done.returncode}\n{block.text}\n"
            f"--- stdout\n{done.stdout[-3000:]}\n--- stderr\n{done.stderr[-3000:]}"
        )


def _make_targets() -> set[str]:
    text = (ROOT / "Makefile").read_text()
    return {m[1] for m in re.finditer(r"^([A-Za-z][\w-]*):", text, re.MULTILINE)}


def _check_command(words: list[str], where: str) -> None:
    """A shown command's arguments parse (moim's), its script exists, its target is made."""
    from moim.cli import build_parser

    prog, args = words[0], words[1:]
    if prog == "python" and args[:2] in (["-m", "moim.train"], ["-m", "moim.eval"]):
        prog, args = "moim", [args[1].split(".")[1], *args[2:]]
    if prog == "moim":
        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            try:
                build_parser().parse_args(args)
            except SystemExit as e:
                assert e.code == 0, f"{where}: moim {shlex.join(args)} does not parse"
    elif prog in ("python", "bash") and args and args[0].endswith((".py", ".sh")):
        assert (ROOT / args[0]).is_file(), f"{where}: {args[0]} does not exist"
    elif prog == "make":
        targets = [a for a in args if "=" not in a and not a.startswith("-")]
        unknown = set(targets) - _make_targets()
        assert not unknown, f"{where}: make {', '.join(sorted(unknown))}: no such target"


def test_shown_commands_parse_and_name_what_exists():
    shown = [b for b in all_blocks() if b.shell and not b.runnable]
    assert shown
    for block in shown:
        for words in commands(block.text):
            _check_command(words, block.where())


def test_commands_are_split_as_a_shell_would():
    text = "A=1 moim run x \\\n  --out y   # all stages\npython -m moim.train --reference $(python b.py refs)"
    assert commands(text) == [
        ["moim", "run", "x", "--out", "y"],
        ["python", "-m", "moim.train", "--reference", "SUBSTITUTED"],
    ]


def github_anchor(heading: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading).strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


def without_code_blocks(text: str) -> str:
    """``text`` with its fenced blocks blanked (their lines kept, empty)."""
    fenced = r"^\s*```.*?^\s*```"
    return re.sub(fenced, lambda m: "\n" * m[0].count("\n"), text, flags=re.M | re.S)


def without_code(text: str) -> str:
    """``text`` without its fenced blocks and inline code."""
    return re.sub(r"`[^`\n]*`", "", without_code_blocks(text))


def anchors(page: Path) -> set[str]:
    """The heading anchors of a page (a repeated heading's get -1, -2, ...)."""
    found: set[str] = set()
    counts: dict[str, int] = {}
    for m in re.finditer(r"^#{1,6}\s+(.+?)\s*$", without_code_blocks(page.read_text()), re.M):
        slug = github_anchor(m[1])
        n = counts.get(slug, 0)
        counts[slug] = n + 1
        found.add(f"{slug}-{n}" if n else slug)
    return found


def test_github_anchors():
    assert github_anchor("Second arm: the Franka Panda") == "second-arm-the-franka-panda"
    assert github_anchor("Training on CPU (`make train`)") == "training-on-cpu-make-train"


def links(page: Path) -> list[tuple[int, str]]:
    """(line, target) of each inline link and image outside code."""
    lines = without_code(page.read_text()).splitlines()
    pattern = r"!?\[[^\]]*\]\(([^)\s]+)[^)]*\)"
    return [(n, m[1]) for n, line in enumerate(lines, 1) for m in re.finditer(pattern, line)]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_resolve(page):
    for line, target in links(page):
        if re.match(r"^[a-z]+:", target):
            continue  # https:, mailto:
        path, _, anchor = target.partition("#")
        dest = (page.parent / path).resolve() if path else page
        rel = dest.relative_to(ROOT).as_posix() if dest.is_relative_to(ROOT) else str(dest)
        if rel in PENDING and not dest.exists():
            continue
        assert dest.exists() and dest.is_relative_to(ROOT), f"{page.name}:{line}: {target}"
        if anchor and dest.suffix == ".md":
            assert anchor in anchors(dest), f"{page.name}:{line}: no heading #{anchor} in {rel}"


def test_every_docs_page_is_linked_from_the_readme():
    linked = {(ROOT / t.partition("#")[0]).resolve() for _, t in links(ROOT / "README.md")}
    for page in PAGES[1:]:
        assert page in linked, f"README.md does not link {page.relative_to(ROOT)}"


def test_pages_keep_their_size_targets():
    assert (ROOT / "README.md").stat().st_size <= MAX_BYTES["README.md"]
    assert (ROOT / "BENCHMARKS.md").stat().st_size <= MAX_BYTES["BENCHMARKS.md"]
    for page in PAGES[1:]:
        assert page.stat().st_size <= MAX_BYTES["docs"], page.name
