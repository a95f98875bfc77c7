"""A minimal Chrome DevTools Protocol client for the tests: headless Chromium driven over
``--remote-debugging-pipe`` (NUL-terminated JSON messages: Chromium reads them on its fd 3 and
writes its replies and events on fd 4), so no websocket or browser-automation package is needed.

Every wait has a deadline: a browser that does not answer raises :class:`CDPError`, never hangs.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import signal
import subprocess
import time
from pathlib import Path


class CDPError(RuntimeError):
    """Chromium answered with an error, did not answer in time, or exited."""


class Chromium:
    """Headless Chromium with one page attached (``with Chromium(...) as browser:``); the
    browser and all its child processes are killed on exit."""

    def __init__(self, exe: str, profile: Path, size: tuple[int, int], timeout: float = 60.0):
        self.timeout, self.size, self._id, self._buf = timeout, size, 0, b""
        # the child's fds 3 and 4 are dup'ed from these; keep them clear of 3 and 4 themselves
        r3, w3 = (fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 5) for fd in os.pipe())
        r4, w4 = (fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 5) for fd in os.pipe())
        self.log = profile.with_suffix(".log")
        profile.mkdir(parents=True, exist_ok=True)
        args = [
            exe,
            "--headless=new",
            "--no-sandbox",  # the tests run as root
            "--disable-gpu",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--no-first-run",
            "--disable-extensions",
            "--hide-scrollbars",
            f"--user-data-dir={profile}",
            f"--window-size={size[0]},{size[1]}",
            "--remote-debugging-pipe",
            "about:blank",
        ]
        log = open(self.log, "wb")
        try:
            self.proc = subprocess.Popen(
                args,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=log,
                close_fds=False,  # only 0-2 and the dup2'ed 3 and 4 are inheritable
                preexec_fn=lambda: (os.dup2(r3, 3), os.dup2(w4, 4)),
                start_new_session=True,  # its own process group, killed as one
            )
        except BaseException:
            for fd in (r3, w3, r4, w4):
                os.close(fd)
            raise
        finally:
            log.close()
        for fd in (r3, w4):
            os.close(fd)
        self._out, self._in = w3, r4
        try:
            self.session = self._attach()
        except BaseException:
            self.close()
            raise

    def _attach(self) -> str:
        deadline = time.monotonic() + self.timeout
        while True:
            pages = [
                t for t in self.send("Target.getTargets")["targetInfos"] if t["type"] == "page"
            ]
            if pages:
                break
            if time.monotonic() > deadline:
                raise CDPError("Chromium opened no page")
            time.sleep(0.1)
        attached = self.send("Target.attachToTarget", targetId=pages[0]["targetId"], flatten=True)
        return attached["sessionId"]

    def send(self, method: str, session: str | None = None, **params) -> dict:
        """Send one command (to the attached page unless ``session`` is given or it is a
        ``Target.`` / ``Browser.`` command) and return its result; events are skipped."""
        self._id += 1
        message = {"id": self._id, "method": method, "params": params}
        if session or not method.startswith(("Target.", "Browser.")):
            message["sessionId"] = session or self.session
        data = json.dumps(message).encode() + b"\0"
        while data:
            data = data[os.write(self._out, data) :]
        deadline = time.monotonic() + self.timeout
        while True:
            while b"\0" not in self._buf:
                left = deadline - time.monotonic()
                if left <= 0 or not select.select([self._in], [], [], left)[0]:
                    raise CDPError(f"{method}: no answer from Chromium in {self.timeout:.0f} s")
                chunk = os.read(self._in, 1 << 20)
                if not chunk:
                    raise CDPError(f"{method}: Chromium exited\n{self.log_tail()}")
                self._buf += chunk
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise CDPError(f"{method}: {reply['error']}")
                return reply["result"]

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page (promises awaited)."""
        result = self.send(
            "Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True
        )
        if "exceptionDetails" in result:
            raise CDPError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def wait_for(self, expression: str, what: str):
        """Poll ``expression`` until it is truthy and return it."""
        deadline = time.monotonic() + self.timeout
        while not (value := self.evaluate(expression)):
            if time.monotonic() > deadline:
                raise CDPError(f"waited {self.timeout:.0f} s for {what}")
            time.sleep(0.1)
        return value

    def screenshot(self) -> bytes:
        """The page as a PNG."""
        return base64.b64decode(self.send("Page.captureScreenshot", format="png")["data"])

    def log_tail(self, n: int = 2000) -> str:
        return self.log.read_bytes()[-n:].decode(errors="replace") if self.log.exists() else ""

    def close(self) -> None:
        self.timeout = 5.0
        try:
            if self.proc.poll() is None:
                self.send("Browser.close")
        except (CDPError, OSError):
            pass
        try:
            self.proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pass
        try:  # renderer, GPU and utility processes too
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait()
        for fd in (self._out, self._in):
            os.close(fd)

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
