"""Open report.html in headless Chromium: did every image load, did the page log an error, are
the tables there; and a PNG screenshot of the whole page.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``: JSON
messages ending in NUL on file descriptors 3 and 4), so nothing beyond the standard library and
the browser is needed, no port is opened and no page script is added to the report. The page's
console and errors are recorded from the moment it starts loading (``Runtime`` and ``Log``
events), then the loaded DOM is asked about its images and tables.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import select
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sourcetrack.errors import InputError

#: Names the browser goes by (Debian: chromium); SOURCETRACK_CHROMIUM overrides.
BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
WINDOW_WIDTH_PX = 1280
#: The tallest screenshot taken (Chromium's own limit is about 16k pixels).
MAX_SCREENSHOT_HEIGHT_PX = 16000
TIMEOUT_S = 90.0

#: Asked of the loaded page: every image (loaded = complete with a decoded width) and table.
_PAGE_STATE_JS = """JSON.stringify({
  images: Array.from(document.images).map(i => ({
    loaded: i.complete && i.naturalWidth > 0, width: i.naturalWidth,
    alt: (i.alt || '').slice(0, 80)})),
  tables: Array.from(document.querySelectorAll('table')).map(t => ({
    caption: (t.caption ? t.caption.textContent : '').slice(0, 80),
    rows: t.tBodies.length ? t.tBodies[0].rows.length : 0,
    columns: t.tHead && t.tHead.rows.length ? t.tHead.rows[0].cells.length : 0})),
  title: document.title, height: document.documentElement.scrollHeight,
  ready: document.readyState})"""


def find_browser() -> str | None:
    """The Chromium executable, or None when there is none."""
    named = os.environ.get("SOURCETRACK_CHROMIUM")
    if named:
        return shutil.which(named) or (named if Path(named).is_file() else None)
    return next((p for p in map(shutil.which, BROWSERS) if p), None)


@dataclass
class PageCheck:
    """What the browser saw: images (each loaded or not), tables, console errors."""

    images: list[dict[str, Any]]
    tables: list[dict[str, Any]]
    console_errors: list[str]
    title: str
    height_px: int
    screenshot: Path | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def broken_images(self) -> list[dict[str, Any]]:
        return [i for i in self.images if not i["loaded"]]

    @property
    def ok(self) -> bool:
        return not self.broken_images and not self.console_errors

    def problems(self) -> list[str]:
        out = [f"image {k + 1} did not load ({i['alt'] or 'no alt text'})"
               for k, i in enumerate(self.images) if not i["loaded"]]
        return out + [f"console: {e}" for e in self.console_errors]


class _Pipe:
    """The DevTools protocol over Chromium's debugging pipe."""

    def __init__(self, browser: str, profile: Path) -> None:
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()
        # Above 9, so that putting them on 3 and 4 in the child cannot clobber one another.
        low = [to_child_r, from_child_w]
        hi = [fcntl.fcntl(fd, fcntl.F_DUPFD_CLOEXEC, 10) for fd in low]
        for fd in low:
            os.close(fd)
        args = [browser, "--headless", "--remote-debugging-pipe", "--no-sandbox",
                "--disable-gpu", "--no-first-run", "--no-default-browser-check",
                "--disable-extensions", "--disable-background-networking",
                "--hide-scrollbars", "--mute-audio", f"--user-data-dir={profile}",
                f"--window-size={WINDOW_WIDTH_PX},900", "about:blank"]

        def onto_3_and_4() -> None:  # in the child, before exec: dup2 leaves 3, 4 inheritable
            os.dup2(hi[0], 3)
            os.dup2(hi[1], 4)

        # close_fds=False: every other descriptor of ours is close-on-exec (PEP 446) and the
        # two set up above must survive the exec
        # its chatter goes to a file: a pipe nobody reads would fill and stall it
        self._stderr = open(profile / "stderr.txt", "w+b")  # noqa: SIM115 - closed in close
        self.proc = subprocess.Popen(args, preexec_fn=onto_3_and_4, close_fds=False,  # noqa: PLW1509
                                     stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                     stderr=self._stderr)
        for fd in hi:
            os.close(fd)
        self._buffer = b""
        self._next_id = 0
        self.events: list[dict[str, Any]] = []

    def send(self, method: str, params: dict[str, Any] | None = None,
             session: str | None = None, deadline: float = 0.0) -> dict[str, Any]:
        self._next_id += 1
        message: dict[str, Any] = {"id": self._next_id, "method": method,
                                   "params": params or {}}
        if session:
            message["sessionId"] = session
        os.write(self._to_child, json.dumps(message).encode() + b"\0")
        while True:
            reply = self._read(deadline)
            if reply.get("id") == self._next_id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error'].get('message', reply)}")
                return reply.get("result", {})
            self.events.append(reply)

    def wait_event(self, method: str, deadline: float) -> dict[str, Any]:
        for k, event in enumerate(self.events):
            if event.get("method") == method:
                return self.events.pop(k)
        while True:
            event = self._read(deadline)
            if event.get("method") == method:
                return event
            self.events.append(event)

    def _read(self, deadline: float) -> dict[str, Any]:
        while b"\0" not in self._buffer:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError("the browser did not answer in time")
            ready, _, _ = select.select([self._from_child], [], [], left)
            if not ready:
                continue
            chunk = os.read(self._from_child, 1 << 20)
            if not chunk:
                raise RuntimeError("the browser closed its debugging pipe")
            self._buffer += chunk
        message, self._buffer = self._buffer.split(b"\0", 1)
        return json.loads(message)

    def close(self) -> str:
        """Stop the browser (ours alone, by its process); its stderr, for a failure message."""
        for fd in (self._to_child, self._from_child):
            try:
                os.close(fd)
            except OSError:
                pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._stderr.seek(0)
        err = self._stderr.read()[-4000:]
        self._stderr.close()
        return err.decode("utf-8", "replace")


def _console_errors(events: list[dict[str, Any]]) -> list[str]:
    """Errors the page said: console.error/assert, uncaught exceptions, error log entries
    (a resource that failed to load, a blocked request, ...)."""
    out = []
    for ev in events:
        method, p = ev.get("method"), ev.get("params", {})
        if method == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append(" ".join(str(a.get("value", a.get("description", "")))
                                for a in p.get("args", [])))
        elif method == "Runtime.exceptionThrown":
            d = p.get("exceptionDetails", {})
            out.append(str(d.get("exception", {}).get("description") or d.get("text")))
        elif method == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            e = p["entry"]
            out.append(f"{e.get('text', '')} {e.get('url', '')}".strip())
    return [" ".join(e.split())[:300] for e in out]


def check_page(html: Path, screenshot: Path | None = None, browser: str | None = None,
               timeout_s: float = TIMEOUT_S) -> PageCheck:
    """Load ``html`` in headless Chromium and report what it saw; with ``screenshot``, write a
    PNG of the whole page there (atomically). ``InputError`` when there is no browser;
    RuntimeError / TimeoutError when the browser fails."""
    from sourcetrack.atomic import write_bytes_atomic

    browser = browser or find_browser()
    if browser is None:
        raise InputError("no Chromium found (" + ", ".join(BROWSERS) + "; or set "
                         "SOURCETRACK_CHROMIUM); on Debian: apt-get install chromium")
    html = Path(html).resolve()
    if not html.is_file():
        raise InputError("no such file", path=str(html))
    deadline = time.monotonic() + timeout_s
    with tempfile.TemporaryDirectory(prefix="sourcetrack-chromium-") as profile:
        pipe = _Pipe(browser, Path(profile))
        try:
            target = pipe.send("Target.createTarget", {"url": "about:blank"},
                               deadline=deadline)["targetId"]
            session = pipe.send("Target.attachToTarget", {"targetId": target, "flatten": True},
                                deadline=deadline)["sessionId"]
            for domain in ("Page", "Runtime", "Log"):
                pipe.send(f"{domain}.enable", session=session, deadline=deadline)
            pipe.send("Page.navigate", {"url": html.as_uri()}, session=session,
                      deadline=deadline)
            pipe.wait_event("Page.loadEventFired", deadline)
            state = json.loads(pipe.send(
                "Runtime.evaluate", {"expression": _PAGE_STATE_JS, "returnByValue": True},
                session=session, deadline=deadline)["result"]["value"])
            check = PageCheck(state["images"], state["tables"], [], state["title"],
                              int(state["height"]))
            if screenshot is not None:
                height = min(check.height_px, MAX_SCREENSHOT_HEIGHT_PX)
                if check.height_px > height:
                    check.notes.append(f"the page is {check.height_px} px tall; the screenshot "
                                       f"shows the first {height} px")
                pipe.send("Emulation.setDeviceMetricsOverride",
                          {"width": WINDOW_WIDTH_PX, "height": height, "deviceScaleFactor": 1,
                           "mobile": False}, session=session, deadline=deadline)
                shot = pipe.send("Page.captureScreenshot", {
                    "format": "png", "captureBeyondViewport": True,
                    "clip": {"x": 0, "y": 0, "width": WINDOW_WIDTH_PX, "height": height,
                             "scale": 1}}, session=session, deadline=deadline)
                write_bytes_atomic(screenshot, base64.b64decode(shot["data"]))
                check.screenshot = Path(screenshot)
            # events that came in while we asked (a late error) count too
            pipe.send("Runtime.evaluate", {"expression": "0"}, session=session,
                      deadline=deadline)
            check.console_errors = _console_errors(pipe.events)
            try:
                pipe.send("Browser.close", deadline=time.monotonic() + 5)
            except (RuntimeError, TimeoutError):
                pass  # it is closing; close() below waits for it
        except (RuntimeError, TimeoutError, KeyError, json.JSONDecodeError) as exc:
            err = pipe.close()
            said = " ".join(err.split())[-200:]
            raise RuntimeError(f"headless Chromium failed on {html}: {exc}"
                               + (f" ({said})" if said else "")) from None
        pipe.close()
    return check
