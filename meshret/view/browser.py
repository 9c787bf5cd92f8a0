"""Headless Chromium over the DevTools protocol: load the viewer's page, act on it, take a screenshot.

Used by the browser test and by ``meshret view --screenshot``. A dozen DevTools commands over one
websocket (the ``websockets`` package, which viser depends on) are all that is needed, so no browser
automation library (playwright, selenium) is required: they would either download their own browser
build (not possible offline) or need a matching driver; this drives the system ``chromium``.
WebGL runs on SwiftShader (software), so no GPU or display is needed.
"""

from __future__ import annotations

import base64
import itertools
import json
import os
import shutil
import subprocess
import tempfile
import time
import urllib.request
from pathlib import Path

from ..errors import MeshretError

CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")


def find_chromium() -> str | None:
    """The Chromium executable (``$MESHRET_CHROMIUM`` or the first of :data:`CANDIDATES` on PATH)."""
    env = os.environ.get("MESHRET_CHROMIUM")
    if env:
        return env if Path(env).exists() else shutil.which(env)
    return next((p for p in map(shutil.which, CANDIDATES) if p), None)


class Browser:
    """One headless Chromium with one page.

    Args:
        width, height: the window, px.
        executable: the browser (default :func:`find_chromium`).
        timeout: seconds to wait for the browser to start.
    """

    def __init__(self, width: int = 1280, height: int = 720, executable: str | None = None, timeout: float = 60.0):
        from websockets.sync.client import connect

        exe = executable or find_chromium()
        if exe is None:
            raise MeshretError("no Chromium found (apt-get install chromium, or set MESHRET_CHROMIUM)")
        self._profile = tempfile.mkdtemp(prefix="meshret-chromium-")
        args = [exe, "--headless=new", "--no-sandbox", "--disable-gpu-sandbox", "--no-first-run",
                "--no-default-browser-check", "--disable-extensions", "--disable-background-networking",
                "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
                "--disable-dev-shm-usage", "--hide-scrollbars", "--mute-audio",
                f"--window-size={width},{height}", "--remote-debugging-port=0", f"--user-data-dir={self._profile}",
                "about:blank"]
        self._proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port_file = Path(self._profile) / "DevToolsActivePort"
        deadline = time.monotonic() + timeout
        while not port_file.exists() or not port_file.read_text().strip():
            if self._proc.poll() is not None or time.monotonic() > deadline:
                self.close()
                raise MeshretError(f"{exe}: Chromium did not start (exit {self._proc.returncode})")
            time.sleep(0.1)
        port = int(port_file.read_text().split()[0])
        pages = json.loads(urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10).read())
        page = next(p for p in pages if p.get("type") == "page")
        self._ws = connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=timeout)
        self._ids = itertools.count(1)
        self.width, self.height = width, height
        self.send("Page.enable")
        self.send("Runtime.enable")
        # the page gets exactly width x height (the headless window keeps some of it for itself)
        self.send("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)

    def send(self, method: str, timeout: float = 180.0, **params) -> dict:
        """One DevTools command; its result (events arriving meanwhile are dropped)."""
        i = next(self._ids)
        self._ws.send(json.dumps({"id": i, "method": method, "params": params}))
        deadline = time.monotonic() + timeout
        while True:
            msg = json.loads(self._ws.recv(timeout=max(deadline - time.monotonic(), 0.01)))
            if msg.get("id") == i:
                if "error" in msg:
                    raise MeshretError(f"Chromium {method}: {msg['error'].get('message')}")
                return msg.get("result", {})

    def goto(self, url: str) -> None:
        self.send("Page.navigate", url=url)

    def evaluate(self, expression: str):
        """The value of a JavaScript expression in the page."""
        r = self.send("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise MeshretError(f"page script failed: {r['exceptionDetails'].get('text')}")
        return r.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout: float = 60.0, interval: float = 0.25):
        """Poll a JavaScript expression until it is truthy; its value (raises on timeout)."""
        deadline = time.monotonic() + timeout
        while True:
            value = self.evaluate(expression)
            if value:
                return value
            if time.monotonic() > deadline:
                raise MeshretError(f"timed out after {timeout:g} s waiting for {expression!r} in the page")
            time.sleep(interval)

    def click(self, x: float, y: float) -> None:
        for kind in ("mousePressed", "mouseReleased"):
            self.send("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)

    def key(self, key: str, code: str | None = None, key_code: int | None = None) -> None:
        """Press and release one key (``ArrowRight``, ``End``, ...)."""
        codes = {"ArrowRight": 39, "ArrowLeft": 37, "ArrowUp": 38, "ArrowDown": 40, "Home": 36, "End": 35}
        kc = key_code if key_code is not None else codes.get(key, 0)
        for kind in ("keyDown", "keyUp"):
            self.send("Input.dispatchKeyEvent", type=kind, key=key, code=code or key, windowsVirtualKeyCode=kc,
                      nativeVirtualKeyCode=kc)

    def screenshot(self) -> bytes:
        """A PNG of the page as it is now."""
        return base64.b64decode(self.send("Page.captureScreenshot", format="png")["data"])

    def close(self) -> None:
        ws = getattr(self, "_ws", None)
        if ws is not None:
            try:
                ws.close()
            except Exception:  # noqa: BLE001 - closing a dead socket
                pass
        if self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


#: JavaScript: the viewer's canvas has been drawn (a WebGL canvas with a size)
SCENE_READY = """(() => { const c = [...document.querySelectorAll('canvas')].some(c => c.width > 200 && c.height > 200);
  return c && document.body.innerText.includes('Frame'); })()"""
#: JavaScript: remove toasts (viser's "software WebGL" notice) so they do not cover the scene
HIDE_NOTICES = """(() => { let n = 0; document.querySelectorAll('.mantine-Notification-root, .mantine-Notifications-root')
  .forEach(e => { e.remove(); n++; }); return n; })()"""
#: JavaScript: the frame slider (the first slider of the panel): its track's box, value and maximum
FRAME_SLIDER = """(() => { const s = document.querySelectorAll('[role="slider"]');
  if (!s.length) return null; const t = s[0].closest('.mantine-Slider-trackContainer') || s[0].parentElement;
  const r = t.getBoundingClientRect(); if (r.width < 10) return null;
  return {x: r.x, y: r.y + r.height / 2, width: r.width, value: Number(s[0].getAttribute('aria-valuenow')),
          min: Number(s[0].getAttribute('aria-valuemin')), max: Number(s[0].getAttribute('aria-valuemax'))}; })()"""


def scrub(browser: Browser, frame: int, tries: int = 5) -> dict:
    """Set the viewer's frame slider to ``frame`` through the page: a mouse click on the slider's track
    at the frame's place (the page's own slider then sends the value to the server).

    A click rather than arrow keys: viser's camera also listens to the arrow keys. Returns the
    slider's state after (``value``: the frame the page shows)."""
    state = browser.wait_for(FRAME_SLIDER, timeout=120)
    for _ in range(tries):
        if state["value"] == frame:
            break
        span = max(state["max"] - state["min"], 1)
        x = state["x"] + state["width"] * (frame - state["min"]) / span
        browser.send("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=state["y"])
        browser.click(x, state["y"])
        time.sleep(0.3)
        state = browser.evaluate(FRAME_SLIDER)
    return state


def screenshot_viewer(url: str, out=None, *, frame: int | None = None, settle: float = 3.0,
                      width: int = 1280, height: int = 720, viewer=None, timeout: float = 120.0) -> bytes:
    """Load the viewer at ``url`` headless, optionally scrub to ``frame`` through the page, screenshot.

    Args:
        out: also write the PNG here (atomically).
        frame: the frame to scrub to (from frame 0, with the slider's arrow keys).
        settle: seconds to let the scene draw before the screenshot.
        viewer: the :class:`~meshret.view.server.Viewer` when it runs in this process: the scrub then
            waits until the server has the frame.
    """
    with Browser(width, height) as b:
        b.goto(url)
        b.wait_for(SCENE_READY, timeout=timeout)
        if viewer is not None:
            deadline = time.monotonic() + timeout
            while not viewer.server.get_clients() and time.monotonic() < deadline:
                time.sleep(0.1)
        if frame:
            scrub(b, int(frame))
            if viewer is not None:
                deadline = time.monotonic() + timeout
                while viewer.frame != frame and time.monotonic() < deadline:
                    time.sleep(0.05)
        time.sleep(settle)
        b.evaluate(HIDE_NOTICES)
        time.sleep(0.5)
        png = b.screenshot()
    if out is not None:
        from ..atomic import atomic_write_bytes

        atomic_write_bytes(out, png)
    return png
