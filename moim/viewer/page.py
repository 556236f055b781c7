"""Self-contained HTML pages: styles, three.js, the replay script and its data inline.

A page written here opens from a plain file with no network and no server: everything it
needs is inside it (:func:`page_html`). The assets come from this package
(``moim/viewer/assets/``, provenance in its README.md).
"""

from __future__ import annotations

import html
import json
from functools import cache
from pathlib import Path
from typing import Any

ASSETS = Path(__file__).resolve().parent / "assets"
REPLAY_DATA_ID = "moim-replay-data"


@cache
def asset(name: str) -> str:
    """The text of one file of ``moim/viewer/assets/``."""
    return (ASSETS / name).read_text(encoding="utf-8")


def inline_script(code: str) -> str:
    """``code`` as an inline ``<script>``; refuses code that would end the element early."""
    if "</script" in code.lower():
        raise ValueError("inline script contains '</script', which would end it early")
    return f"<script>{code}</script>"


def json_script(obj: Any, element_id: str) -> str:
    """``obj`` as a JSON data block (``<`` escaped, so no string in it can end the block)."""
    text = json.dumps(obj, separators=(",", ":"), allow_nan=False).replace("<", "\\u003c")
    return f'<script type="application/json" id="{html.escape(element_id)}">{text}</script>'


def replay_markup(element_id: str = REPLAY_DATA_ID) -> str:
    """Where the replay goes on a page (replay.js fills it in)."""
    return f'<div class="moim-replay" data-replay="{html.escape(element_id)}"></div>'


def page_html(title: str, body: str, replay: dict[str, Any] | None = None) -> str:
    """A whole page: ``body`` (HTML) and, with ``replay`` (:func:`moim.viewer.scene.replay_json`),
    the data, three.js and the replay script for a :func:`replay_markup` inside ``body``."""
    scripts = ""
    if replay is not None:
        scripts = "\n".join(
            [
                json_script(replay, REPLAY_DATA_ID),
                inline_script(asset("three.min.js")),
                inline_script(asset("replay.js")),
            ]
        )
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{html.escape(title)}</title>\n"
        '<link rel="icon" href="data:,">\n'  # no favicon request, to a server or a folder
        f"<style>{asset('page.css')}</style>\n"
        f"</head><body><main>\n{body}\n</main>\n{scripts}\n</body></html>\n"
    )
