"""The MAVLink link over pymavlink: one connection, read on a thread, fed into the core.

An async context manager that owns the connection (UDP in or out, TCP, or a
serial port: any pymavlink connection string). A reader thread parses frames
without blocking the event loop and hands each message to the loop through a
bounded queue (full: the message is dropped and counted). On the loop side it
behaves as a companion computer does:

- a HEARTBEAT every second as MAV_TYPE_ONBOARD_CONTROLLER with
  MAV_AUTOPILOT_INVALID, from component 191 unless configured otherwise;
- it locks onto the first autopilot it hears (or the configured system id)
  and counts, then ignores, every other system;
- it asks for the streams it needs with MAV_CMD_SET_MESSAGE_INTERVAL once
  locked, and again after the autopilot reboots or the link comes back;
- it runs TIMESYNC and answers the autopilot's own TIMESYNC requests.

Nothing that arrives raises out of the link: bad frames, unknown ids, other
systems, silence and reboots are counted in :meth:`MavlinkLink.health`.
"""

from __future__ import annotations

import asyncio
import threading
import time
from typing import Any, Callable, Optional, Sequence, Tuple

from onboard.adapters.link_base import (
    MAV_CMD_SET_MESSAGE_INTERVAL,
    TelemetryLinkBase,
    route,
    undecodable,
)
from onboard.adapters.protocols import MavlinkConnection
from onboard.adapters.pymavlink_import import mavutil
from onboard.core.mavlink_map import STREAMS_HZ
from onboard.core.telemetry import Telemetry
from onboard.errors import OnboardError
from onboard.ports import RawListener
from onboard.types import TelemetryConfig

QUEUE_LIMIT = 4096
#: Autopilot types that are no autopilot: ground stations, companions, gimbals.
NOT_AUTOPILOTS = {
    mavutil.mavlink.MAV_TYPE_GCS,
    mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    mavutil.mavlink.MAV_TYPE_GIMBAL,
    mavutil.mavlink.MAV_TYPE_CAMERA,
    mavutil.mavlink.MAV_TYPE_ADSB,
}


class MavlinkLinkError(OnboardError):
    """The connection could not be opened (bad string, busy port, missing device)."""


class MavlinkLink(TelemetryLinkBase):
    """One MAVLink connection feeding a :class:`~onboard.core.telemetry.Telemetry`."""

    def __init__(
        self,
        config: TelemetryConfig,
        telemetry: Telemetry,
        now_ns: Callable[[], int] = time.monotonic_ns,
        raw_listeners: Sequence[RawListener] = (),
    ) -> None:
        super().__init__(config, telemetry, now_ns)
        self._raw_listeners = list(raw_listeners)
        self._conn: Optional[MavlinkConnection] = None
        self._queue: Optional[asyncio.Queue[Tuple[int, Any]]] = None
        self._loop: Optional[asyncio.AbstractEventLoop] = None
        self._stop = threading.Event()
        self._reader: Optional[threading.Thread] = None
        self._target: Optional[Tuple[int, int]] = None
        self.streams_requested = 0

    @property
    def _connection(self) -> MavlinkConnection:
        assert self._conn is not None, "use the link inside `async with`"
        return self._conn

    # -- lifecycle ---------------------------------------------------------------

    async def __aenter__(self) -> MavlinkLink:
        try:
            self._conn = mavutil.mavlink_connection(
                self.config.connection,
                source_system=self.config.source_system,
                source_component=self.config.source_component,
                dialect="ardupilotmega",
                autoreconnect=True,
                robust_parsing=True,
            )
        except Exception as error:  # pymavlink raises bare OSErrors, SerialExceptions, ...
            raise MavlinkLinkError(
                f"telemetry.connection {self.config.connection!r} cannot be opened: {error}"
            ) from None
        self._loop = asyncio.get_running_loop()
        self._queue = asyncio.Queue(QUEUE_LIMIT)
        self._reader = threading.Thread(
            target=self._read_forever, name="mavlink-reader", daemon=True
        )
        self._reader.start()
        self._start(self._consume(), self._every(1.0 / self.config.heartbeat_hz, self._heartbeat))
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self._stop_tasks()
        self._stop.set()
        if self._reader is not None:
            await asyncio.get_running_loop().run_in_executor(None, self._reader.join, 2.0)
        if self._conn is not None:
            self._conn.close()

    # -- the reader thread -------------------------------------------------------

    def _read_forever(self) -> None:
        conn = self._connection
        while not self._stop.is_set():
            try:
                msg = conn.recv_msg()
            except Exception:
                msg = None
                self.stats.bad_frames += 1
            if msg is None:
                try:
                    conn.select(0.05)
                except Exception:
                    self._stop.wait(0.05)
                continue
            arrival = self._now_ns()
            assert self._loop is not None
            try:
                self._loop.call_soon_threadsafe(self._enqueue, arrival, msg)
            except RuntimeError:
                return  # the loop is closed: we are shutting down

    def _enqueue(self, arrival_ns: int, msg: Any) -> None:
        assert self._queue is not None
        try:
            self._queue.put_nowait((arrival_ns, msg))
        except asyncio.QueueFull:
            self.stats.queue_drops += 1

    # -- the loop side -----------------------------------------------------------

    async def _consume(self) -> None:
        assert self._queue is not None
        while True:
            arrival_ns, msg = await self._queue.get()
            try:
                self._handle(arrival_ns, msg)
            except Exception:
                self.stats.bad_frames += 1

    def _handle(self, arrival_ns: int, msg: Any) -> None:
        kind = msg.get_type()
        if undecodable(kind, self.stats):
            return
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if self._target is None:
            if kind != "HEARTBEAT" or not self._is_autopilot(msg):
                return
            wanted = self.config.system_id
            if wanted and sender[0] != wanted:
                self.stats.other_systems += 1
                return
            self._lock(sender, msg)
        assert self._target is not None
        if sender[0] != self._target[0]:
            self.stats.other_systems += 1
            return
        buf = msg.get_msgbuf()
        for listener in self._raw_listeners:
            listener(arrival_ns, "in", bytes(buf))
        recovered = self.stats.note_message(arrival_ns, sender, msg.get_seq(), kind)
        route(kind, msg, arrival_ns, self.telemetry, self)
        if self._needs_streams_again(recovered):
            self._request_streams()

    @staticmethod
    def _is_autopilot(msg: Any) -> bool:
        return (
            msg.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID
            and msg.type not in NOT_AUTOPILOTS
        )

    def _lock(self, sender: Tuple[int, int], heartbeat: Any) -> None:
        self._target = sender
        self.stats.system_id = sender[0]
        self.autopilot_type = heartbeat.autopilot
        self._connection.target_system, self._connection.target_component = sender
        assert self.locked is not None
        self.locked.set()
        self._request_streams()

    def _send(self, message: Any) -> None:
        try:
            buf = message.pack(self._connection.mav)
            self._connection.mav.seq = (self._connection.mav.seq + 1) % 256
            self._connection.write(buf)
        except OSError:
            return  # nobody at the other end yet: the next beat tries again
        for listener in self._raw_listeners:
            listener(self._now_ns(), "out", bytes(buf))

    def _request_streams(self) -> None:
        if self._target is None or not self.config.request_streams:
            return
        mav = self._connection.mav
        for message_id, rate_hz in STREAMS_HZ.values():
            self._send(
                mav.command_long_encode(
                    self._target[0],
                    self._target[1],
                    MAV_CMD_SET_MESSAGE_INTERVAL,
                    0,
                    message_id,
                    1e6 / rate_hz,
                    0,
                    0,
                    0,
                    0,
                    0,
                )
            )
            self.streams_requested += 1

    def _heartbeat(self) -> None:
        self._send(
            self._connection.mav.heartbeat_encode(
                mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                0,
                0,
                mavutil.mavlink.MAV_STATE_ACTIVE,
            )
        )

    def on_timesync_request(self, ts1: int) -> None:
        # The autopilot asks us: answer with our time, echoing its ts1.
        self._send(self._connection.mav.timesync_encode(self._now_ns(), ts1))

    def _send_timesync(self, ts1: int) -> None:
        self._send(self._connection.mav.timesync_encode(0, ts1))
