"""A flight log's MAVLink as the service's telemetry link: the recorded packets fed again.

:class:`LogFeed` owns no socket: its "link" is a list of (arrival ns, bytes) that a
log recorded (``/mavlink/in``) or an import made. :meth:`LogFeed.until` parses and
routes every packet that had arrived by a time, through the same
:func:`~onboard.adapters.link_base.route` as a live link, into the telemetry — so
``onboard replay`` and ``onboard log import`` read a log as the service read the
autopilot. It never transmits.
"""

from __future__ import annotations

import threading
from typing import Optional, Sequence, Tuple

from onboard.adapters.link_base import route, undecodable
from onboard.adapters.pymavlink_import import mavutil
from onboard.core.camera_protocol import CommandHandler
from onboard.core.link_health import LinkHealth, LinkStats
from onboard.core.targets import MavlinkOut
from onboard.core.telemetry import Telemetry
from onboard.ports import RawListener


class LogFeed:
    """A log's raw MAVLink into the service's telemetry, as the pymavlink link fed it in
    flight: parsed again, routed by :func:`~onboard.adapters.link_base.route`, each at
    its logged arrival; every packet also goes to the raw listeners (a new log)."""

    def __init__(
        self,
        packets: Sequence[Tuple[int, bytes]],
        telemetry: Telemetry,
        raw_listeners: Sequence[RawListener],
        timeout_ms: float,
    ) -> None:
        self.packets = packets
        self.telemetry = telemetry
        self.raw_listeners = list(raw_listeners)
        self.next = 0
        self.parser = mavutil.mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.stats = LinkStats(int(timeout_ms * 1e6))
        self._lock = threading.Lock()

    def until(self, t_ns: int) -> None:
        """Feed every packet that had arrived by ``t_ns`` (any thread)."""
        with self._lock:
            packets = self.packets
            while self.next < len(packets) and packets[self.next][0] <= t_ns:
                arrival_ns, data = packets[self.next]
                self.next += 1
                self._feed(arrival_ns, data)

    def _feed(self, arrival_ns: int, data: bytes) -> None:
        for listener in self.raw_listeners:
            listener(arrival_ns, "in", data)
        try:
            parsed = self.parser.parse_buffer(data) or []
        except Exception:
            self.stats.bad_frames += 1
            return
        for msg in parsed:
            kind = msg.get_type()
            if undecodable(kind, self.stats):
                continue
            sender = (msg.get_srcSystem(), msg.get_srcComponent())
            self.stats.system_id = sender[0]
            self.stats.note_message(arrival_ns, sender, msg.get_seq(), kind)
            route(kind, msg, arrival_ns, self.telemetry, self)

    # -- the routes of what is not telemetry ---------------------------------------------

    def on_timesync_request(self, ts1: int) -> None:
        return None  # the flight answered it; the answer is in /mavlink/out

    def on_timesync_reply(self, tc1: int, ts1: int, arrival_ns: int) -> None:
        # ts1 is the time the flight sent its request: our clock, echoed in the reply.
        self.telemetry.add_timesync(ts1, tc1, arrival_ns)

    def on_command_ack(self, command: int, result: int) -> None:
        return None

    def send(self, messages: Sequence[MavlinkOut], component: Optional[int] = None) -> int:
        return 0  # a replay never transmits: nobody is flying

    def serve_component(
        self, component: int, heartbeat: MavlinkOut, on_command: CommandHandler
    ) -> None:
        return None  # the flight's ground station spoke to the flight, not to the replay

    def health(self) -> LinkHealth:
        with self._lock:
            last = self.packets[self.next - 1][0] if self.next else 0
            return self.stats.snapshot(last)
