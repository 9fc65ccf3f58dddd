"""The same telemetry through MAVSDK (the native library inside the mavsdk 4 wheel).

MAVSDK owns the connection, the heartbeat and the autopilot discovery; we
subscribe to every incoming message through its ``mavlink_direct`` plugin
and feed the fields into the same table and timelines as the pymavlink
link, so that both backends give the same state.

What this backend cannot give, and why:

- **Raw bytes**: MAVSDK hands over decoded fields (JSON), never the frame, so
  the flight recorder cannot log raw MAVLink from it.
- **Losses and bad frames**: no sequence numbers and no CRC failures reach
  Python; ``lost_packets`` and ``bad_frames`` stay 0.
- **Timesync applied to messages**: MAVSDK's own timesync is not applied to
  message times and its offset is not exposed. We run TIMESYNC ourselves
  through ``mavlink_direct``; the replies' arrival times include MAVSDK's
  callback thread, so the best round trip is a little longer than pymavlink's.
- **Other systems**: MAVSDK separates systems itself; a second autopilot is
  simply not subscribed, and not counted.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from types import SimpleNamespace
from typing import Any, Callable, Dict, Optional

from mavsdk.asyncio import Configuration, Mavsdk
from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.logging import LogLevel, log_subscribe
from mavsdk.plugins.mavlink_direct import MavlinkMessage

from onboard.adapters.link_base import MAV_CMD_SET_MESSAGE_INTERVAL, TelemetryLinkBase, route
from onboard.core.mavlink_map import STREAMS_HZ
from onboard.core.telemetry import Telemetry
from onboard.errors import OnboardError
from onboard.sections import TelemetryConfig


class MavsdkLinkError(OnboardError):
    """MAVSDK could not open the connection."""


def mavsdk_url(connection: str) -> str:
    """A pymavlink connection string in MAVSDK's URL form.

    ``udpin:127.0.0.1:14550`` → ``udpin://127.0.0.1:14550``, ``udpout:…`` →
    ``udpout://…``, ``tcp:HOST:PORT`` → ``tcpout://HOST:PORT``, and a serial
    port ``/dev/ttyTHS0,921600`` → ``serial:///dev/ttyTHS0:921600``. A string
    that already has ``://`` is passed through.
    """
    if "://" in connection:
        return connection
    for prefix, scheme in (
        ("udpin:", "udpin"),
        ("udpout:", "udpout"),
        ("udp:", "udpin"),
        ("tcp:", "tcpout"),
        ("tcpin:", "tcpin"),
    ):
        if connection.startswith(prefix):
            return f"{scheme}://{connection[len(prefix) :]}"
    if connection.startswith("/dev/") or connection.startswith("COM"):
        device, _, baud = connection.partition(",")
        return f"serial://{device}:{baud or 57600}"
    raise MavsdkLinkError(
        f"telemetry.connection {connection!r} has no MAVSDK form; use udpin:HOST:PORT, "
        "udpout:HOST:PORT, tcp:HOST:PORT or /dev/DEVICE,BAUD"
    )


LOG = logging.getLogger("onboard.mavsdk")


def _route_mavsdk_logs() -> None:
    """MAVSDK prints its log to stdout by default; that would break `--json` lines.

    Its messages go to Python logging instead (``onboard.mavsdk``), where the
    service's log configuration decides what is shown.
    """
    levels = {
        LogLevel.DEBUG: logging.DEBUG,
        LogLevel.INFO: logging.INFO,
        LogLevel.WARN: logging.WARNING,
        LogLevel.ERROR: logging.ERROR,
    }

    def handler(level: Any, message: str, file: Optional[str], line: int) -> bool:
        LOG.log(levels.get(level, logging.INFO), "%s", message)
        return True  # handled: MAVSDK prints nothing itself

    log_subscribe(handler)


def _fields(fields_json: str) -> SimpleNamespace:
    return SimpleNamespace(**json.loads(fields_json))


class MavsdkLink(TelemetryLinkBase):
    """One MAVSDK connection feeding a :class:`~onboard.core.telemetry.Telemetry`."""

    def __init__(
        self,
        config: TelemetryConfig,
        telemetry: Telemetry,
        now_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        super().__init__(config, telemetry, now_ns)
        self._mavsdk: Any = None
        self._direct: Any = None
        self._system: Any = None

    async def __aenter__(self) -> MavsdkLink:
        url = mavsdk_url(self.config.connection)
        _route_mavsdk_logs()
        configuration = Configuration.create_manual(
            self.config.source_system, self.config.source_component, True
        )
        self._mavsdk = Mavsdk(configuration)
        try:
            await self._mavsdk.add_any_connection(url)
        except Exception as error:  # MavsdkConnectionError, or a C++ exception's text
            self._mavsdk.destroy()
            raise MavsdkLinkError(
                f"telemetry.connection {self.config.connection!r} ({url}) cannot be opened "
                f"by MAVSDK: {error}"
            ) from None
        self._start(self._run())
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self._stop_tasks()
        if self._direct is not None:
            self._direct.destroy()
        if self._mavsdk is not None:
            self._mavsdk.destroy()

    # -- the loop side -----------------------------------------------------------

    async def _find_autopilot(self) -> Any:
        wanted = self.config.system_id
        while True:
            system = await self._mavsdk.first_autopilot(timeout_s=1.0)
            if system is not None and (not wanted or await system.get_system_id() == wanted):
                return system
            if system is not None:
                for candidate in await self._mavsdk.get_systems():
                    if await candidate.get_system_id() == wanted:
                        return candidate

    async def _run(self) -> None:
        self._system = await self._find_autopilot()
        self.stats.system_id = await self._system.get_system_id()
        self._direct = MavlinkDirectAsync(self._system)
        assert self.locked is not None
        self.locked.set()
        helpers = [
            asyncio.ensure_future(self._every(1.0 / self.config.timesync_hz, self._timesync)),
            asyncio.ensure_future(self._every(0.2, self._watch)),
        ]
        await self._request_streams()
        try:
            async for message in self._direct.subscribe_message(""):
                try:
                    await self._handle(self._now_ns(), message)
                except Exception:
                    self.stats.bad_frames += 1
        finally:
            for helper in helpers:
                helper.cancel()

    async def _handle(self, arrival_ns: int, message: Any) -> None:
        kind = message.message_name
        fields = _fields(message.fields_json)
        # MAVSDK gives no sequence numbers: losses cannot be counted.
        sender = (message.system_id, message.component_id)
        recovered = self.stats.note_message(arrival_ns, sender, None, kind)
        if kind == "HEARTBEAT":
            self.autopilot_type = getattr(fields, "autopilot", None)
        route(kind, fields, arrival_ns, self.telemetry, self)
        if self._needs_streams_again(recovered):
            await self._request_streams()

    async def _send(self, name: str, fields: Dict[str, Any]) -> None:
        message = MavlinkMessage(
            message_name=name,
            system_id=self.config.source_system,
            component_id=self.config.source_component,
            target_system_id=self.stats.system_id or 0,
            target_component_id=1,
            fields_json=json.dumps(fields),
        )
        with contextlib.suppress(Exception):  # MavlinkDirectError: the link is down
            await self._direct.send_message(message)

    async def _request_streams(self) -> None:
        if not self.config.request_streams or self.stats.system_id is None:
            return
        for message_id, rate_hz in STREAMS_HZ.values():
            await self._send(
                "COMMAND_LONG",
                {
                    "target_system": self.stats.system_id,
                    "target_component": 1,
                    "command": MAV_CMD_SET_MESSAGE_INTERVAL,
                    "confirmation": 0,
                    "param1": float(message_id),
                    "param2": 1e6 / rate_hz,
                    "param3": 0.0,
                    "param4": 0.0,
                    "param5": 0.0,
                    "param6": 0.0,
                    "param7": 0.0,
                },
            )

    async def _send_timesync(self, ts1: int) -> None:
        await self._send("TIMESYNC", {"tc1": 0, "ts1": ts1})
