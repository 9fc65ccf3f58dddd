"""Foxglove live: the ground station's messages served over the Foxglove WebSocket protocol.

Owns one WebSocket server of Foxglove's own SDK (``foxglove-sdk``, Python 3.10 or
newer: a ground station's Python, not JetPack 5's). Every message the ground
station hears goes out on the channels the flight log has, with the same
schema names and JSON Schemas (:func:`onboard.core.foxglove.live_records`;
the schemas are the recorder's), so that Foxglove shows a live flight with the
layout it shows a recorded one with. Watching one vehicle, the topics are the
log's (``/onboard/detections``, ``/vehicle/track``, ...); watching every vehicle,
each vehicle's are under ``/<vehicle_id>``. Timestamps are the ground station's
UTC clock at arrival. A vehicle's frames as JPEG (``[zenoh] image_hz``) become
``/camera/image``, with the boxes of the detections message of the same frame as
``/camera/annotations`` on the image's timestamp.
"""

from __future__ import annotations

import binascii
import json
from typing import Any, Dict, List, Mapping, Tuple

from onboard.adapters.recorder import schema_bytes
from onboard.core.foxglove import Record, live_image_records, live_records
from onboard.core.messages import IMAGE
from onboard.errors import OnboardError


class FoxgloveLive:
    """A Foxglove WebSocket server on ``host:port`` (0: a free port, :attr:`port` says which)."""

    def __init__(self, host: str, port: int, per_vehicle: bool) -> None:
        try:
            import foxglove  # lazy: the ground station's optional part, Python >= 3.10
        except ImportError:
            raise OnboardError(
                "onboard gcs: --foxglove needs Foxglove's SDK on Python 3.10 or newer "
                "(pip install 'onboard-detector[foxglove]')"
            ) from None
        self._foxglove: Any = foxglove
        self._context = foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name="onboard gcs", host=host, port=port, context=self._context
            )
        except Exception as error:  # the SDK's own error type: the port, the address
            raise OnboardError(
                f"onboard gcs: --foxglove {host}:{port}: cannot serve there: {error}"
            ) from None
        self.per_vehicle = per_vehicle
        self._channels: Dict[Tuple[str, str], Any] = {}
        self.sent: Dict[str, int] = {}
        #: Messages of the right schema name without what the log's channels are made of.
        self.refused = 0
        #: The last detections messages by (vehicle, frame): what an image's boxes are.
        self._recent: Dict[Tuple[str, int], Mapping[str, Any]] = {}

    @property
    def port(self) -> int:
        return int(self._server.port)

    def _channel(self, topic: str, schema_name: str) -> Any:
        key = (topic, schema_name)
        channel = self._channels.get(key)
        if channel is None:
            schema = self._foxglove.Schema(
                name=schema_name, encoding="jsonschema", data=schema_bytes(schema_name)
            )
            channel = self._channels[key] = self._foxglove.Channel(
                topic, schema=schema, message_encoding="json", context=self._context
            )
        return channel

    def put(self, topic: str, vehicle_id: str, message: Mapping[str, Any], utc_ns: int) -> None:
        """One message the ground station heard, on every channel the log makes of it."""
        try:
            if topic == "image" and message.get("schema") == IMAGE:
                shown = self._recent.get((vehicle_id, int(message["frame_index"])))
                records = live_image_records(message, shown, utc_ns)
            else:
                records = live_records(topic, message, utc_ns)
                if topic == "detections":
                    self._remember(vehicle_id, message)
        except (KeyError, TypeError, ValueError, AttributeError, binascii.Error):
            self.refused += 1
            return
        self._log(vehicle_id, records, utc_ns)

    def _remember(self, vehicle_id: str, message: Mapping[str, Any]) -> None:
        self._recent[(vehicle_id, int(message["frame"]["index"]))] = message
        while len(self._recent) > 64:  # insertion order: the oldest first
            del self._recent[next(iter(self._recent))]

    def _log(self, vehicle_id: str, records: List[Record], utc_ns: int) -> None:
        prefix = f"/{vehicle_id}" if self.per_vehicle else ""
        for channel_topic, schema_name, record in records:
            data = json.dumps(record, separators=(",", ":")).encode()
            self._channel(prefix + channel_topic, schema_name).log(data, log_time=utc_ns)
            self.sent[channel_topic] = self.sent.get(channel_topic, 0) + 1

    def close(self) -> None:
        self._server.stop()
