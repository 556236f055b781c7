"""A local HTTP server for one page: 127.0.0.1 only, read-only, until Ctrl-C."""

from __future__ import annotations

import os
import sys
import threading
import webbrowser
from functools import partial
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

from moim.errors import InputError

HOST = "127.0.0.1"


class _Handler(SimpleHTTPRequestHandler):
    """``/`` is the page; other paths are files under the folder (if any), read-only."""

    def __init__(self, *args, page: bytes, folder: Path | None, **kwargs):
        self.page = page
        self.folder = folder
        super().__init__(*args, directory=str(folder or Path.cwd()), **kwargs)

    def do_GET(self) -> None:  # noqa: N802 (http.server's name)
        path = self.path.split("?", 1)[0].split("#", 1)[0]
        if path in ("/", "/index.html", "/report.html"):
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(self.page)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(self.page)
        elif self.folder is None:
            self.send_error(404, "only the replay page is served")
        else:
            super().do_GET()  # files of the folder; SimpleHTTPRequestHandler refuses '..'

    def do_HEAD(self) -> None:  # noqa: N802
        self.send_error(405)

    def log_message(self, format: str, *args) -> None:  # noqa: A002 (the base class's name)
        pass  # quiet: the one line that matters is the address


def make_server(page: bytes, folder: Path | None, port: int = 0) -> ThreadingHTTPServer:
    """A server on 127.0.0.1:``port`` (0: a free one) for ``page``, not yet serving."""
    handler = partial(_Handler, page=page, folder=folder)
    try:
        return ThreadingHTTPServer((HOST, port), handler)
    except OSError as e:
        raise InputError(None, f"cannot listen on {HOST}:{port}: {e.strerror or e}") from None


def has_display() -> bool:
    """Can a graphical browser open here? (Linux without X11/Wayland cannot.)"""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def _open(url: str) -> None:
    if not webbrowser.open(url):
        print("moim view: no browser found here; open the address above", file=sys.stderr)


def serve(
    page: bytes, folder: Path | None, what: str, port: int = 0, open_browser: bool = True
) -> int:
    """Serve ``page`` until Ctrl-C (the caller turns that into rc 130); print its address."""
    server = make_server(page, folder, port)
    url = f"http://{HOST}:{server.server_address[1]}/"
    print(f"moim view: {what}", flush=True)
    print(f"moim view: serving {url} (Ctrl-C to stop)", flush=True)
    if open_browser:
        if has_display():
            # in a thread: a browser that runs in the terminal must not hold the server up
            threading.Thread(target=_open, args=(url,), daemon=True).start()
        else:
            print(
                "moim view: no display here (DISPLAY/WAYLAND_DISPLAY unset): open the address "
                "in a browser, e.g. through ssh -L PORT:127.0.0.1:PORT",
                file=sys.stderr,
            )
    try:
        server.serve_forever(poll_interval=0.2)
    finally:
        server.server_close()
    return 0
