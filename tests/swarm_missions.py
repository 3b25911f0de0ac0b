"""The two-vehicle test mission and its flight through the CLI, shared by the several-vehicle
tests (lock-step ``mock://`` in test_swarm_flight, simulated Crazyradios in test_radio_sim)."""

from __future__ import annotations

import json
from pathlib import Path

from typer.testing import CliRunner

from groundstation.cli import app

PAIR = """\
format_version = 1
name = "pair"
min_separation_m = 0.5
[trajectory]
kind = "hover"
duration_s = 1.5
position = [0.0, 0.0, 0.4]
[controller]
kind = "eic"
[takeoff]
height_m = 0.4
climb_speed = 0.6
hold_s = 0.2
[landing]
descent_speed = 0.5
hold_s = 0.1
[geofence]
min = [-1.5, -1.5, -0.2]
max = [1.5, 1.5, 1.2]
[[vehicles]]
name = "a"
offset = [-0.4, 0.0, 0.0]
[[vehicles]]
name = "b"
offset = [0.4, 0.0, 0.0]
"""


def fly_text(tmp_path: Path, text: str, *options: str, uris: list[str] = (), tag: str = "f"):
    """``groundstation fly`` on the mission ``text`` with ``--uri`` per entry of ``uris``:
    (CLI result, log path, metrics JSON or None)."""
    path = tmp_path / f"{tag}.toml"
    path.write_text(text)
    log = tmp_path / f"{tag}.mcap"
    metrics = tmp_path / f"{tag}.json"
    args = ["fly", str(path), "--log", str(log), "--metrics", str(metrics), *options]
    for u in uris:
        args += ["--uri", u]
    result = CliRunner().invoke(app, args)
    doc = json.loads(metrics.read_text()) if metrics.exists() else None
    return result, log, doc
