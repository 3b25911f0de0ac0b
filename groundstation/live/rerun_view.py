"""A running flight in Rerun: the entities of ``groundstation replay``, batch by batch.

The recording is the replay's (groundstation.replay: blueprint, statics,
``send_steps``, ``send_events``), so a live view and a replay of the same
flight look the same; the time line is the run time, and the viewer follows
the newest data. The recording goes to a viewer's gRPC server: the web
viewer's proxy (``rerun --serve-web``) or a native viewer (``rerun``).

Several vehicles: one scene as the replay shows it, each vehicle under ``world/<name>/``
with its own reference path, body and trail colour, its series ending in ``/<name>``.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence

import numpy as np
import rerun as rr

from groundstation import replay as rp
from groundstation.flightlog.reader import StepArrays
from groundstation.records import StepRecord

logger = logging.getLogger(__name__)

APPLICATION_ID = "groundstation_live"


class RerunLive:
    """A LiveSink that sends each batch to the recording ``rec`` (see :meth:`connect`).

    ``reference_path``: the one vehicle's (K, 3) [m]; ``vehicles``: several vehicles'
    names and reference paths instead (None for one vehicle).
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        *,
        document: str,
        reference_path: np.ndarray | None,
        fence: tuple[np.ndarray, np.ndarray] | None,
        vehicles: Mapping[str, np.ndarray | None] | None = None,
    ) -> None:
        self.rec = rec
        self._colors: dict[str | None, tuple[int, int, int]] = {}
        if vehicles:
            rp.send_statics(rec, document=document, reference_path=None, fence=fence, body=False)
            for j, (name, path) in enumerate(vehicles.items()):
                self._colors[name] = rp.vehicle_color(j)
                rp.send_vehicle_statics(rec, name, reference_path=path, color=self._colors[name])
        else:
            rp.send_statics(rec, document=document, reference_path=reference_path, fence=fence)
        self.rows: dict[str, int] = {}
        self._styled: set[str | None] = set()

    @classmethod
    def connect(
        cls,
        url: str,
        *,
        recording_id: str,
        axes: Sequence[str],
        document: str,
        reference_path: np.ndarray | None,
        fence: tuple[np.ndarray, np.ndarray] | None,
        vehicles: Mapping[str, np.ndarray | None] | None = None,
    ) -> RerunLive:
        """The sink of a recording sent to the Rerun gRPC server at ``url``."""
        rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        layout = rp.blueprint_for_axes(list(axes), vehicles=tuple(vehicles or ()))
        rec.connect_grpc(url, default_blueprint=layout)
        return cls(
            rec, document=document, reference_path=reference_path, fence=fence, vehicles=vehicles
        )

    def send(
        self,
        steps: list[StepRecord],
        events: list[tuple[float, str, str]],
        vehicle: str | None = None,
    ) -> None:
        # take-off/landing steps may have fewer controlled axes than the track: one batch per run
        start = 0
        for i in range(1, len(steps) + 1):
            if i == len(steps) or len(steps[i].axes) != len(steps[start].axes):
                a = StepArrays.from_steps(steps[start:i])
                styles = vehicle not in self._styled
                if vehicle is None:
                    rp.send_steps(self.rec, a, self.rows, styles=styles)
                else:
                    rp.send_steps(
                        self.rec,
                        a,
                        self.rows,
                        styles=styles,
                        vehicle=vehicle,
                        color=self._colors[vehicle],
                    )
                self._styled.add(vehicle)
                start = i
        if vehicle is not None:
            events = [(t, level, f"{vehicle}: {text}") for t, level, text in events]
        rp.send_events(self.rec, events, self.rows)

    def close(self) -> None:
        self.rec.flush(timeout_sec=10.0)
        self.rec.disconnect()
