"""``mobitasc view`` in a real headless Chromium: a screenshot of the replay, the parts found in it by colour.

``python tools/replay_browser.py RUN_DIR OUT.png`` serves the run's replay, opens it and writes the
screenshot once the robot, the plate and the cans show (docs/replay.png). The page is driven over
the DevTools protocol (:class:`Page`: screenshots, console errors); WebGL runs on the CPU
(SwiftShader through ANGLE), so a machine without a GPU renders it. Needs Debian's ``chromium``,
the ``websockets`` package and the ``replay`` extra. The replay's browser test uses it too.
"""

from __future__ import annotations

import base64
import contextlib
import io
import itertools
import json
import os
import pathlib
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request

import numpy as np
from matplotlib.colors import rgb_to_hsv
from PIL import Image
from websockets.sync.client import connect

from mobitasc.experiments.replay import ARM, CAN, PLATE
from mobitasc.experiments.view import viewer_url

FLAGS = (
    "--headless",
    "--no-sandbox",  # CI runs as root
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--no-first-run",
    "--disable-gpu-sandbox",
)


def chromium() -> str | None:
    """The Chromium executable on PATH, or None."""
    return next(filter(None, map(shutil.which, ("chromium", "chromium-browser", "google-chrome"))), None)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _is_error(event: dict) -> str | None:
    """The text of a console error, an uncaught exception or an error log entry; None for anything else."""
    method, params = event.get("method"), event.get("params", {})
    if method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
        return " ".join(str(arg.get("value", arg.get("description", ""))) for arg in params.get("args", []))
    if method == "Runtime.exceptionThrown":
        details = params.get("exceptionDetails", {})
        return details.get("exception", {}).get("description") or details.get("text", "exception")
    if method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
        entry = params["entry"]
        return f"{entry.get('text')} ({entry.get('url', '')})"
    return None


class Page:
    """One tab of a fresh headless Chromium, at ``width`` x ``height`` pixels."""

    def __init__(self, width: int = 1400, height: int = 800, timeout: float = 30.0):
        executable = chromium()
        if executable is None:
            raise FileNotFoundError("no chromium on PATH (Debian: apt-get install -y chromium)")
        port = free_port()
        self._profile = tempfile.TemporaryDirectory(prefix="mobitasc-chromium-")
        # Its own process group: Chromium's helper processes outlive the browser's main process for a
        # moment and keep writing the profile, so close() ends the whole group before removing it.
        self._process = subprocess.Popen(
            [executable, *FLAGS, f"--remote-debugging-port={port}", f"--user-data-dir={self._profile.name}",
             f"--window-size={width},{height}", "about:blank"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )  # fmt: skip
        self._ids = itertools.count(1)
        self.events: list[dict] = []
        self._stack = contextlib.ExitStack()
        try:
            url = self._page_socket(port, timeout)
            self._socket = self._stack.enter_context(connect(url, max_size=None, open_timeout=timeout))
            for domain in ("Page", "Runtime", "Log"):
                self.call(f"{domain}.enable")
            self.call(
                "Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False
            )
        except BaseException:
            self.close()  # no browser left behind
            raise

    def _page_socket(self, port: int, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while True:
            with contextlib.suppress(OSError, ValueError):
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as response:
                    pages = [t for t in json.load(response) if t.get("type") == "page"]
                if pages:
                    return pages[0]["webSocketDebuggerUrl"]
            if time.monotonic() > deadline or self._process.poll() is not None:
                raise TimeoutError(f"chromium's DevTools on port {port} did not answer in {timeout} s")
            time.sleep(0.2)

    def call(self, method: str, **params) -> dict:
        """Send one DevTools command and wait for its result; the events meanwhile go to ``events``."""
        message_id = next(self._ids)
        self._socket.send(json.dumps({"id": message_id, "method": method, "params": params}))
        while True:
            message = json.loads(self._socket.recv(timeout=120))
            if message.get("id") == message_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            self.events.append(message)

    def pump(self, seconds: float) -> None:
        """Collect the page's events for ``seconds`` (the page runs meanwhile)."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            with contextlib.suppress(TimeoutError):
                self.events.append(json.loads(self._socket.recv(timeout=left)))

    def goto(self, url: str) -> None:
        self.call("Page.navigate", url=url)

    def screenshot(self) -> bytes:
        """The viewport as PNG bytes."""
        return base64.b64decode(self.call("Page.captureScreenshot", format="png")["data"])

    @property
    def console_errors(self) -> list[str]:
        return [text for text in map(_is_error, self.events) if text is not None]

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self._stack.close()
        group = self._process.pid
        with contextlib.suppress(ProcessLookupError):
            os.killpg(group, signal.SIGTERM)
        try:
            self._process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        with contextlib.suppress(ProcessLookupError):
            os.killpg(group, signal.SIGKILL)  # any helper still there
        self._process.wait()
        self._profile.cleanup()

    def __enter__(self) -> Page:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# -- the replay -------------------------------------------------------------------------------

VIEW_3D = (
    0.0,
    0.74,
    0.08,
    0.74,
)  # the 3D view's share of the page (x from, to, y from, to): the blueprint's 3:1 columns
PARTS = {"arm": ARM, "plate": PLATE, "can": CAN}


def parts(png: bytes, hue_tolerance: float = 0.05) -> dict[str, np.ndarray]:
    """Each part's pixels in the 3D view, as (n, 2) (x, y): saturated pixels of the part's hue (shading
    changes brightness, not hue; the grid and the background are grey)."""
    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float) / 255
    height, width, _ = rgb.shape
    x0, x1, y0, y1 = VIEW_3D
    view = rgb[int(y0 * height) : int(y1 * height), int(x0 * width) : int(x1 * width)]
    hsv = rgb_to_hsv(view)
    vivid = (hsv[..., 1] > 0.45) & (hsv[..., 2] > 0.25)
    found = {}
    for name, color in PARTS.items():
        hue = rgb_to_hsv(np.array(color, dtype=float) / 255)[0]
        distance = np.abs((hsv[..., 0] - hue + 0.5) % 1.0 - 0.5)  # on the hue circle
        ys, xs = np.nonzero(vivid & (distance < hue_tolerance))
        found[name] = np.column_stack((xs + int(x0 * width), ys + int(y0 * height)))
    return found


@contextlib.contextmanager
def serve(run_dir, port: int, grpc_port: int, timeout: float = 120.0):
    """``mobitasc view RUN_DIR`` in a subprocess until the block ends (SIGTERM); yields the process."""
    command = [sys.executable, "-m", "mobitasc.cli", "view", str(run_dir), "--port", str(port)]
    server = subprocess.Popen([*command, "--grpc-port", str(grpc_port)], start_new_session=True)
    try:
        deadline = time.monotonic() + timeout
        while True:
            with contextlib.suppress(OSError):
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2):
                    break
            if server.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"mobitasc view did not serve on port {port} (exit code {server.poll()})")
            time.sleep(0.5)
        yield server
    finally:
        if server.poll() is None:
            server.send_signal(signal.SIGTERM)
            try:
                server.wait(timeout=20)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()


def shown(found: dict[str, np.ndarray], least: int = 30) -> bool:
    return all(len(pixels) >= least for pixels in found.values())


def render(page: Page, port: int, grpc_port: int, timeout: float = 300.0) -> bytes:
    """Open the served replay and wait (the viewer's wasm compiles on the CPU) until every part shows."""
    page.goto(viewer_url(port, grpc_port))
    deadline = time.monotonic() + timeout
    while True:
        page.pump(5.0)
        png = page.screenshot()
        if shown(parts(png)) or time.monotonic() > deadline:
            page.pump(3.0)  # a last frame: the first with every part can still be loading the rest
            return page.screenshot()


def main(argv: list[str]) -> int:
    run_dir, out = map(pathlib.Path, argv)
    port, grpc_port = free_port(), free_port()
    with serve(run_dir, port, grpc_port), Page() as page:
        png = render(page, port, grpc_port)
    out.write_bytes(png)
    print(f"wrote {out}: parts { ({k: len(v) for k, v in parts(png).items()}) }")
    return 0 if shown(parts(png)) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
