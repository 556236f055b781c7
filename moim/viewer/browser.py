"""A headless Chromium driven over its DevTools protocol: for tests, benchmarks and screenshots.

Not needed to open a report (any browser does that). Needs a Chromium (Debian's ``chromium``,
which ``make setup`` installs as root; :func:`find_chromium`) and the ``websockets`` package
(the ``dev`` extra). WebGL runs on the CPU there: ``--use-gl=swiftshader
--enable-unsafe-swiftshader``.

    with Chromium() as b:
        b.navigate(Path("out/report.html").absolute().as_uri())
        b.wait_for("window.moimReplay && window.moimReplay.framesDrawn > 0")
        png = b.screenshot()
        assert not b.console_errors()
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path
from typing import Any

from moim.errors import MoimError

CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
FLAGS = (
    "--headless",
    "--no-sandbox",  # as root, and in containers without user namespaces
    "--use-gl=swiftshader",  # WebGL on the CPU
    "--enable-unsafe-swiftshader",
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-extensions",
    "--disable-background-networking",
    "--hide-scrollbars",
    "--mute-audio",
)


class BrowserError(MoimError):
    """Chromium could not be started or driven; the message says why."""


def find_chromium() -> str | None:
    """The Chromium to use: ``$MOIM_CHROMIUM``, else the first of :data:`CHROMIUM_NAMES` on PATH."""
    env = os.environ.get("MOIM_CHROMIUM")
    if env:
        return env if shutil.which(env) else None
    return next((p for p in map(shutil.which, CHROMIUM_NAMES) if p), None)


class Chromium:
    """One headless Chromium with one page, closed on exit of the ``with`` block."""

    def __init__(self, width: int = 1280, height: int = 900, executable: str | None = None):
        self.width, self.height = width, height  # viewport [CSS px]
        self.executable = executable or find_chromium()
        self.events: list[dict[str, Any]] = []
        self._id = 0
        self._proc: subprocess.Popen | None = None
        self._ws = None
        self._profile: str | None = None
        self._stack = ExitStack()

    # ---- life cycle ----------------------------------------------------------------------
    def __enter__(self) -> Chromium:
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def start(self, timeout_s: float = 30.0) -> None:
        from websockets.sync.client import connect

        if self.executable is None:
            raise BrowserError(f"no Chromium found (looked for {', '.join(CHROMIUM_NAMES)})")
        self._profile = tempfile.mkdtemp(prefix="moim-chromium-")
        log = open(Path(self._profile) / "chromium.log", "wb")  # noqa: SIM115 (closed with the process)
        self._proc = subprocess.Popen(
            [
                self.executable,
                *FLAGS,
                "--remote-debugging-port=0",
                f"--user-data-dir={self._profile}",
                f"--window-size={self.width},{self.height}",
                "about:blank",
            ],
            stdout=log,
            stderr=log,
            start_new_session=True,  # its own process group: close() ends all of it
        )
        log.close()
        port_file = Path(self._profile) / "DevToolsActivePort"
        deadline = time.monotonic() + timeout_s
        while not (port_file.is_file() and len(port_file.read_text().split()) >= 2):
            if self._proc.poll() is not None or time.monotonic() > deadline:
                tail = (Path(self._profile) / "chromium.log").read_text(errors="replace")[-800:]
                self.close()
                raise BrowserError(f"Chromium did not start ({self.executable}): {tail.strip()}")
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        page = self._page_url(port, deadline)
        # legacy=False: a context manager (websockets' coming default), closed in close()
        self._ws = self._stack.enter_context(
            connect(page, max_size=None, open_timeout=timeout_s, legacy=False)
        )
        for domain in ("Page", "Runtime", "Log"):
            self.send(f"{domain}.enable")
        self.send(
            "Emulation.setDeviceMetricsOverride",
            width=self.width,
            height=self.height,
            deviceScaleFactor=1,
            mobile=False,
        )

    @staticmethod
    def _page_url(port: int, deadline: float) -> str:
        from urllib.request import urlopen

        while True:
            with urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
            if time.monotonic() > deadline:
                raise BrowserError("Chromium started but opened no page")
            time.sleep(0.05)

    def close(self) -> None:
        self._stack.close()  # the DevTools connection
        self._ws = None
        if self._proc is not None:
            if self._proc.poll() is None:
                try:
                    os.killpg(self._proc.pid, signal.SIGTERM)  # the group this object started
                    self._proc.wait(timeout=10)
                except (ProcessLookupError, subprocess.TimeoutExpired):
                    if self._proc.poll() is None:
                        os.killpg(self._proc.pid, signal.SIGKILL)
                        self._proc.wait(timeout=10)
            self._proc = None
        if self._profile is not None:
            shutil.rmtree(self._profile, ignore_errors=True)
            self._profile = None

    # ---- protocol ------------------------------------------------------------------------
    def send(self, method: str, timeout_s: float = 60.0, **params: Any) -> dict[str, Any]:
        """One DevTools command; events that arrive meanwhile go to :attr:`events`."""
        if self._ws is None:
            raise BrowserError("Chromium is not running")
        self._id += 1
        self._ws.send(json.dumps({"id": self._id, "method": method, "params": params}))
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise BrowserError(f"no answer to {method} within {timeout_s:g} s")
            try:
                msg = json.loads(self._ws.recv(timeout=left))
            except TimeoutError:
                continue
            if msg.get("id") == self._id:
                if "error" in msg:
                    raise BrowserError(f"{method}: {msg['error'].get('message', msg['error'])}")
                return msg.get("result", {})
            if "method" in msg:
                self.events.append(msg)

    def navigate(self, url: str, timeout_s: float = 60.0) -> None:
        """Open ``url`` and wait for its load event."""
        n = len(self.events)
        self.send("Page.navigate", url=url)
        deadline = time.monotonic() + timeout_s
        while not any(e["method"] == "Page.loadEventFired" for e in self.events[n:]):
            if time.monotonic() > deadline:
                raise BrowserError(f"{url} did not load within {timeout_s:g} s")
            self.evaluate("0")  # receives the pending events

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression (promises awaited), as JSON."""
        res = self.send(
            "Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True
        )
        if "exceptionDetails" in res:
            d = res["exceptionDetails"]
            raise BrowserError(
                f"{expression!r} threw: {d.get('exception', {}).get('description', d)}"
            )
        return res.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout_s: float = 30.0, poll_s: float = 0.05) -> Any:
        """Poll until ``expression`` is truthy; its value."""
        deadline = time.monotonic() + timeout_s
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise BrowserError(f"{expression!r} still false after {timeout_s:g} s")
            time.sleep(poll_s)

    def screenshot(self, full_page: bool = False) -> bytes:
        """The viewport (or the whole page) as PNG bytes."""
        params: dict[str, Any] = {"format": "png"}
        if full_page:
            w, h = self.evaluate(
                "[document.documentElement.scrollWidth, document.documentElement.scrollHeight]"
            )
            params.update(
                captureBeyondViewport=True,
                clip={"x": 0, "y": 0, "width": w, "height": h, "scale": 1},
            )
        return base64.b64decode(self.send("Page.captureScreenshot", **params)["data"])

    def click(self, x: float, y: float) -> None:
        """A left click at viewport point (x, y) [CSS px], as a user's mouse makes it."""
        for kind in ("mouseMoved", "mousePressed", "mouseReleased"):
            extra = {} if kind == "mouseMoved" else {"button": "left", "clickCount": 1}
            self.send("Input.dispatchMouseEvent", type=kind, x=x, y=y, **extra)

    def cpu_seconds(self) -> float:
        """CPU time [s] used so far by this Chromium's processes (all of its process group;
        Linux ``/proc``; 0 where that cannot be read)."""
        if self._proc is None:
            return 0.0
        total = 0
        for entry in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = entry.read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue  # ended meanwhile
            if int(fields[2]) == self._proc.pid:  # pgrp: the group start() made
                total += int(fields[11]) + int(fields[12])  # utime + stime [ticks]
        return total / os.sysconf("SC_CLK_TCK")

    def console_errors(self) -> list[str]:
        """Console errors, uncaught exceptions and browser-logged errors so far, one line each."""
        out = []
        for e in self.events:
            p = e.get("params", {})
            if e["method"] == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
                out.append(
                    "console: "
                    + " ".join(str(a.get("value", a.get("description"))) for a in p.get("args", []))
                )
            elif e["method"] == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                out.append(
                    "exception: " + str(d.get("exception", {}).get("description", d.get("text")))
                )
            elif e["method"] == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
                out.append(f"log: {p['entry'].get('text')} ({p['entry'].get('url', '')})")
        return out
