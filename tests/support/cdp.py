"""Headless Chromium driven over the DevTools protocol (CDP): just what the viewer's tests need.

No browser is downloaded: it runs Debian's ``chromium`` (``tests.support.tooling.chromium``) with the flags a
closed, GPU-less machine needs (WebGL through SwiftShader), a fresh profile, and ``--remote-debugging-port=0``,
then talks to the page's WebSocket (the ``websockets`` package, installed with uvicorn[standard])::

    with Chromium(exe, profile_dir) as b:
        b.navigate("http://127.0.0.1:8000/")
        b.wait_for("document.body.dataset.ready === '1'")
        b.click(120, 300)
        png = b.screenshot()
"""

from __future__ import annotations

import base64
import contextlib
import json
import re
import subprocess
import time
import urllib.request
from pathlib import Path
from typing import Any

__all__ = ["FLAGS", "CDPError", "Chromium"]

FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
    "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run",
    "--disable-default-apps", "--disable-extensions", "--mute-audio", "--hide-scrollbars",
    "--force-device-scale-factor=1",
]


class CDPError(RuntimeError):
    """A DevTools call failed, the page threw, or a wait timed out."""


class Chromium:
    """One headless Chromium process and its first page, over CDP."""

    def __init__(self, exe: str, profile_dir: Path, *, width: int = 1280, height: int = 900,
                 timeout_s: float = 30.0) -> None:
        from websockets.sync.client import connect

        self.timeout_s = timeout_s
        self._stack = contextlib.ExitStack()
        self.events: list[dict[str, Any]] = []
        self._id = 0
        profile_dir.mkdir(parents=True, exist_ok=True)
        self._stderr_path = profile_dir / "chromium-stderr.log"
        self._stderr = open(self._stderr_path, "w+b")
        self.proc = subprocess.Popen(
            [exe, *FLAGS, f"--user-data-dir={profile_dir}", f"--window-size={width},{height}",
             "--remote-debugging-port=0", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=self._stderr,
        )
        try:
            port = self._devtools_port()
            pages: list[dict[str, Any]] = []
            deadline = time.monotonic() + timeout_s
            while not pages and time.monotonic() < deadline:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                    pages = [t for t in json.load(r) if t.get("type") == "page"]
                if not pages:
                    time.sleep(0.1)
            if not pages:
                raise CDPError("Chromium opened no page")
            self.ws = self._stack.enter_context(
                connect(pages[0]["webSocketDebuggerUrl"], max_size=None, open_timeout=timeout_s))
            for domain in ("Page", "Runtime", "Log"):
                self.call(f"{domain}.enable")
            self.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1,
                      mobile=False)
        except BaseException:
            self.close()
            raise

    def _devtools_port(self) -> int:
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise CDPError(f"Chromium exited ({self.proc.returncode}): {self.stderr_tail()}")
            self._stderr.flush()
            m = re.search(rb"DevTools listening on ws://127\.0\.0\.1:(\d+)/", self._stderr_path.read_bytes())
            if m:
                return int(m.group(1))
            time.sleep(0.05)
        raise CDPError(f"Chromium did not open its DevTools port: {self.stderr_tail()}")

    def stderr_tail(self, n: int = 2000) -> str:
        with contextlib.suppress(OSError):
            return self._stderr_path.read_bytes().decode(errors="replace")[-n:]
        return ""

    # --- protocol ------------------------------------------------------------------------------------
    def call(self, method: str, **params: Any) -> dict[str, Any]:
        """Send one command, return its result (events that arrive meanwhile go to ``events``)."""
        self._id += 1
        my = self._id
        self.ws.send(json.dumps({"id": my, "method": method, "params": params}))
        deadline = time.monotonic() + self.timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise CDPError(f"{method}: no answer in {self.timeout_s} s")
            msg = json.loads(self.ws.recv(timeout=left))
            if msg.get("id") == my:
                if "error" in msg:
                    raise CDPError(f"{method}: {msg['error']}")
                result: dict[str, Any] = msg.get("result", {})
                return result
            if "method" in msg:
                self.events.append(msg)

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (promises awaited, returned by value)."""
        r = self.call("Runtime.evaluate", expression=expression, awaitPromise=True, returnByValue=True)
        if "exceptionDetails" in r:
            d = r["exceptionDetails"]
            text = d.get("exception", {}).get("description") or d.get("text")
            raise CDPError(f"{expression[:80]!r} threw: {text}")
        return r.get("result", {}).get("value")

    def wait_for(self, expression: str, timeout_s: float | None = None) -> Any:
        """Poll ``expression`` until it is truthy; returns its value."""
        deadline = time.monotonic() + (timeout_s or self.timeout_s)
        while True:
            v = self.evaluate(expression)
            if v:
                return v
            if time.monotonic() > deadline:
                raise CDPError(f"timed out waiting for {expression!r}; page errors: {self.page_errors()}")
            time.sleep(0.1)

    def navigate(self, url: str) -> None:
        self.call("Page.navigate", url=url)
        self.wait_for("document.readyState === 'complete'")

    def click(self, x: float, y: float) -> None:
        """A left click at page coordinates (CSS pixels)."""
        self.call("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)
        self.call("Input.dispatchMouseEvent", type="mousePressed", x=x, y=y, button="left", clickCount=1)
        self.call("Input.dispatchMouseEvent", type="mouseReleased", x=x, y=y, button="left", clickCount=1)

    def click_element(self, selector: str) -> None:
        """A real click in the middle of the element ``selector``."""
        r = self.evaluate(f"(() => {{ const e = document.querySelector({json.dumps(selector)}); "
                          "e.scrollIntoView({block: 'center'}); const b = e.getBoundingClientRect(); "
                          "return [b.x + b.width / 2, b.y + b.height / 2]; })()")
        self.click(r[0], r[1])

    def paste(self, selector: str, text: str) -> None:
        """Focus ``selector`` (a textarea or input), clear it, and insert ``text`` as a paste would."""
        self.evaluate(f"(() => {{ const e = document.querySelector({json.dumps(selector)}); e.focus(); "
                      "e.value = ''; })()")
        self.call("Input.insertText", text=text)

    def set_files(self, selector: str, paths: list[Path]) -> None:
        """Choose ``paths`` in the file input ``selector`` (fires its change event)."""
        doc = self.call("DOM.getDocument")
        node = self.call("DOM.querySelector", nodeId=doc["root"]["nodeId"], selector=selector)
        self.call("DOM.setFileInputFiles", nodeId=node["nodeId"], files=[str(p) for p in paths])

    def rect(self, selector: str) -> dict[str, float]:
        """Bounding box of ``selector`` in page coordinates: x, y, width, height."""
        r: dict[str, float] = self.evaluate(
            f"(() => {{ const b = document.querySelector({json.dumps(selector)}).getBoundingClientRect(); "
            "return {x: b.x, y: b.y, width: b.width, height: b.height}; })()")
        return r

    def screenshot(self, clip: dict[str, float] | None = None) -> bytes:
        """A PNG of the viewport (or of ``clip``: x, y, width, height)."""
        params: dict[str, Any] = {"format": "png"}
        if clip is not None:
            params["clip"] = {**clip, "scale": 1}
        return base64.b64decode(self.call("Page.captureScreenshot", **params)["data"])

    def page_errors(self) -> list[str]:
        """Uncaught exceptions and console.error messages the page produced so far."""
        out = []
        for e in self.events:
            if e["method"] == "Runtime.exceptionThrown":
                d = e["params"]["exceptionDetails"]
                out.append(d.get("exception", {}).get("description") or d.get("text", "exception"))
            elif e["method"] == "Runtime.consoleAPICalled" and e["params"].get("type") == "error":
                out.append(" ".join(str(a.get("value", a.get("description", ""))) for a in e["params"]["args"]))
            elif e["method"] == "Log.entryAdded" and e["params"]["entry"].get("level") == "error":
                out.append(f"{e['params']['entry'].get('text')} ({e['params']['entry'].get('url', '')})")
        return out

    # --- lifetime ------------------------------------------------------------------------------------
    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._stack.close()
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        with contextlib.suppress(OSError):
            self._stderr.close()

    def __enter__(self) -> Chromium:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
