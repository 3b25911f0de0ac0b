"""The Driver over cflib, for any URI cflib accepts: radio://, udp://, mock://.

- connect: ``Crazyflie.open_link`` is asynchronous and has no timeout; we
  wait for ``fully_connected`` (TOCs and parameters downloaded) on a wall
  clock bounded by ``timeout_s`` and close the link if it does not come.
- pose: two log blocks at 10 ms, ``stateEstimate.{x,y,z,vx,vy,vz}`` (24 bytes)
  and ``stateEstimate.{qx,qy,qz,qw}`` + ``supervisor.info`` (18 bytes; the
  supervisor bits when the firmware has them, docs/flight.md); each pose
  block callback makes a new :class:`PoseSample` with the latest quaternion,
  stamped on the flight clock when it arrived and when the vehicle sampled it (its
  firmware timestamp plus the least arrival − firmware time seen on the link, so that a
  pose queued on a saturated link shows its age). Callbacks run on cflib's one
  incoming-packet thread, so they only copy numbers.
- setpoints: drivers/conventions.py converts SI commands to cflib's
  arguments; ``send_setpoint`` or ``send_zdistance_setpoint`` sends them.
- sends never wait on the control thread: cflib's radio driver blocks ``send_packet``
  while its link's one-packet out queue is full (for as long as the dongle is busy with
  the other vehicles on it). A setpoint is latest-wins, so :meth:`CflibDriver.send` puts
  it in a one-slot mailbox that the vehicle's sender thread empties; a setpoint still
  there when the next command comes is superseded (counted, :meth:`setpoints_superseded`).
  Commands that must not be dropped (stop, arming, crash recovery) are sent in call order
  on the caller's thread after the pending setpoint is taken out (they supersede it).
  A lock-step ``mock://`` link sends inline: its clock only moves when the loop's does,
  and the flight stays deterministic.
- preflight: ``stabilizer.estimator = 2`` (Kalman), ``stabilizer.controller = 1``
  (PID), ``kalman.resetEstimation`` 1 → 0, then wait (on the flight
  clock, so a lock-step simulation advances) until the last ten
  ``kalman.varP{X,Y,Z}`` samples each vary by less than 0.001 (cflib's
  ``reset_estimator`` criterion).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque

import numpy as np

from groundstation.core.clock import Clock, MonotonicClock
from groundstation.core.command import Command, CommandMode
from groundstation.core.errors import ConnectTimeoutError, FlightError
from groundstation.core.thrust_map import ThrustCommandMap
from groundstation.drivers.base import (
    CANCEL_POLL_S,
    Cancel,
    Cancelled,
    Driver,
    LinkLostError,
    LinkTiming,
    MotorReport,
    PoseSample,
    PreflightInfo,
    VehicleStatus,
)
from groundstation.drivers.conventions import setpoint_args

logger = logging.getLogger(__name__)

_drivers_lock = threading.Lock()
_drivers_ready = False

POSE_PERIOD_MS = 10
STATUS_PERIOD_MS = 100
TIMING_SAMPLES = 200  # pose (firmware time, arrival) pairs kept for latency_s = "auto"
VARIANCE_THRESHOLD = 0.001  # cflib.utils.reset_estimator
PARAM_CONFIRM_S = 1.0  # [s, wall] longest wait for the vehicle to echo a parameter write
SENDER_JOIN_S = 2.5  # [s, wall] longest wait at close for a send in progress (cflib's own 2 s)
UNLOCK_SETPOINTS = 10  # zero setpoints sent at arming: all lost with probability p^10
FLIGHT_PARAMETERS = (("stabilizer.estimator", "2"), ("stabilizer.controller", "1"))
"""Set at preflight when the firmware has them: Kalman estimator, PID controller."""


def init_cflib_drivers(uri: str) -> None:
    """``cflib.crtp.init_drivers()`` once per process (it appends on every call), plus mock://."""
    global _drivers_ready
    import cflib.crtp

    with _drivers_lock:
        if not _drivers_ready:
            cflib.crtp.init_drivers()
            _drivers_ready = True
    if uri.startswith("mock://"):
        from groundstation.drivers.mock import register_mock_driver

        register_mock_driver()


def _lockstep(uri: str) -> bool:
    """A lock-step ``mock://`` URI: its sends return at once and must stay inline."""
    if not uri.startswith("mock://"):
        return False
    from groundstation.drivers.mock.faults import parse_mock_uri

    return parse_mock_uri(uri).faults.lockstep


def check_uri(uri: str) -> None:
    """Refuse a URI no cflib driver here can open (UserInputError names the part and the fix)."""
    from groundstation.drivers.uri import parse_uri

    parse_uri(uri, where="URI")


class CflibDriver(Driver):
    """A Crazyflie reached through cflib."""

    def __init__(
        self, uri: str, clock: Clock | None = None, thrust_map: ThrustCommandMap | None = None
    ) -> None:
        self.uri = uri
        self.thrust_map = thrust_map or ThrustCommandMap()
        """Newtons → RPYT thrust (groundstation.core.thrust_map); a calibration replaces it."""
        self.clock: Clock = clock or MonotonicClock()
        self._fixed_clock = clock is not None
        self._cf = None
        self._lock = threading.Lock()
        self._pose: PoseSample | None = None
        self._quat = np.array([0.0, 0.0, 0.0, 1.0])
        self._vbat = math.nan
        self._motors: MotorReport | None = None
        self._lighthouse_status = -1
        self._vehicle: VehicleStatus | None = None
        self._variances: deque[tuple[float, float, float]] = deque(maxlen=10)
        self._variance_count = 0  # variance samples received since connect
        self._seq = 0
        self._stamps: deque[tuple[float, float]] = deque(maxlen=TIMING_SAMPLES)
        self._least_delay = math.inf  # [s] least arrival − firmware time of the pose log
        self._last_fw = -math.inf  # [s, firmware clock] the newest pose's timestamp
        self._lost: str | None = None
        self._connected = threading.Event()
        self._failed: str | None = None
        self._blocks: list = []
        self._closed = False
        self._cancel: Cancel | None = None
        # the setpoint mailbox (one slot, latest wins) and the sender thread that empties it
        self._mail = threading.Condition()
        self._pending: Command | None = None
        self._superseded = 0
        self._send_lock = threading.Lock()  # held while a packet goes to cflib
        self._sender: threading.Thread | None = None

    # -- cflib callbacks (incoming-packet thread: copy numbers only) ----------------------
    def _on_pose(self, timestamp, data, logconf) -> None:
        t = self.clock.now()
        p = np.array(
            [data["stateEstimate.x"], data["stateEstimate.y"], data["stateEstimate.z"]], dtype=float
        )
        v = np.array(
            [data["stateEstimate.vx"], data["stateEstimate.vy"], data["stateEstimate.vz"]],
            dtype=float,
        )
        fw = timestamp / 1000.0
        with self._lock:
            self._seq += 1
            self._stamps.append((fw, t))
            if fw < self._last_fw:  # the firmware restarted its clock (a reboot)
                self._least_delay = math.inf
            self._last_fw = fw
            # The least arrival − firmware time so far is the clock offset plus the link's
            # least one-way delay; a pose that queued longer arrives later than that by
            # exactly its extra age (docs/radio.md#old-poses-on-a-saturated-link).
            self._least_delay = min(self._least_delay, t - fw)
            self._pose = PoseSample(
                t=t,
                position=p,
                velocity=v,
                quaternion=self._quat.copy(),
                seq=self._seq,
                sampled_t=fw + self._least_delay,
            )

    def _on_attitude(self, timestamp, data, logconf) -> None:
        q = np.array(
            [
                data["stateEstimate.qx"],
                data["stateEstimate.qy"],
                data["stateEstimate.qz"],
                data["stateEstimate.qw"],
            ],
            dtype=float,
        )
        t = self.clock.now()
        with self._lock:
            self._quat = q
            if "supervisor.info" in data:
                self._vehicle = VehicleStatus(bits=int(data["supervisor.info"]), t=t)

    def _on_motors(self, timestamp, data, logconf) -> None:
        report = MotorReport(
            pwm=tuple(int(data[f"motor.m{i}"]) for i in range(1, 5)),
            vbat=float(data["pm.vbat"]),
            t=self.clock.now(),
        )
        with self._lock:
            self._motors = report

    def _on_status(self, timestamp, data, logconf) -> None:
        with self._lock:
            if "pm.vbat" in data:
                self._vbat = float(data["pm.vbat"])
            if "lighthouse.status" in data:
                self._lighthouse_status = int(data["lighthouse.status"])
            if "kalman.varPX" in data:
                self._variances.append(
                    (data["kalman.varPX"], data["kalman.varPY"], data["kalman.varPZ"])
                )
                self._variance_count += 1

    def _on_fully_connected(self, uri: str) -> None:
        self._connected.set()

    def _on_failed(self, uri: str, msg: str) -> None:
        self._failed = msg or "connection failed"
        self._connected.set()

    def _on_lost(self, uri: str, msg: str) -> None:
        self._lost = msg or "connection lost"

    def _on_disconnected(self, uri: str) -> None:
        if not self._closed and self._lost is None:
            self._lost = "disconnected"

    # -- Driver ----------------------------------------------------------------------------
    def connect(self, timeout_s: float, cancel: Cancel | None = None) -> None:
        check_uri(self.uri)
        init_cflib_drivers(self.uri)
        # cflib logs connection failures with tracebacks (and warns about the missing TOC
        # cache on every connect); this driver reports every failure itself, in one line.
        logging.getLogger("cflib").setLevel(logging.CRITICAL)
        from cflib.crazyflie import Crazyflie

        cf = Crazyflie(rw_cache=None)
        cf.fully_connected.add_callback(self._on_fully_connected)
        cf.connection_failed.add_callback(self._on_failed)
        cf.connection_lost.add_callback(self._on_lost)
        cf.disconnected.add_callback(self._on_disconnected)
        self._cf = cf
        start = time.monotonic()
        cf.open_link(self.uri)
        # Wait in short slices: a signal handler only runs between them, and a cancel
        # (Ctrl-C, SIGTERM) must end a wait for a silent device at once.
        deadline = start + timeout_s
        while not self._connected.is_set():
            if cancel is not None and cancel():
                self._closed = True
                self._safe_close_link()
                raise Cancelled(f"connecting to {self.uri} cancelled; the link is closed")
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                break
            self._connected.wait(min(CANCEL_POLL_S, remaining))
        if not self._connected.is_set():
            self._closed = True
            self._safe_close_link()
            raise ConnectTimeoutError(
                f"no answer from {self.uri} within {timeout_s:g} s "
                "(failsafe.connect_timeout_s); check that the Crazyflie is on and in range, "
                "the Crazyradio is plugged in, and the URI (channel, address) is right"
            )
        if self._failed is not None:
            self._closed = True
            self._safe_close_link()
            first = self._failed.strip().splitlines()[0] if self._failed.strip() else "failed"
            hint = ""
            if "Crazyradio" in first:
                hint = "; plug in the Crazyradio (and check its USB permissions)"
            elif self.uri.startswith("udp://"):
                hint = "; is the simulator listening there (groundstation sim-cf --port …)?"
            raise FlightError(f"could not connect to {self.uri}: {first}{hint}")
        logger.info("connected to %s in %.2f s", self.uri, time.monotonic() - start)
        if self.uri.startswith("mock://") and not self._fixed_clock:
            from groundstation.drivers.mock import clock_for_uri

            # The simulated Crazyflie booted at this connect: its clock (lock-step or
            # real time) is the flight clock from now on.
            self.clock = clock_for_uri(self.uri)
        self._start_logging()
        if not _lockstep(self.uri):
            self._start_sender()

    def _safe_close_link(self) -> None:
        if self._cf is not None:
            try:
                self._cf.close_link()
            except Exception as exc:  # noqa: BLE001 - closing after a failure must not raise
                logger.debug("close_link after failure: %s", exc)

    def _in_toc(self, name: str) -> bool:
        return self._cf.log.toc.get_element_by_complete_name(name) is not None

    def _start_logging(self) -> None:
        from cflib.crazyflie.log import LogConfig

        cf = self._cf
        pose = LogConfig(name="gs_pose", period_in_ms=POSE_PERIOD_MS)
        for v in ("x", "y", "z", "vx", "vy", "vz"):
            pose.add_variable(f"stateEstimate.{v}", "float")
        att = LogConfig(name="gs_attitude", period_in_ms=POSE_PERIOD_MS)
        for v in ("qx", "qy", "qz", "qw"):
            att.add_variable(f"stateEstimate.{v}", "float")
        if self._in_toc("supervisor.info"):
            att.add_variable("supervisor.info", "uint16_t")
        status = LogConfig(name="gs_status", period_in_ms=STATUS_PERIOD_MS)
        if self._in_toc("pm.vbat"):
            status.add_variable("pm.vbat", "float")
        if self._in_toc("lighthouse.status"):
            status.add_variable("lighthouse.status")
        if all(self._in_toc(f"kalman.varP{a}") for a in "XYZ"):
            for a in "XYZ":
                status.add_variable(f"kalman.varP{a}", "float")
        blocks = [(pose, self._on_pose), (att, self._on_attitude)]
        if status.variables or status.default_fetch_as:
            blocks.append((status, self._on_status))
        # The PWM the firmware drives, for checking the thrust map against the vehicle
        # (docs/plants.md#thrust-map-check); the TOC's own types (uint16 or uint32 by version).
        names = [f"motor.m{i}" for i in range(1, 5)] + ["pm.vbat"]
        if all(self._in_toc(n) for n in names):
            motors = LogConfig(name="gs_motors", period_in_ms=STATUS_PERIOD_MS)
            for n in names:
                motors.add_variable(n)
            blocks.append((motors, self._on_motors))
        for conf, cb in blocks:
            try:
                cf.log.add_config(conf)
            except (KeyError, AttributeError) as exc:
                raise FlightError(
                    f"{self.uri}: cannot log {conf.name} ({exc}); the firmware lacks the "
                    "stateEstimate variables this ground station needs"
                ) from None
            conf.data_received_cb.add_callback(cb)
            conf.start()
            self._blocks.append(conf)

    @property
    def crazyflie(self):  # noqa: ANN201 - cflib's Crazyflie (untyped); None before connect
        """The connected cflib ``Crazyflie`` (for the onboard app: drivers/onboard_app.py)."""
        return self._cf

    def set_parameter(self, name: str, value: str) -> bool:
        """Set a parameter and wait for the vehicle's echo (False: not in its TOC)."""
        return self._param(name, value)

    def _param(self, name: str, value: str) -> bool:
        """Set a parameter and wait (wall time, at most PARAM_CONFIRM_S) for the echo.

        cflib sends parameter writes from its own thread; waiting for the vehicle's
        answer (the update callback) makes the write take effect at a known point of
        the flight clock: on a lock-step simulation its time stands still meanwhile, so
        the estimator reset happens at the same simulated time on every run.
        """
        param = self._cf.param
        group, _, short = name.partition(".")
        confirmed = threading.Event()

        def on_update(complete_name: str, new_value: str) -> None:
            confirmed.set()

        try:
            if param.toc.get_element_by_complete_name(name) is None:
                return False
            param.add_update_callback(group=group, name=short, cb=on_update)
            try:
                param.set_value(name, value)
                end = time.monotonic() + PARAM_CONFIRM_S
                while not confirmed.wait(min(CANCEL_POLL_S, max(end - time.monotonic(), 0.0))):
                    self._check_cancel()
                    if time.monotonic() >= end:
                        logger.warning(
                            "%s = %s: no confirmation within %g s", name, value, PARAM_CONFIRM_S
                        )
                        break
            finally:
                param.remove_update_callback(group=group, name=short, cb=on_update)
            return True
        except Cancelled:
            raise
        except Exception as exc:  # noqa: BLE001 - a missing parameter is reported, not fatal
            logger.warning("setting %s failed: %s", name, exc)
            return False

    def _check_cancel(self) -> None:
        if self._cancel is not None and self._cancel():
            raise Cancelled(f"preflight of {self.uri} cancelled")

    def _wait(self, seconds: float) -> None:
        end = self.clock.now() + seconds
        # 1 µs slack: a simulated clock may stop a rounding error short of its target
        while self.clock.now() < end - 1e-6:
            self._check_cancel()
            self.clock.sleep_until(min(end, self.clock.now() + 0.01))
        self._check_cancel()

    def preflight(self, estimator_timeout_s: float, cancel: Cancel | None = None) -> PreflightInfo:
        self._cancel = cancel
        try:
            return self._preflight(estimator_timeout_s)
        finally:
            self._cancel = None

    def _preflight(self, estimator_timeout_s: float) -> PreflightInfo:
        cf = self._cf
        start = self.clock.now()
        # The firmware modes this ground station relies on: the Kalman estimator (Lighthouse)
        # and the PID attitude controller under the RPYT / z-distance setpoints.
        parameters = tuple(
            f"{name}={value}" for name, value in FLIGHT_PARAMETERS if self._param(name, value)
        )
        has_reset = self._param("kalman.resetEstimation", "1")
        if has_reset:
            try:
                self._wait(0.1)
            finally:  # even when cancelled: never leave the reset flag raised
                self._param("kalman.resetEstimation", "0")
        with self._lock:
            self._variances.clear()
            count0 = self._variance_count
        t0 = self.clock.now()
        converged = False
        settle = math.nan
        deadline = start + estimator_timeout_s
        while self.clock.now() < deadline:
            self._wait(0.05)
            with self._lock:
                hist = list(self._variances)
                have_pose = self._pose is not None
            if len(hist) == self._variances.maxlen:
                spread = np.ptp(np.asarray(hist), axis=0)
                if np.all(spread < VARIANCE_THRESHOLD) and have_pose:
                    converged = True
                    break
            elif not all(self._in_toc(f"kalman.varP{a}") for a in "XYZ") and have_pose:
                converged = True  # no Kalman variances to watch: a fresh pose is all we have
                break
            if self._lost is not None:
                raise FlightError(f"link to {self.uri} lost during preflight: {self._lost}")
        settle = self.clock.now() - start
        with self._lock:
            count1 = self._variance_count
        waited = self.clock.now() - t0
        # Variance samples that arrived per second while the estimator settled: far below
        # their block's rate, the downlink is saturated (several vehicles on one Crazyradio)
        # and the vehicle drops log packets; the convergence test then never sees its window.
        variance_rate = (count1 - count0) / waited if waited > 0 else math.nan
        # Wait for a fresh pose sample after the reset.
        self._wait(2 * POSE_PERIOD_MS / 1000)
        deck = False
        self._check_cancel()
        try:
            el = cf.param.toc.get_element_by_complete_name("deck.bcLighthouse4")
            if el is not None:
                deck = bool(int(cf.param.get_value("deck.bcLighthouse4", timeout=1)))
        except Exception as exc:  # noqa: BLE001 - informational only
            logger.debug("deck.bcLighthouse4: %s", exc)
        with self._lock:
            vbat, lh = self._vbat, self._lighthouse_status
        try:
            proto = int(cf.platform.get_protocol_version())
        except Exception:  # noqa: BLE001 - informational only
            proto = -1
        return PreflightInfo(
            battery_v=vbat,
            lighthouse_status=lh,
            lighthouse_deck=deck,
            estimator_converged=converged,
            estimator_settle_s=settle,
            firmware_protocol=proto,
            name=self.uri,
            parameters=parameters,
            variance_rate_hz=variance_rate,
            variance_rate_expected_hz=1000.0 / STATUS_PERIOD_MS,
        )

    def arm(self) -> None:
        with self._ordered():
            cf = self._cf
            cf.supervisor.send_arming_request(True)
            # The firmware locks the thrust after boot until a zero-thrust setpoint arrives.
            # On a link that drops packets (UDP, a simulator's loss) one can be lost, and then
            # no thrust is ever applied: send several (streamed setpoints have no ack).
            for _ in range(UNLOCK_SETPOINTS):
                cf.commander.send_setpoint(0, 0, 0, 0)

    def disarm(self) -> None:
        if self._cf is not None and self._lost is None:
            with self._ordered():
                self._cf.supervisor.send_arming_request(False)

    def vehicle_status(self) -> VehicleStatus | None:
        with self._lock:
            return self._vehicle

    def recover_crash(self) -> None:
        if self._cf is None or self._lost is not None:
            raise FlightError(f"{self.uri}: not connected; cannot send the crash-recovery request")
        with self._ordered():
            self._cf.supervisor.send_crash_recovery_request()

    def link_timing(self) -> LinkTiming | None:
        """The pose log's (firmware time, arrival) pairs and cflib's ping round trip. On
        mock:// the flight clock is the simulated firmware's (offset 0); elsewhere the
        offset is unknown."""
        if self._cf is None:
            return None
        with self._lock:
            stamps = list(self._stamps)
        rtts = getattr(self._cf.link_statistics.latency, "_latencies", None)
        rtt = self._cf.link_statistics.latency.latency / 1000.0 if rtts else math.nan
        on_firmware_clock = self.uri.startswith("mock://") and not self._fixed_clock
        return LinkTiming(
            firmware_s=tuple(s[0] for s in stamps),
            received_s=tuple(s[1] for s in stamps),
            clock_offset_s=0.0 if on_firmware_clock else None,
            round_trip_s=rtt,
        )

    def latest_pose(self) -> PoseSample | None:
        with self._lock:
            return self._pose

    def battery_v(self) -> float:
        with self._lock:
            return self._vbat

    def motor_report(self) -> MotorReport | None:
        with self._lock:
            return self._motors

    def scale_thrust_map(self, scale: float) -> None:
        self.thrust_map = self.thrust_map.with_scale(scale)

    def send(self, command: Command) -> None:
        if self._lost is not None or self._cf is None or self._cf.link is None:
            raise LinkLostError(self._lost or "not connected")
        if self._sender is None:
            self._transmit(command)
            return
        with self._mail:
            if self._pending is not None:
                self._superseded += 1
            self._pending = command
            self._mail.notify()

    def setpoints_superseded(self) -> int:
        with self._mail:
            return self._superseded

    def _transmit(self, command: Command) -> None:
        a = setpoint_args(command, self.thrust_map)
        cmd = self._cf.commander
        if a.mode is CommandMode.THRUST:
            cmd.send_setpoint(a.roll_deg, a.pitch_deg, a.yawrate_deg_s, a.thrust)
        else:
            cmd.send_zdistance_setpoint(a.roll_deg, a.pitch_deg, a.yawrate_deg_s, a.z_m)

    def _start_sender(self) -> None:
        """Send setpoints from a thread of this vehicle's own from now on."""
        self._sender = threading.Thread(
            target=self._send_loop, name=f"send {self.uri}", daemon=True
        )
        self._sender.start()

    def _send_loop(self) -> None:
        """The sender thread: send whatever setpoint is in the mailbox, newest only."""
        while True:
            with self._mail:
                while self._pending is None and not self._closed:
                    self._mail.wait()
                if self._closed:
                    return
            # Take the setpoint out under the send lock: an ordered command either removed it
            # first (superseded) or runs after it went out.
            with self._send_lock:
                with self._mail:
                    command, self._pending = self._pending, None
                if command is None or self._lost is not None or self._cf is None:
                    continue
                try:
                    self._transmit(command)
                except Exception as exc:  # noqa: BLE001 - the loop learns of it as a lost link
                    logger.warning("%s: setpoint send failed: %s", self.uri, exc)
                    if self._lost is None:
                        self._lost = f"setpoint send failed: {exc}"

    class _Ordered:
        def __init__(self, driver: CflibDriver) -> None:
            self.driver = driver

        def __enter__(self) -> None:
            d = self.driver
            # Supersede the waiting setpoint before queueing for the lock: the sender, done
            # with the one going out, must not take it (the lock is not fair).
            with d._mail:
                if d._pending is not None:
                    d._pending = None
                    d._superseded += 1
            d._send_lock.acquire()

        def __exit__(self, *exc: object) -> None:
            self.driver._send_lock.release()

    def _ordered(self) -> CflibDriver._Ordered:
        """A command that must not be dropped: after any setpoint already going out, and
        superseding one still in the mailbox (``with self._ordered(): …``)."""
        return CflibDriver._Ordered(self)

    def stop_motors(self) -> None:
        if self._cf is None or self._cf.link is None:
            return
        try:
            with self._ordered():
                self._cf.commander.send_stop_setpoint()
        except Exception as exc:  # noqa: BLE001 - stopping must never raise
            logger.warning("stop setpoint failed: %s", exc)

    def link_lost(self) -> str | None:
        return self._lost

    def close(self) -> None:
        if self._closed:
            return
        with self._mail:
            self._closed = True
            self._mail.notify_all()
        if self._sender is not None and self._sender is not threading.current_thread():
            self._sender.join(timeout=SENDER_JOIN_S)
        for conf in self._blocks:
            try:
                conf.stop()
            except Exception as exc:  # noqa: BLE001
                logger.debug("log stop: %s", exc)
        self._blocks = []
        self._safe_close_link()
