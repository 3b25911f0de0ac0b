"""Test helpers for the simulated Crazyflie: tiny flight scripts written against cflib only.

The altitude controller is deliberately simple (the tests are about the link
and the firmware, not about control): a PID on height gives an acceleration,
turned into base PWM around a guess of the hover PWM (its integral finds the
rest), ``pwm = 40000 + 3000 · (4 e - 3 v_z + ∫e)``, integrating only once airborne.
"""

from __future__ import annotations

import socket
import threading
from dataclasses import dataclass, field

from cflib.crazyflie.log import LogConfig
from cflib.crazyflie.syncLogger import SyncLogger

POSE_VARS = (
    "stateEstimate.x",
    "stateEstimate.y",
    "stateEstimate.z",
    "stateEstimate.vx",
    "stateEstimate.vy",
    "stateEstimate.vz",
)
TAKEOFF_S = 3.0
SETTLE_S = 4.0  # the firmware's z integrators wind up on the floor: let the overshoot go
HOLD_S = 5.0
LAND_S = 2.0
TOUCHDOWN_S = 2.0  # keep pushing down until the floor is reached, at most this long
TARGET_Z = 0.5


def answer(start, what: str) -> tuple:  # noqa: ANN001
    """Run ``start(callback)`` and wait (5 s at most) for the callback's arguments; ``what``
    names what did not answer."""
    done = threading.Event()
    got: list[tuple] = []

    def cb(*args) -> None:  # noqa: ANN002
        got.append(args)
        done.set()

    start(cb)
    assert done.wait(5.0), f"no answer {what}"
    return got[0]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def pose_config(period_ms: int = 10) -> LogConfig:
    lc = LogConfig(name="pose", period_in_ms=period_ms)
    for v in POSE_VARS:
        lc.add_variable(v, "float")
    return lc


@dataclass
class AltitudePid:
    base: float = 42870.0  # the stock firmware's hover command for 32 g (0.12 N at 65535)
    scale: float = 3000.0
    integ: float = 0.0

    def thrust(self, z_ref: float, z: float, vz: float, dt: float) -> int:
        e = z_ref - z
        if z > 0.05:  # no integral windup while still sitting on the floor
            self.integ += e * dt
        pwm = self.base + self.scale * (4.0 * e - 3.0 * vz + 1.0 * self.integ)
        return int(max(10001, min(60000, pwm)))


def _smoothstep(s: float) -> float:
    s = min(1.0, max(0.0, s))
    return s * s * (3.0 - 2.0 * s)


def reference(t: float, z: float) -> float | None:
    """Height profile from the first setpoint: smooth climb, hold, descent; None = done."""
    if t < TAKEOFF_S:
        return TARGET_Z * _smoothstep(t / TAKEOFF_S)
    if t < TAKEOFF_S + SETTLE_S + HOLD_S:
        return TARGET_Z
    t_land = t - (TAKEOFF_S + SETTLE_S + HOLD_S)
    if t_land < LAND_S:
        return (TARGET_Z + 0.1) * (1.0 - _smoothstep(t_land / LAND_S)) - 0.1
    if t_land < LAND_S + TOUCHDOWN_S and z > 0.03:
        return -0.1  # push into the floor until it is reached, then cut the motors
    return None


def in_hold(t: float) -> bool:
    return TAKEOFF_S + SETTLE_S <= t < TAKEOFF_S + SETTLE_S + HOLD_S


@dataclass
class FlightRecord:
    hold_z: list[float] = field(default_factory=list)  # estimated heights during the hold
    hold_ts_ms: list[int] = field(default_factory=list)  # firmware timestamps during the hold
    max_z: float = 0.0
    final_z: float = 0.0
    samples: int = 0


def _command(
    cf,
    rec: FlightRecord,
    pid: AltitudePid,
    mode: str,
    t: float,
    z: float,
    vz: float,
    ts: int,
    dt: float,
) -> bool:
    """Record the sample at ``t`` and send the setpoint for it; False: the profile is done."""
    rec.max_z = max(rec.max_z, z)
    rec.final_z = z
    z_ref = reference(t, z)
    if z_ref is None:
        return False
    if in_hold(t):
        rec.hold_z.append(z)
        rec.hold_ts_ms.append(ts)
    if mode == "thrust":
        cf.commander.send_setpoint(0.0, 0.0, 0.0, pid.thrust(z_ref, z, vz, dt))
    else:
        cf.commander.send_zdistance_setpoint(0.0, 0.0, 0.0, max(0.0, z_ref))
    return True


def fly_with_synclogger(scf, *, mode: str) -> FlightRecord:
    """Real time, cflib only: take off, hold 0.5 m for 5 s, land; one setpoint per log sample."""
    cf = scf.cf
    rec = FlightRecord()
    pid = AltitudePid()
    t0_ms: int | None = None
    last_ms = 0
    config = pose_config()
    started = threading.Event()
    config.started_cb.add_callback(lambda _conf, ok: ok and started.set())
    with SyncLogger(scf, config) as logger:
        assert started.wait(5.0), "log block did not start"
        # unlock the thrust (with `sim-cf --lockstep` this first setpoint also starts the clock)
        cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
        for ts, data, _ in logger:
            if t0_ms is None:
                t0_ms = last_ms = ts
            t = (ts - t0_ms) / 1000.0
            dt = max(1e-3, (ts - last_ms) / 1000.0)
            last_ms = ts
            z, vz = data["stateEstimate.z"], data["stateEstimate.vz"]
            rec.samples += 1
            if not _command(cf, rec, pid, mode, t, z, vz, ts, dt):
                break
    for _ in range(3):
        cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
    cf.commander.send_stop_setpoint()
    return rec


class LatestPose:
    """LogConfig callback target (cflib's incoming thread) holding the newest sample."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.data: dict[str, float] = {}
        self.ts_ms = -1
        self.count = 0

    def __call__(self, ts: int, data: dict[str, float], _block) -> None:
        with self.lock:
            self.data = dict(data)
            self.ts_ms = ts
            self.count += 1


def fly_lockstep(cf, clock, *, mode: str, log_period_ms: int = 10) -> FlightRecord:
    """Lock-step: the same flight, one setpoint per 10 ms of the injected clock."""
    rec = FlightRecord()
    pid = AltitudePid()
    pose = LatestPose()
    lc = pose_config(log_period_ms)
    lc.data_received_cb.add_callback(pose)
    cf.log.add_config(lc)
    lc.start()
    cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
    t_next = clock.now()
    clock.sleep_until(t_next + 0.05)  # block started, first samples in
    t0 = t_next = clock.now()
    while True:
        t = t_next - t0
        with pose.lock:
            z = pose.data.get("stateEstimate.z", 0.0)
            vz = pose.data.get("stateEstimate.vz", 0.0)
            ts = pose.ts_ms
        rec.samples = pose.count
        if not _command(cf, rec, pid, mode, t, z, vz, ts, 0.01):
            break
        t_next += 0.01
        clock.sleep_until(t_next)
    cf.commander.send_setpoint(0.0, 0.0, 0.0, 0)
    clock.sleep_until(clock.now() + 0.5)
    lc.stop()
    return rec
