"""`replay --serve-web` serves a web viewer that headless Chromium renders: 3D view and plots.

Chromium is driven over the DevTools protocol on a pipe (``--remote-debugging-pipe``:
NUL-separated JSON on file descriptors 3 and 4), so the test can wait for the viewer's
WebAssembly to load and the data to arrive before taking the screenshot, then check
pixel statistics in the regions where the blueprint puts the 3D view and the plots.
"""

from __future__ import annotations

import base64
import io
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from groundstation.flightlog.synthetic import synthetic_flight, write_synthetic_log

pytestmark = pytest.mark.serial  # depends on the wall clock (tests/conftest.py)

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None,
    reason="Debian `chromium` is not installed (apt-get install -y chromium; CI installs it)",
)

WIDTH, HEIGHT = 1600, 1000
FLOWN = np.array([255, 170, 40])  # groundstation.replay._FLOWN
GEOFENCE = np.array([220, 60, 60])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class DevTools:
    """Just enough of the Chrome DevTools protocol over a pipe to load a page and screenshot it."""

    def __init__(self, profile: Path) -> None:
        to_chrome_r, self._to_chrome_w = os.pipe()
        self._from_chrome_r, from_chrome_w = os.pipe()

        def child_fds() -> None:
            os.dup2(to_chrome_r, 3)
            os.dup2(from_chrome_w, 4)

        self.proc = subprocess.Popen(
            [
                CHROMIUM,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                f"--user-data-dir={profile}",
                f"--window-size={WIDTH},{HEIGHT}",
                "--remote-debugging-pipe",
                "about:blank",
            ],
            pass_fds=(3, 4),
            preexec_fn=child_fds,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._buf = b""
        self._id = 0
        self.session: str | None = None

    def call(self, method: str, params: dict | None = None, *, timeout: float = 60.0) -> dict:
        self._id += 1
        msg: dict = {"id": self._id, "method": method, "params": params or {}}
        if self.session is not None and not method.startswith("Target."):
            msg["sessionId"] = self.session
        os.write(self._to_chrome_w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            while b"\0" not in self._buf:
                chunk = os.read(self._from_chrome_r, 1 << 20)
                if not chunk:
                    raise RuntimeError("chromium closed the DevTools pipe")
                self._buf += chunk
            raw, self._buf = self._buf.split(b"\0", 1)
            reply = json.loads(raw)
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise RuntimeError(f"{method}: {reply['error']}")
                return reply["result"]
        raise TimeoutError(method)

    def open(self, url: str) -> None:
        target = self.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        self.session = self.call("Target.attachToTarget", {"targetId": target, "flatten": True})[
            "sessionId"
        ]
        self.call("Page.enable")
        self.call(
            "Emulation.setDeviceMetricsOverride",
            {"width": WIDTH, "height": HEIGHT, "deviceScaleFactor": 1, "mobile": False},
        )
        self.call("Page.navigate", {"url": url})

    def screenshot(self) -> np.ndarray:
        from PIL import Image

        data = base64.b64decode(self.call("Page.captureScreenshot", {"format": "png"})["data"])
        return np.asarray(Image.open(io.BytesIO(data)).convert("RGB")).astype(int)

    def close(self) -> None:
        try:
            self.call("Browser.close", timeout=5)
        except Exception:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        os.close(self._to_chrome_w)
        os.close(self._from_chrome_r)


def _near(img: np.ndarray, color: np.ndarray, tol: int = 40) -> np.ndarray:
    return np.all(np.abs(img - color) <= tol, axis=-1)


def _region(img: np.ndarray, x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    h, w, _ = img.shape
    return img[int(y0 * h) : int(y1 * h), int(x0 * w) : int(x1 * w)]


def _rendered(img: np.ndarray) -> dict[str, float]:
    """Pixel statistics of the blueprint's regions (given as fractions of the window).

    Counts are of pixels in the colours the replay draws with: the flown trail and
    the flown series (orange), the geofence (red). The loading screen and an empty
    viewer have none of either.
    """
    scene = _region(img, 0.0, 0.5, 0.06, 0.55)  # 3D view: left, upper part
    plots = [_region(img, 0.5, 1.0, y0, y0 + 0.13) for y0 in (0.06, 0.23, 0.40)]
    return {
        "scene_std": float(scene.std()),
        "scene_trail_px": int(_near(scene, FLOWN).sum()),
        "scene_fence_px": int(_near(scene, GEOFENCE).sum()),
        "plot_flown_px_min": min(int(_near(p, FLOWN).sum()) for p in plots),
        "page_std": float(img.std()),
    }


def _looks_rendered(s: dict[str, float]) -> bool:
    # A trail of a few hundred pixels' length, 2 px wide; a box edge; a line per plot.
    return (
        s["scene_std"] > 10
        and s["scene_trail_px"] > 150
        and s["scene_fence_px"] > 150
        and s["plot_flown_px_min"] > 150
    )


@needs_chromium
def test_serve_web_renders_the_3d_view_and_the_plots(tmp_path):
    steps, events = synthetic_flight(8.0, seed=4)
    log = tmp_path / "flight.mcap"
    write_synthetic_log(log, steps, events)
    web_port, grpc_port = _free_port(), _free_port()
    server = subprocess.Popen(
        [
            str(Path(sys.executable).with_name("groundstation")),
            "replay",
            str(log),
            "--serve-web",
            "--web-port",
            str(web_port),
            "--grpc-port",
            str(grpc_port),
            "--serve-seconds",
            "180",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    chrome = None
    try:
        line = server.stdout.readline()
        assert "serving" in line and f"http://localhost:{web_port}/" in line, line
        url = line.split("open ", 1)[1].split()[0]
        chrome = DevTools(tmp_path / "chromium-profile")
        chrome.open(url)
        deadline = time.monotonic() + 90.0
        stats: dict[str, float] = {}
        img = None
        while time.monotonic() < deadline:
            time.sleep(2.0)
            img = chrome.screenshot()
            stats = _rendered(img)
            if _looks_rendered(stats):
                break
        assert img is not None
        from PIL import Image

        shot = tmp_path / "replay-web.png"
        Image.fromarray(img.astype(np.uint8)).save(shot)
        print(f"screenshot: {shot} {stats}")
        assert _looks_rendered(stats), f"viewer not rendered: {stats} (screenshot {shot})"
        assert stats["page_std"] > 20  # not a blank page
    finally:
        if chrome is not None:
            chrome.close()
        if server.poll() is None:
            server.send_signal(signal.SIGINT)  # Ctrl-C: the command stops cleanly
            try:
                server.wait(timeout=20)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
    assert server.returncode == 0, server.stderr.read()


def test_the_render_check_rejects_a_blank_or_loading_page():
    """The detector itself: the viewer's dark loading screen is not 'rendered'."""
    blank = np.full((HEIGHT, WIDTH, 3), (13, 16, 17))
    loading = blank.copy()
    loading[480:520, 700:900] = 255  # "Loading Application Bundle…" text
    assert not _looks_rendered(_rendered(blank))
    assert not _looks_rendered(_rendered(loading))
