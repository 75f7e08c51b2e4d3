"""A minimal client of Chromium's DevTools protocol, for the QA report's browser test and the
report-opening benchmark (benchmarks/qa_report_open.py).

Chromium is driven over ``--remote-debugging-pipe`` (fds 3 and 4, NUL-terminated JSON) with the
standard library only: the protocol's Network events list every request a page made, which a
DOM dump could not show, and its Performance domain gives a page's heap and node counts.
"""

from __future__ import annotations

import fcntl
import json
import os
import select
import shutil
import subprocess
import time
from pathlib import Path
from typing import Any

CHROMIUM_CANDIDATES = ("/usr/bin/chromium", "chromium", "chromium-browser")
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--remote-debugging-pipe")
VIEWPORT = (1280, 1400)        # (w, h) of the screenshot
DEADLINE_S = 25                # default for the whole browser session; the test must stay well under 30 s
PIPE_IN, PIPE_OUT = 3, 4       # fds Chromium reads commands from and writes replies to


def find_chromium() -> str | None:
    for candidate in CHROMIUM_CANDIDATES:
        path = shutil.which(candidate)
        if path:
            return path
    return None


class DevTools:
    """A minimal DevTools-protocol client over Chromium's debugging pipe."""

    def __init__(self, chromium: str, profile: Path, deadline_s: float = DEADLINE_S):
        to_chrome_r, self._to_chrome = os.pipe()
        self._from_chrome, from_chrome_w = os.pipe()

        def place_pipes() -> None:   # in the child: put the pipe ends at fds 3 and 4
            high_in = fcntl.fcntl(to_chrome_r, fcntl.F_DUPFD, 10)
            high_out = fcntl.fcntl(from_chrome_w, fcntl.F_DUPFD, 10)
            os.dup2(high_in, PIPE_IN)
            os.dup2(high_out, PIPE_OUT)

        self.process = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", "about:blank"],
                                        pass_fds=(PIPE_IN, PIPE_OUT), preexec_fn=place_pipes,
                                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._buffer = b""
        self._next_id = 0
        self.events: list[dict[str, Any]] = []
        self.deadline_s = deadline_s
        self.deadline = time.monotonic() + deadline_s

    def _message(self) -> dict[str, Any]:
        while b"\0" not in self._buffer:
            left = self.deadline - time.monotonic()
            ready, _, _ = select.select([self._from_chrome], [], [], max(0.0, left))
            if not ready:
                raise TimeoutError(f"no reply from Chromium within {self.deadline_s:g} s")
            chunk = os.read(self._from_chrome, 1 << 16)
            if not chunk:
                raise ConnectionError("Chromium closed the debugging pipe")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def call(self, method: str, params: dict[str, Any] | None = None,
             session: str | None = None) -> dict[str, Any]:
        self._next_id += 1
        command: dict[str, Any] = {"id": self._next_id, "method": method, "params": params or {}}
        if session:
            command["sessionId"] = session
        os.write(self._to_chrome, json.dumps(command).encode() + b"\0")
        while True:
            message = self._message()
            if message.get("id") == self._next_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message["result"]
            self.events.append(message)

    def wait_for(self, method: str, since: int = 0, state: str | None = None) -> dict[str, Any]:
        """The first event ``method`` from ``events[since]`` on (with ``params.state``, if given)."""
        def wanted(event: dict[str, Any]) -> bool:
            return event.get("method") == method and (state is None or event["params"].get("state") == state)

        for event in self.events[since:]:
            if wanted(event):
                return event
        while True:
            message = self._message()
            self.events.append(message)
            if wanted(message):
                return message

    def close(self) -> None:
        try:
            self.call("Browser.close")
        except (OSError, RuntimeError, TimeoutError, ConnectionError):
            pass
        try:
            self.process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()
        os.close(self._to_chrome)
        os.close(self._from_chrome)


def open_page(browser: DevTools, url: str) -> str:
    """A new tab showing ``url`` (loaded), with network events on; returns its session id."""
    target = browser.call("Target.createTarget", {"url": "about:blank"})["targetId"]
    session = browser.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
    browser.call("Network.enable", session=session)
    browser.call("Page.enable", session=session)
    browser.call("Emulation.setDeviceMetricsOverride", {"width": VIEWPORT[0], "height": VIEWPORT[1],
                                                        "deviceScaleFactor": 1, "mobile": False}, session)
    since = len(browser.events)
    browser.call("Page.navigate", {"url": url}, session)
    browser.wait_for("Page.loadEventFired", since)
    return session


def evaluate(browser: DevTools, session: str, expression: str) -> Any:
    """The value of a page expression (a promise is awaited); a script error fails the test."""
    reply = browser.call("Runtime.evaluate", {"expression": expression, "returnByValue": True,
                                              "awaitPromise": True}, session)
    if "exceptionDetails" in reply:
        raise RuntimeError(f"page script failed: {reply['exceptionDetails']}")
    return reply["result"].get("value")
