"""The same telemetry decoded by MAVSDK (the native library inside the mavsdk 4 wheel),
behind the pymavlink link's checks.

MAVSDK is given a ``raw://`` connection: it never opens a socket of its own. The
pymavlink link (:class:`~onboard.adapters.mavlink_link.MavlinkLink`) owns the
connection and makes every decision about who may speak — the autopilot lock,
the pinned address, the MAVLink 2 signatures checked before any timestamp is
stored, the kernel's drops, the bound-port check — and hands MAVSDK only the
frames it believes, byte for byte. MAVSDK decodes them and its ``mavlink_direct``
plugin gives each message's fields back, which go into the same table and
timelines as the pymavlink link's. What MAVSDK sends (its requests to the
system it discovered) leaves through the same connection, signed with our key
and counted as ours; its own HEARTBEAT and TIMESYNC are not sent, since the link
beats and synchronises the clock once for both.

So both backends are equally hard to fool, a recorder logs the raw frames of
both, losses are counted from sequence numbers, and each message keeps the time
its datagram arrived (not the time MAVSDK's callback thread got to it).

What MAVSDK does not decode is not seen: a message id its dialect lacks never
comes back from it (counted as ``unknown_ids``).
"""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import math
import threading
import time
from types import SimpleNamespace
from typing import Any, Callable, Deque, Optional, Sequence, Tuple

from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
from mavsdk.asyncio.system import System
from mavsdk.connection_result import ConnectionResult
from mavsdk.logging import LogLevel, log_subscribe
from mavsdk.mavsdk import Configuration, Mavsdk

from onboard.adapters.link_base import route
from onboard.adapters.mavlink_link import QUEUE_LIMIT, MavlinkLink
from onboard.adapters.pymavlink_import import mavutil
from onboard.core.telemetry import Telemetry
from onboard.errors import OnboardError
from onboard.ports import RawListener
from onboard.sections import TelemetryConfig

#: MAVSDK's own messages that the link sends once for both backends instead.
SENT_BY_THE_LINK = frozenset({"HEARTBEAT", "TIMESYNC"})
#: How often the reader looks for the locked system among MAVSDK's (it appears with the
#: first frame handed over).
FIND_SYSTEM_S = 0.05

LOG = logging.getLogger("onboard.mavsdk")
#: MAVSDK's errors that are none here, logged as debug: its raw connection's first send,
#: made as it starts and before any system is known, has nowhere to go.
HARMLESS = frozenset({"Sending message failed"})


class MavsdkLinkError(OnboardError):
    """MAVSDK could not be started."""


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
        if message in HARMLESS:
            level = LogLevel.DEBUG
        LOG.log(levels.get(level, logging.INFO), "%s", message)
        return True  # handled: MAVSDK prints nothing itself

    log_subscribe(handler)


def _fields(fields_json: str) -> SimpleNamespace:
    """MAVSDK's JSON of a message as attributes. JSON has no NaN or infinity: MAVSDK writes
    a non-finite float as null, which is read back as NaN, so that the plausibility gates
    refuse and count it as they do pymavlink's (a None would pass as a malformed message,
    uncounted)."""

    def finite_or_nan(value: Any) -> Any:
        if value is None:
            return math.nan
        if isinstance(value, list):
            return [finite_or_nan(item) for item in value]
        return value

    return SimpleNamespace(**{k: finite_or_nan(v) for k, v in json.loads(fields_json).items()})


class MavsdkLink(MavlinkLink):
    """The pymavlink link's connection and checks, with MAVSDK decoding what they let in."""

    def __init__(
        self,
        config: TelemetryConfig,
        telemetry: Telemetry,
        now_ns: Callable[[], int] = time.monotonic_ns,
        raw_listeners: Sequence[RawListener] = (),
    ) -> None:
        super().__init__(config, telemetry, now_ns, raw_listeners)
        self._mavsdk: Optional[Mavsdk] = None
        self._direct: Any = None
        #: (name, arrival ns) of each frame handed to MAVSDK and not yet given back, oldest
        #: first: a message MAVSDK gives back takes its frame's arrival.
        self._arrivals: Deque[Tuple[str, int]] = collections.deque(maxlen=QUEUE_LIMIT)
        #: Parses what MAVSDK sends (on MAVSDK's thread), to send it as ours.
        self._outgoing = mavutil.mavlink.MAVLink(None)
        self._outgoing.robust_parsing = True
        self._outgoing_lock = threading.Lock()
        self._subscribed: Optional[int] = None
        self._reader_task: Optional[asyncio.Future[Any]] = None
        #: MAVSDK's messages sent through the link, and its HEARTBEATs and TIMESYNCs not
        #: sent (the link's own go instead).
        self.mavsdk_sent = 0
        self.mavsdk_replaced = 0

    async def __aenter__(self) -> MavsdkLink:
        _route_mavsdk_logs()
        self._loop = asyncio.get_running_loop()
        # Our ids, and no heartbeat of MAVSDK's own before it knows a system.
        self._mavsdk = Mavsdk(
            Configuration.create_manual(
                self.config.source_system, self.config.source_component, False
            )
        )
        result = self._mavsdk.add_any_connection("raw://")
        if result != ConnectionResult.SUCCESS:
            self._mavsdk.destroy()
            raise MavsdkLinkError(f"MAVSDK refused its raw connection: {result.name}")
        self._mavsdk.subscribe_raw_bytes_to_be_sent(self._mavsdk_sends)
        try:
            await super().__aenter__()
        except BaseException:
            self._mavsdk.destroy()
            raise
        self._reader_task = asyncio.ensure_future(self._read_mavsdk())
        self._tasks.append(self._reader_task)
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await super().__aexit__(*exc_info)
        if self._direct is not None:
            self._direct.destroy()
        if self._mavsdk is not None:
            self._mavsdk.destroy()

    # -- into MAVSDK ---------------------------------------------------------------

    def _deliver(self, arrival_ns: int, kind: str, msg: Any, frame: bytes) -> None:
        assert self._mavsdk is not None
        self._arrivals.append((kind, arrival_ns))
        self._mavsdk.pass_received_raw_bytes(frame)

    def _lock(self, sender: Tuple[int, int], heartbeat: Any, event: str) -> None:
        super()._lock(sender, heartbeat, event)
        if self._subscribed is not None and self._subscribed != sender[0]:
            # Another system took the lock: read MAVSDK's messages of that one.
            assert self._reader_task is not None
            self._reader_task.cancel()
            self._reader_task = asyncio.ensure_future(self._read_mavsdk())
            self._tasks.append(self._reader_task)

    # -- out of MAVSDK --------------------------------------------------------------

    async def _read_mavsdk(self) -> None:
        assert self.locked is not None
        assert self._mavsdk is not None
        await self.locked.wait()
        wanted = self.stats.system_id
        system = None
        while system is None:
            system = next(
                (s for s in self._mavsdk.get_systems() if s.get_system_id() == wanted), None
            )
            if system is None:
                await asyncio.sleep(FIND_SYSTEM_S)
        if self._direct is not None:
            self._direct.destroy()
        self._direct = MavlinkDirectAsync(System(system))
        self._subscribed = wanted
        # Frames handed over before the subscription never come back.
        self._arrivals.clear()
        async for message in self._direct.subscribe_message(""):
            try:
                self._from_mavsdk(message)
            except Exception:
                self.stats.bad_frames += 1

    def _from_mavsdk(self, message: Any) -> None:
        kind = str(message.message_name)
        if message.system_id != self._subscribed:
            return
        route(kind, _fields(message.fields_json), self._arrival_of(kind), self.telemetry, self)

    def _arrival_of(self, kind: str) -> int:
        """The arrival of the oldest frame of ``kind`` handed over and not given back; the
        older frames of other kinds before it, MAVSDK did not decode (counted)."""
        for index, (name, arrival_ns) in enumerate(self._arrivals):
            if name == kind:
                for _ in range(index + 1):
                    self._arrivals.popleft()
                self.stats.unknown_ids += index
                return arrival_ns
        return self._now_ns()  # not handed over by us: cannot happen on a raw connection

    def _mavsdk_sends(self, frame: bytes) -> None:
        """What MAVSDK would send (on any of its threads): sent by the link, as ours."""
        with self._outgoing_lock:
            try:
                messages = self._outgoing.parse_buffer(frame) or []
            except Exception:
                return  # pymavlink cannot read it: nothing of ours goes out unread
        loop = self._loop
        for message in messages:
            kind = message.get_type()
            if kind == "BAD_DATA":
                continue
            if kind in SENT_BY_THE_LINK:
                self.mavsdk_replaced += 1
                continue
            if loop is not None:
                try:
                    loop.call_soon_threadsafe(self._send_for_mavsdk, message)
                except RuntimeError:
                    return  # the loop is closed: we are shutting down

    def _send_for_mavsdk(self, message: Any) -> None:
        if self._conn is not None:
            self.mavsdk_sent += 1
            self._send(message)
