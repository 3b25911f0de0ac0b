"""A running flight as a Foxglove WebSocket server: the log's topics and schemas, live.

Every channel of the flight log (docs/contracts.md#topics) is advertised with
the same protobuf schema as in the MCAP file (``writer.topic_schemas``), and
each step's messages are the bytes the log writes (``writer.encode_step``),
stamped with the same log time. So a Foxglove layout made for a log opens the
live stream unchanged, and the other way round. Several vehicles: each one's step
topics ``/<name>/…`` and its events named for it, as in their log.
"""

from __future__ import annotations

import logging
import math

import foxglove
from foxglove_schemas_protobuf.Log_pb2 import Log

from groundstation.flightlog import writer as w
from groundstation.records import StepRecord

logger = logging.getLogger(__name__)


class FoxgloveLive:
    """A LiveSink serving the flight on ``ws://host:port`` (foxglove-sdk's WebSocket server)."""

    def __init__(
        self,
        *,
        host: str,
        port: int,
        start_time_ns: int,
        name: str,
        vehicles: tuple[str, ...] = (),
    ) -> None:
        self._context = foxglove.Context()
        self._start_ns = start_time_ns
        self._channels: dict[str, foxglove.Channel] = {}
        for topic, (schema_name, data) in w.topic_schemas().items():
            names = (
                [w.vehicle_topic(v, topic) for v in vehicles]
                if vehicles and topic in w.STEP_TOPICS
                else [topic]
            )
            for channel in names:
                self._channels[channel] = foxglove.Channel(
                    channel,
                    schema=foxglove.Schema(name=schema_name, encoding="protobuf", data=data),
                    message_encoding="protobuf",
                    context=self._context,
                )
        self.server = foxglove.start_server(name=name, host=host, port=port, context=self._context)
        self._steps: dict[str | None, int] = {}

    @property
    def port(self) -> int:
        return int(self.server.port)

    def send(
        self,
        steps: list[StepRecord],
        events: list[tuple[float, str, str]],
        vehicle: str | None = None,
    ) -> None:
        n = self._steps.get(vehicle, 0)
        frame = w.BODY_FRAME if vehicle is None else vehicle
        for record in steps:
            ns = self._start_ns + round(record.t * 1e9)
            for topic, data in w.encode_step(record, ns, n, body_frame=frame):
                channel = topic if vehicle is None else w.vehicle_topic(vehicle, topic)
                self._channels[channel].log(data, log_time=ns)
            n += 1
        self._steps[vehicle] = n
        for t, level, text in events:
            ns = self._start_ns + (round(t * 1e9) if math.isfinite(t) else 0)
            message = Log(level=w.EVENT_LEVELS.get(level, Log.INFO), message=text)
            message.name = w.EVENT_SOURCE if vehicle is None else vehicle
            message.timestamp.seconds, message.timestamp.nanos = divmod(ns, 1_000_000_000)
            self._channels[w.TOPIC_EVENTS].log(message.SerializeToString(), log_time=ns)

    def close(self) -> None:
        self.server.stop()
