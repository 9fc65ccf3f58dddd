"""What both telemetry backends share: tasks, health, the TIMESYNC book, reboot handling.

A backend subclasses :class:`TelemetryLinkBase`, opens its connection in
``__aenter__`` (then calls ``_start``) and implements ``_send_timesync`` and
``_request_streams``; the rest is here, once.
"""

from __future__ import annotations

import asyncio
import contextlib
import time
from typing import Any, Callable, Dict, List, Optional, Protocol, Sequence

from onboard.core.camera_protocol import CommandHandler
from onboard.core.link_health import LinkHealth, LinkStats
from onboard.core.targets import MavlinkOut
from onboard.core.telemetry import Telemetry
from onboard.sections import TelemetryConfig

MAV_CMD_SET_MESSAGE_INTERVAL = 511
#: A TIMESYNC request not answered within this is forgotten (lost, or a deaf autopilot).
TIMESYNC_FORGET_NS = 10_000_000_000


class Routes(Protocol):
    """Where :func:`route` sends what is not telemetry."""

    def on_timesync_request(self, ts1: int) -> Any:
        """The autopilot asks for our time (TIMESYNC with tc1 = 0)."""

    def on_timesync_reply(self, tc1: int, ts1: int, arrival_ns: int) -> None:
        """The autopilot answers one of our TIMESYNC requests (``ts1`` is ours)."""

    def on_command_ack(self, command: int, result: int) -> None:
        """A COMMAND_ACK (to our SET_MESSAGE_INTERVAL requests)."""


def undecodable(kind: str, stats: LinkStats) -> bool:
    """True, and counted, for what pymavlink could not decode: a bad frame (CRC, length)
    or a message id its dialect lacks."""
    if kind == "BAD_DATA":
        stats.bad_frames += 1
        return True
    if kind.startswith("UNKNOWN"):
        stats.unknown_ids += 1
        return True
    return False


def route(kind: str, msg: Any, arrival_ns: int, telemetry: Telemetry, routes: Routes) -> Any:
    """One message of the locked autopilot to where it belongs: TIMESYNC to the clock
    sync, COMMAND_ACK to the book of requests, everything else through the core's table
    into the telemetry. The one routing of both live backends and of a replayed log;
    returns what ``on_timesync_request`` returns (an awaitable, for MAVSDK)."""
    if kind == "TIMESYNC":
        if int(msg.tc1) == 0:
            return routes.on_timesync_request(int(msg.ts1))
        routes.on_timesync_reply(int(msg.tc1), int(msg.ts1), arrival_ns)
    elif kind == "COMMAND_ACK":
        routes.on_command_ack(int(msg.command), int(msg.result))
    else:
        telemetry.handle(kind, msg, arrival_ns)
    return None


class TelemetryLinkBase:
    """The backend-independent half of a telemetry link."""

    def __init__(
        self,
        config: TelemetryConfig,
        telemetry: Telemetry,
        now_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.config = config
        self.telemetry = telemetry
        self._now_ns = now_ns
        self.stats = LinkStats(int(config.link_timeout_ms * 1e6))
        self._tasks: List[asyncio.Future[Any]] = []
        self._pending_timesync: Dict[int, int] = {}
        self._clock_reboots_seen = 0
        self.autopilot_type: Optional[int] = None
        self.stream_acks: Dict[int, int] = {}
        #: Messages of our own (onboard.core.targets) that could not be sent.
        self.unsent = 0
        # Made in _start: before 3.10 asyncio objects bind to the loop that
        # exists when they are created.
        self.locked: Optional[asyncio.Event] = None

    # -- for subclasses ------------------------------------------------------------

    async def __aenter__(self) -> TelemetryLinkBase:
        """Open the connection, then ``_start`` the tasks."""
        raise NotImplementedError

    async def __aexit__(self, *exc: object) -> None:
        """Stop the tasks, then close the connection."""
        raise NotImplementedError

    def _start(self, *coroutines: Any) -> None:
        """Create the lock event and start the backend's tasks and the common ones."""
        self.locked = asyncio.Event()
        self._tasks = [asyncio.ensure_future(c) for c in coroutines]
        self._tasks += [
            asyncio.ensure_future(self._every(1.0 / self.config.timesync_hz, self._timesync)),
            asyncio.ensure_future(self._every(0.2, self._watch)),
        ]

    async def _stop_tasks(self) -> None:
        for task in self._tasks:
            task.cancel()
        for task in self._tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task

    def _send_timesync(self, ts1: int) -> Any:
        """Send TIMESYNC(tc1=0, ts1); may return an awaitable."""
        raise NotImplementedError

    def _request_streams(self) -> Any:
        """Ask for every stream in STREAMS_HZ; may return an awaitable."""
        raise NotImplementedError

    def send(self, messages: Sequence[MavlinkOut], component: Optional[int] = None) -> int:
        """Send messages of our own; a backend without a way to counts them as unsent."""
        self.unsent += len(messages)
        return 0

    def serve_component(
        self, component: int, heartbeat: MavlinkOut, on_command: CommandHandler
    ) -> None:
        """Speak for another component of ours (:class:`onboard.ports.Link`); a backend
        that cannot send serves none."""

    def on_command_ack(self, command: int, result: int) -> None:
        if command == MAV_CMD_SET_MESSAGE_INTERVAL:
            self.stream_acks[result] = self.stream_acks.get(result, 0) + 1

    def on_timesync_request(self, ts1: int) -> Any:
        """Not answered unless the backend can (pymavlink does)."""
        return None

    def on_timesync_reply(self, tc1: int, ts1: int, arrival_ns: int) -> None:
        sent = self._pending_timesync.pop(ts1, None)
        if sent is not None:
            self.telemetry.add_timesync(sent, tc1, arrival_ns)

    def _needs_streams_again(self, link_recovered: bool) -> bool:
        """After a lost link comes back, or the autopilot rebooted: ask for streams again."""
        reboots = self.telemetry.clock.reboots
        rebooted = reboots != self._clock_reboots_seen
        if rebooted:
            self._clock_reboots_seen = reboots
            self.stats.reset_sequences()
        return link_recovered or rebooted

    # -- common ----------------------------------------------------------------------

    def health(self) -> LinkHealth:
        self.stats.reboots = self.telemetry.clock.reboots
        self.stats.time_travel = self.telemetry.clock.time_travel
        return self.stats.snapshot(self._now_ns())

    async def wait_locked(self, timeout_s: float) -> bool:
        """True once an autopilot is locked onto, False after the timeout."""
        assert self.locked is not None, "use the link inside `async with`"
        try:
            await asyncio.wait_for(self.locked.wait(), timeout_s)
        except asyncio.TimeoutError:
            return False
        return True

    async def _every(self, period_s: float, action: Callable[[], Any]) -> None:
        while True:
            result = action()
            if asyncio.iscoroutine(result):
                await result
            await asyncio.sleep(period_s)

    def _timesync(self) -> Any:
        if self.stats.system_id is None:
            return None
        now = self._now_ns()
        for ts1 in [t for t in self._pending_timesync if t < now - TIMESYNC_FORGET_NS]:
            del self._pending_timesync[ts1]
        self._pending_timesync[now] = now
        return self._send_timesync(now)

    def _watch(self) -> None:
        self.stats.check(self._now_ns())
