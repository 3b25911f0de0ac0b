"""``fly --onboard``: the track flown by the vehicle's own position loop (docs/onboard.md).

The ground station flies take-off, the way to the start point, the hold and the landing
as in any flight (its controllers, its state machine, every failsafe). For the track it
hands over to the ``gsic`` out-of-tree controller app and watches:

1. before connecting (:func:`prepare_onboard`): the mission is exported
   (``groundstation onboard export``; refused with exit 2: a controller other than
   IC/eIC, z-distance mode, a trajectory longer than the trajectory memory); on
   ``mock://`` the export is built for the host, the "firmware image" of the simulated
   Crazyflie; a real vehicle must already carry the app (its firmware built with it);
2. after the preflight, before arming (:meth:`OnboardFlight.wrap`): on ``mock://`` the
   host build is loaded, then the TOCs are checked for the app (exit 2 without it), the
   pieces are written into the trajectory memory, ``gsic.pieces/steps`` set and the
   controller selected (``stabilizer.controller = 5``; with ``gsic.run = 0`` it flies the
   firmware's PID, so take-off and the go-to are as in any flight);
3. at the last sample of the hold before the track, ``gsic.run = 1`` (on a lock-step
   simulation the write is confirmed before the loop goes on); the state machine
   stays at that sample (still holding) until the app's log reports its first step
   ``j``, then jumps to track sample ``j`` and from there advances with the flight clock:
   track sample ``k`` is the sample the vehicle flew when it logged the pose shown at
   ``k`` (both blocks leave the vehicle at the same 10 ms tick), so the records pair the
   vehicle's logged pose with the reference it tracked;
4. each track tick records the app's logged inputs ``u``, ``c`` and fallback bits as the
   axes' outputs, and sends their cascade as the keep-alive setpoint the firmware's
   commander watchdog wants (the app ignores its content);
5. the first action that is not the nominal track (the track's end, any failsafe
   landing, a blind landing, a motor stop) sends ``gsic.run = 0``: the PID flies the
   ground station's setpoints again. The app reporting no new step for
   ``failsafe.stale_pose_s`` (it handed back: stop setpoint, supervisor, non-finite
   command, refused pieces), or not starting within :data:`START_TIMEOUT_S`, is a
   controller failure: the ground station lands it with the safety LQR.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from groundstation.control.controller import ControlOutput, ControlStatus
from groundstation.core.errors import FlightError, UserInputError
from groundstation.flight.machine import Action, ActionKind, FlightState, Mode
from groundstation.flight.phases import Phase
from groundstation.mission import Mission

logger = logging.getLogger(__name__)

START_TIMEOUT_S = 1.0
"""[s, flight clock] from ``gsic.run = 1`` to the app's first logged step, at most."""


class OnboardError(FlightError):
    """The onboard loop stopped or never started (the flight lands: controller failure)."""


@dataclass(frozen=True)
class OnboardDesign:
    """The export a flight uploads, and the host build standing in for the firmware."""

    directory: Path
    pieces: int
    steps: int  # samples of the track (100 Hz)
    trajectory: bytes  # trajectory.bin: the poly4d pieces
    library: Path | None  # the host build (mock://); None: the vehicle's firmware has the app
    info: dict[str, str]  # for the log's metadata
    stall_s: float  # [s] failsafe.stale_pose_s: longest time without a new onboard step

    def wrap(
        self, make_runner: Callable[[dict], Any], driver: Any, uri: str
    ) -> Callable[[dict], OnboardTrack]:
        """``make_runner`` for ``run_mission``: it sets the vehicle up (after the preflight,
        before arming), then builds the ground station's runner and wraps it."""
        from groundstation.drivers.onboard_app import OnboardApp, flash_simulated
        from groundstation.flight.mission_run import is_lockstep

        def make(buffers: dict) -> OnboardTrack:
            if self.library is not None:
                flash_simulated(uri, self.library, pieces=self.pieces, steps=self.steps)
            app = OnboardApp(driver)
            app.check()
            app.upload(self.trajectory)
            app.select(pieces=self.pieces, steps=self.steps)
            app.start_logging()
            return OnboardTrack(
                make_runner(buffers),
                app,
                driver.clock,
                self.stall_s,
                confirm_start=is_lockstep(uri),
            )

        return make


def prepare_onboard(mission: Mission, uri: str, directory: Path) -> OnboardDesign:
    """Export ``mission`` into ``directory`` for ``uri``; exit 2 (UserInputError) on what
    cannot fly onboard. ``mock://``: also the host build the simulated firmware runs."""
    from groundstation.onboard.export import export_mission
    from groundstation.onboard.host import build_host_library

    if uri.startswith("udp://"):
        raise UserInputError(
            f"--onboard with {uri}: a sim-cf server runs its firmware in another process, "
            "which cannot load the generated controller; fly --onboard on mock://N (the "
            "simulated Crazyflie in this process) or on a Crazyflie whose firmware has the app"
        )
    exp = export_mission(mission, directory)
    library = build_host_library(directory / "src") if uri.startswith("mock://") else None
    traj = exp.trajectory
    info = {
        "controller": exp.kind.value,
        "pieces": str(traj.pieces),
        "steps": str(traj.steps),
        "piece_duration_s": f"{traj.samples_per_piece * traj.Ts:g}",
        "fit_error_m": f"{traj.fit_error_m:.3g}",
        "design_keys": ",".join(f"{k}:{d.key}" for k, d in exp.designs.items()),
        "firmware": "host build in the simulated firmware" if library else "the vehicle's",
        "thrust_map": mission.vehicle.thrust_map.value,
    }
    return OnboardDesign(
        directory=directory,
        pieces=traj.pieces,
        steps=traj.steps,
        trajectory=traj.to_bytes(),
        library=library,
        info=info,
        stall_s=mission.failsafe.stale_pose_s,
    )


class OnboardTrack:
    """The ground station's axis runner, with the track handed to the vehicle.

    The flight loop calls :meth:`ticks` before each machine step, :meth:`outputs` for
    each flying action and :meth:`release` for every other action and at its end.
    """

    def __init__(
        self, inner: Any, app: Any, clock: Any, stall_s: float, *, confirm_start: bool = False
    ) -> None:
        self.inner = inner
        self._confirm_start = confirm_start  # wait for gsic.run = 1's echo (lock step)
        self.axes = inner.axes
        self.app = app
        self.clock = clock
        self._nominal: Any = None  # the mission's plan (a landing plan has no track)
        self._track0 = -1  # its first track sample
        self._stall_s = stall_s  # [s] longest time without a new logged step
        self._running = False
        self._done = False
        self._taken = False  # the vehicle has logged a step since gsic.run = 1
        self._start_t = math.nan
        self._start_seq = 0
        self._start_k = 0
        self._last_k = -1
        self._last_k_t = math.nan
        self._event: Callable[[str, str], None] = lambda level, text: None

    def step(self, states: Any, k: int) -> tuple[ControlOutput, ...]:
        return self.inner.step(states, k)

    def close(self) -> None:
        close = getattr(self.inner, "close", None)
        if close is not None:
            close()

    # -- the flight loop's hooks ------------------------------------------------------------
    def bind(self, event: Callable[[str, str], None]) -> None:
        self._event = event

    def ticks(self, state: FlightState, ticks: int) -> int:
        """Periods the machine advances this tick (``ticks`` when the app is not running)."""
        if not self._running or state.plan is not self._nominal or self._taken:
            return ticks
        s = self.app.latest()
        if s is None or s.seq <= self._start_seq or s.k == self._start_k:
            return 0  # still holding at the sample before the track
        self._taken = True
        self._last_k, self._last_k_t = s.k, s.t
        self._event(
            "info",
            f"onboard: the vehicle flies the track, sample {s.k - 1} logged "
            f"{s.t - self._start_t:.3f} s after gsic.run = 1",
        )
        return max(0, self._track0 + s.k - 1 - state.k)

    def outputs(self, action: Action) -> tuple[ControlOutput, ...] | None:
        """The vehicle's step on this tick, or None (the ground station's runner flies it)."""
        nominal = (
            action.kind is ActionKind.FLY
            and not action.new_plan
            and action.plan is not None
            and action.plan.phase_start(Phase.TRACK) >= 0
        )
        if nominal and self._nominal is None:
            self._nominal = action.plan
            self._track0 = action.plan.phase_start(Phase.TRACK)
        if (
            not nominal
            or action.plan is not self._nominal
            or action.mode not in (Mode.TRANSIT, Mode.TRACK)
        ):
            self.release()
            return None
        if not self._running and not self._done and action.k >= self._track0 - 1:
            self._start()
        if not self._running:
            return None
        now = self.clock.now()
        if not self._taken:
            if now - self._start_t > START_TIMEOUT_S:
                self.release()
                raise OnboardError(
                    f"the onboard loop did not start within {START_TIMEOUT_S:g} s of gsic.run = 1 "
                    "(no step in the gsic log; the console says why)"
                )
            return None
        s = self.app.latest()
        if s.k != self._last_k:
            self._last_k, self._last_k_t = s.k, now
        elif now - self._last_k_t > self._stall_s:
            self.release()
            raise OnboardError(
                f"the onboard loop logged no new step for {now - self._last_k_t:.2f} s "
                f"(at k = {s.k}); it handed back to the PID"
            )
        return tuple(
            ControlOutput(
                u=s.u[i],
                status=ControlStatus.FALLBACK if (s.fallback >> i) & 1 else ControlStatus.OK,
                c=s.c[i],
            )
            for i in range(3)
        )

    def release(self) -> None:
        """``gsic.run = 0`` once, if it was started: the PID flies the setpoints again."""
        if self._running:
            self.app.stop()
            self._running = False
            self._done = True
            self._event(
                "info",
                f"onboard: gsic.run = 0 after {max(self._last_k, 0)} samples; the firmware's PID "
                "flies the ground station's setpoints",
            )

    def _start(self) -> None:
        s = self.app.latest()
        self._start_seq = s.seq if s is not None else 0
        self._start_k = s.k if s is not None else 0
        self._start_t = self.clock.now()
        self.app.start(confirm=self._confirm_start)
        self._running = True
        self._event(
            "info", "onboard: gsic.run = 1; holding at the start until the vehicle's first step"
        )
