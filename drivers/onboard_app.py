"""The onboard position loop (the ``gsic`` out-of-tree controller app) through cflib.

What ``groundstation fly --onboard`` needs of a connected Crazyflie (docs/onboard.md):

- :meth:`OnboardApp.check` — the firmware carries the app: parameters ``gsic.run``,
  ``gsic.offset``, ``gsic.pieces``, ``gsic.steps`` and log variables ``gsic.k``,
  ``gsic.u{x,y,z}``, ``gsic.c{x,y,z}``, ``gsic.fallback`` in its TOCs;
- :meth:`OnboardApp.upload` — the poly4d pieces into the trajectory memory with cflib's
  ``TrajectoryMemory`` (``write_data_sync``), read back and compared;
- :meth:`OnboardApp.select` — ``gsic.offset/pieces/steps`` and ``stabilizer.controller = 5``
  (``ControllerTypeOot``, the firmware's ``controller.h``), each write confirmed;
- :meth:`OnboardApp.start` / :meth:`OnboardApp.stop` — ``gsic.run`` 1 / 0, sent without
  waiting (they are written from the 100 Hz loop; the app's log tells when it took effect;
  on a lock-step simulation the start waits for the echo);
- :meth:`OnboardApp.latest` — the app's step as logged every 10 ms in one block
  (``k`` int32, ``u`` float32 ×3, ``c`` as FP16 ×3, ``fallback`` uint8: 23 of 26 bytes).

:func:`flash_simulated` stands in for flashing on ``mock://``: the simulated firmware in
this process runs the export's host build as its out-of-tree controller.
"""

from __future__ import annotations

import logging
import struct
import threading
from dataclasses import dataclass
from pathlib import Path

from groundstation.core.errors import FlightError, UserInputError
from groundstation.drivers.cflib_driver import POSE_PERIOD_MS, CflibDriver

logger = logging.getLogger(__name__)

OOT_CONTROLLER_ID = 5
"""``stabilizer.controller`` of the out-of-tree controller (``ControllerTypeOot``)."""
PIECE_FLOATS = 33  # poly4d: 4 × 8 coefficients + duration, float32
APP_PARAMETERS = ("gsic.run", "gsic.offset", "gsic.pieces", "gsic.steps")
APP_LOG = ("gsic.k", "gsic.ux", "gsic.uy", "gsic.uz", "gsic.cx", "gsic.cy", "gsic.cz")


@dataclass(frozen=True)
class OnboardSample:
    """One 100 Hz step of the app, as logged."""

    t: float  # [s, flight clock] when the ground station received it
    k: int  # samples flown since gsic.run = 1 (the next sample to fly)
    u: tuple[float, float, float]  # [m/s²] the inputs of x, y, z
    c: tuple[float, float, float]  # interpolation coefficients (FP16 on the link)
    fallback: int  # bit i: axis i outside its largest set (saturated low-gain law)
    seq: int  # increases by one per received sample


class OnboardApp:
    """The ``gsic`` app of the vehicle behind a connected :class:`CflibDriver`."""

    def __init__(self, driver: CflibDriver) -> None:
        self.driver = driver
        self._lock = threading.Lock()
        self._latest: OnboardSample | None = None
        self._seq = 0
        self._block = None

    @property
    def _cf(self):  # noqa: ANN202 - cflib's Crazyflie (untyped)
        cf = self.driver.crazyflie
        if cf is None:
            raise FlightError(f"{self.driver.uri}: not connected")
        return cf

    def check(self) -> None:
        """Refuse (a user error) a firmware without the app."""
        cf = self._cf
        missing = [
            n for n in APP_PARAMETERS if cf.param.toc.get_element_by_complete_name(n) is None
        ]
        missing += [
            n for n in (*APP_LOG, "gsic.fallback")
            if cf.log.toc.get_element_by_complete_name(n) is None
        ]  # fmt: skip
        if missing:
            raise UserInputError(
                f"{self.driver.uri}: the firmware has no onboard position loop "
                f"({', '.join(missing)} missing from its TOC); build the app into the firmware "
                "and flash it: `groundstation onboard export MISSION -o DIR`, then "
                "`make CRAZYFLIE_BASE=<firmware checkout>` in DIR and "
                "`cfloader flash build/cf2.bin stm32-fw` (DIR/README.md)"
            )

    def upload(self, blob: bytes) -> None:
        """Write the pieces (``trajectory.bin``) at offset 0 of the trajectory memory."""
        from cflib.crazyflie.mem import MemoryElement
        from cflib.crazyflie.mem.trajectory_memory import Poly4D

        mems = self._cf.mem.get_mems(MemoryElement.TYPE_TRAJ)
        if not mems:
            raise UserInputError(
                f"{self.driver.uri}: the firmware reports no trajectory memory; the onboard loop "
                "reads its pieces from the high-level commander's trajectory memory"
            )
        mem = mems[0]
        pieces = []
        size = 4 * PIECE_FLOATS
        for i in range(0, len(blob), size):
            f = struct.unpack(f"<{PIECE_FLOATS}f", blob[i : i + size])
            polys = [Poly4D.Poly(list(f[8 * a : 8 * a + 8])) for a in range(4)]
            pieces.append(Poly4D(f[32], *polys))
        mem.trajectory = pieces
        if not mem.write_data_sync():
            raise FlightError(f"{self.driver.uri}: writing the trajectory memory failed")
        logger.info("trajectory memory: %d pieces (%d bytes) written", len(pieces), len(blob))

    def select(self, *, pieces: int, steps: int) -> None:
        """Point the app at the upload and make it the firmware's controller."""
        for name, value in (
            ("gsic.run", 0),
            ("gsic.offset", 0),
            ("gsic.pieces", pieces),
            ("gsic.steps", steps),
            ("stabilizer.controller", OOT_CONTROLLER_ID),
        ):
            if not self.driver.set_parameter(name, str(value)):
                raise FlightError(f"{self.driver.uri}: setting {name} = {value} failed")

    def start_logging(self) -> None:
        from cflib.crazyflie.log import LogConfig

        conf = LogConfig(name="gs_onboard", period_in_ms=POSE_PERIOD_MS)
        conf.add_variable("gsic.k", "int32_t")
        for a in "xyz":
            conf.add_variable(f"gsic.u{a}", "float")
        for a in "xyz":
            conf.add_variable(f"gsic.c{a}", "FP16")
        conf.add_variable("gsic.fallback", "uint8_t")
        self._cf.log.add_config(conf)
        conf.data_received_cb.add_callback(self._on_data)
        conf.start()
        self._block = conf

    def _on_data(self, timestamp, data, logconf) -> None:
        t = self.driver.clock.now()
        with self._lock:
            self._seq += 1
            self._latest = OnboardSample(
                t=t,
                k=int(data["gsic.k"]),
                u=(float(data["gsic.ux"]), float(data["gsic.uy"]), float(data["gsic.uz"])),
                c=(float(data["gsic.cx"]), float(data["gsic.cy"]), float(data["gsic.cz"])),
                fallback=int(data["gsic.fallback"]),
                seq=self._seq,
            )

    def latest(self) -> OnboardSample | None:
        with self._lock:
            return self._latest

    def _run(self, value: int) -> None:
        try:
            self._cf.param.set_value("gsic.run", str(value))
        except Exception as exc:  # noqa: BLE001 - a lost link is the loop's failsafe
            logger.warning("gsic.run = %d not sent: %s", value, exc)

    def start(self, *, confirm: bool = False) -> None:
        """``gsic.run = 1``: the app reads the pieces and flies sample 0 at its next tick.

        ``confirm``: wait for the vehicle's echo (a lock-step simulation, whose time stands
        still meanwhile, so the track starts at a known tick; in real time the loop must
        not wait a round trip)."""
        if confirm:
            if not self.driver.set_parameter("gsic.run", "1"):
                logger.warning("gsic.run = 1 not confirmed")
            return
        self._run(1)

    def stop(self) -> None:
        """``gsic.run = 0``: the firmware's PID flies the setpoints again."""
        self._run(0)


def flash_simulated(uri: str, library: Path, *, pieces: int, steps: int) -> None:
    """``mock://N``: load the export's host build as the simulated firmware's app."""
    from groundstation.drivers.mock.faults import parse_mock_uri
    from groundstation.drivers.mock.link import get_simulated_crazyflie
    from groundstation.onboard.host import HostLibrary

    sim = get_simulated_crazyflie(parse_mock_uri(uri).number)
    sim.out_of_tree.load(HostLibrary(library), pieces=pieces, steps=steps)
