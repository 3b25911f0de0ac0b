"""`fly --view`: the flight is watched as it happens, in Rerun's web viewer and in Foxglove.

Both flights are lock-step simulations (their wall time does not depend on the
machine's load). The web test screenshots the viewer in headless Chromium while the
mission runs (the DevTools driver of test_replay_web) and requires the flown trail in
the 3D view to grow between two screenshots taken before the flight ended. The
Foxglove test is a WebSocket client of the Foxglove protocol (``websockets``): it
subscribes to ``/cf/pose`` and decodes ``foxglove.PoseInFrame`` messages while the
flight runs. Every wait is bounded.
"""

from __future__ import annotations

import asyncio
import json
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from test_replay_web import FLOWN, DevTools, _free_port, _near, _region, needs_chromium

pytestmark = pytest.mark.serial  # depends on the wall clock (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[1]
GROUNDSTATION = str(Path(sys.executable).with_name("groundstation"))
LOCKSTEP = "mock://0?lockstep=1"


def _long_lemniscate(tmp_path: Path, seconds: float) -> Path:
    """The lab lemniscate mission with a longer track (the web viewer needs time to load)."""
    text = (ROOT / "missions" / "lab_lemniscate_eic.toml").read_text()
    text = text.replace("duration_s = 30.0", f"duration_s = {seconds:.1f}")
    # the simulated battery reaches 3.1 V after about 200 s of flight
    text = text.replace("low_battery_v = 3.1", "low_battery_v = 2.5")
    assert f"duration_s = {seconds:.1f}" in text and "low_battery_v = 2.5" in text
    path = tmp_path / "long_lemniscate.toml"
    path.write_text(text)
    return path


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [GROUNDSTATION, "fly", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def _live_line(proc: subprocess.Popen, view: str) -> str:
    line = proc.stdout.readline()
    assert line.startswith(f"live view ({view}): "), (line, proc.stderr.read())
    return line.split(": ", 1)[1].split()[0]


def _finish(proc: subprocess.Popen, timeout: float) -> tuple[str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
    return out, err


class SmallDevTools(DevTools):
    """A smaller page (960 × 600): Chromium's software rasterizer redraws a live viewer on
    every batch, and a quarter of the pixels keeps the screenshots coming on a busy machine."""

    def open(self, url: str) -> None:
        super().open(url)
        self.call(
            "Emulation.setDeviceMetricsOverride",
            {"width": 960, "height": 600, "deviceScaleFactor": 1, "mobile": False},
        )


def _trail_px(img: np.ndarray) -> int:
    return int(_near(_region(img, 0.0, 0.5, 0.06, 0.55), FLOWN).sum())


@needs_chromium
def test_the_live_web_view_shows_the_vehicle_moving_during_the_flight(tmp_path):
    # A long track, so that the viewer has loaded well before it ends on a loaded machine;
    # once the trail has been seen growing, Ctrl-C lands the flight (exit 1).
    mission = _long_lemniscate(tmp_path, 600.0)
    web_port, grpc_port = _free_port(), _free_port()
    proc = _start(
        [str(mission), "--uri", LOCKSTEP, "--log", str(tmp_path / "f.mcap")]
        + ["--view", "web", "--web-port", str(web_port), "--grpc-port", str(grpc_port)]
    )
    chrome = None
    pixels: list[int] = []  # trail pixels of the screenshots taken while the flight ran

    def moved() -> bool:
        # a drawn trail (the loading page has no orange at all) that then grew
        seen = [p for p in pixels if p > 0]
        return len(seen) >= 2 and seen[-1] - seen[0] > 30

    try:
        url = _live_line(proc, "web")
        assert url.startswith(f"http://localhost:{web_port}/?url=rerun%2Bhttp://127.0.0.1:")
        chrome = SmallDevTools(tmp_path / "chromium-profile")
        chrome.open(url)
        deadline = time.monotonic() + 400.0
        img = None
        while time.monotonic() < deadline and proc.poll() is None and not moved():
            time.sleep(2.0)
            img = chrome.screenshot()
            if proc.poll() is None:  # the flight was still running after the screenshot
                pixels.append(_trail_px(img))
        if img is not None:
            from PIL import Image

            shot = tmp_path / "live-web.png"
            Image.fromarray(img.astype(np.uint8)).save(shot)
            print(f"screenshot: {shot}; trail pixels in flight: {pixels}")
        flying = proc.poll() is None
    finally:
        if chrome is not None:
            chrome.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)  # Ctrl-C: land, close the log
        out, err = _finish(proc, 180)
    assert moved(), (pixels, err[-2000:])  # the trail grew between screenshots taken in flight
    assert flying
    assert proc.returncode == 1 and "interrupted" in (out + err), err[-2000:]
    assert "live view (web):" in out and "steps and" in out


async def _foxglove_poses(
    port: int, proc: subprocess.Popen, seconds: float, topics: tuple[str, ...] = ("/cf/pose",)
) -> dict[str, list[tuple]]:
    """Subscribe to the pose ``topics``; per topic (log time [ns], x, y, z, flight running)."""
    import websockets
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

    end = time.monotonic() + seconds
    while True:
        try:
            ws = await websockets.connect(
                f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1"]
            )
            break
        except OSError:
            assert time.monotonic() < end, "the Foxglove server never listened"
            await asyncio.sleep(0.1)
    poses: dict[str, list[tuple]] = {t: [] for t in topics}
    by_sub: dict[int, str] = {}
    schemas: dict[str, str] = {}
    async with ws:
        while time.monotonic() < end:
            try:
                msg = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except TimeoutError:
                if proc.poll() is not None:
                    break
                continue
            except websockets.ConnectionClosed:
                break
            if isinstance(msg, str):
                doc = json.loads(msg)
                if doc.get("op") == "advertise":
                    channels = {c["topic"]: c for c in doc["channels"]}
                    schemas.update({t: c["schemaName"] for t, c in channels.items()})
                    subs = []
                    for topic in topics:
                        if topic in channels and topic not in by_sub.values():
                            by_sub[len(by_sub) + 1] = topic
                            subs.append({"id": len(by_sub), "channelId": channels[topic]["id"]})
                    if subs:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            elif msg[0] == 1:  # message data: opcode, subscription id, log time [ns], payload
                sub, log_ns = struct.unpack_from("<IQ", msg, 1)
                pose = PoseInFrame.FromString(msg[13:]).pose.position
                running = proc.poll() is None
                poses[by_sub[sub]].append((log_ns, pose.x, pose.y, pose.z, running))
    for topic in topics:
        assert schemas.get(topic) == "foxglove.PoseInFrame"
    assert schemas.get(topics[0].replace("/cf/pose", "/control")) == (
        "groundstation.flightlog.Control"  # the log's schemas
    )
    return poses


def test_a_foxglove_client_receives_poses_during_the_flight(tmp_path):
    port = _free_port()
    hover = ROOT / "missions" / "hover.toml"
    proc = _start(
        [str(hover), "--uri", LOCKSTEP, "--log", str(tmp_path / "f.mcap")]
        + ["--view", "foxglove", "--foxglove-port", str(port)]
    )
    try:
        assert _live_line(proc, "foxglove") == f"ws://127.0.0.1:{port}"
        poses = asyncio.run(_foxglove_poses(port, proc, 120.0))["/cf/pose"]
    finally:
        out, err = _finish(proc, 120)
    assert proc.returncode == 0, err[-2000:]
    in_flight = [p for p in poses if p[4]]
    assert len(in_flight) > 100, len(poses)
    z = np.array([p[3] for p in in_flight])
    assert z.max() - z.min() > 0.3  # it took off while we watched
    stamps = np.array([p[0] for p in poses], dtype=np.int64)
    assert np.all(np.diff(stamps) > 0)  # in order, one per step
    assert "live view (foxglove):" in out


def test_a_bad_view_or_a_taken_port_exits_2_before_anything_flies(tmp_path):
    import socket

    hover = ROOT / "missions" / "hover.toml"
    log = tmp_path / "f.mcap"
    res = subprocess.run(
        [GROUNDSTATION, "fly", str(hover), "--uri", LOCKSTEP, "--log", str(log), "--view", "tv"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2 and "spawn, web, foxglove" in res.stderr
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        taken = s.getsockname()[1]
        res = subprocess.run(
            [GROUNDSTATION, "fly", str(hover), "--uri", LOCKSTEP, "--log", str(log)]
            + ["--view", "foxglove", "--foxglove-port", str(taken)],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert res.returncode == 2 and "--foxglove-port" in res.stderr and "Traceback" not in res.stderr
    assert not log.exists()


def test_a_foxglove_client_receives_every_vehicles_poses_during_a_swarm_flight(tmp_path):
    """Two vehicles (the shipped lemniscate pair, a 3 s track, lock-step): the live view
    serves each one's topics (/cf0/cf/pose, /cf1/cf/pose, as in their log) while it flies."""
    port = _free_port()
    text = (ROOT / "missions" / "swarm_lemniscate2.toml").read_text()
    assert "duration_s = 30.0" in text
    mission = tmp_path / "pair.toml"
    mission.write_text(text.replace("duration_s = 30.0", "duration_s = 3.0", 1))
    uris = ["mock://0?x=1.5&y=0&lockstep=1", "mock://1?x=0.0161942&y=0.0161932&lockstep=1"]
    proc = _start(
        [str(mission), "--log", str(tmp_path / "f.mcap"), "--uri", uris[0], "--uri", uris[1]]
        + ["--view", "foxglove", "--foxglove-port", str(port)]
    )
    topics = ("/cf0/cf/pose", "/cf1/cf/pose")
    try:
        assert _live_line(proc, "foxglove") == f"ws://127.0.0.1:{port}"
        poses = asyncio.run(_foxglove_poses(port, proc, 120.0, topics))
    finally:
        out, err = _finish(proc, 120)
    assert proc.returncode == 0, err[-2000:]
    assert "live view (foxglove):" in out
    starts = []
    for topic in topics:
        in_flight = [p for p in poses[topic] if p[4]]
        assert len(in_flight) > 100, (topic, len(poses[topic]))
        xyz = np.array([p[1:4] for p in in_flight])
        assert xyz[:, 2].max() > 0.3  # in the air while we watched
        stamps = np.array([p[0] for p in poses[topic]], dtype=np.int64)
        assert np.all(np.diff(stamps) > 0)  # in order, one per step
        starts.append(xyz[0, :2])
    assert np.linalg.norm(starts[0] - starts[1]) > 0.5  # two vehicles, not one twice
