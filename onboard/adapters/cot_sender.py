"""Cursor-on-Target over UDP: a sink of the service that sends the confirmed tracks.

Owns one UDP socket. For each ``tracks`` message, the tracks due
(:func:`onboard.core.cot.due`, each at most ``[cot] rate_hz``) go as one datagram
per CoT event to ``[cot] address`` — a TAK client's UDP input, a TAK server's, or
a multicast group (ATAK's SA mesh is 239.2.3.1:6969). Event times are UTC, from
the wall clock at sending. A send that fails is counted, never raised.
"""

from __future__ import annotations

import socket
import time
from typing import Any, Callable, Dict, Mapping, Optional

from onboard.core import cot
from onboard.ports import Sink
from onboard.sections import CotConfig
from onboard.settings import host_port


class CotSender(Sink):
    """The confirmed tracks as CoT events, by UDP."""

    status_name = "cot"

    def __init__(
        self,
        config: CotConfig,
        vehicle_id: str,
        utc_ns: Callable[[], int] = time.time_ns,
    ) -> None:
        self.config = config
        self.vehicle_id = vehicle_id
        self.utc_ns = utc_ns
        host, port = host_port(config.address)
        self.address = (host, port)
        self._socket: Optional[socket.socket] = None
        self._last_sent: Dict[int, int] = {}
        self.sent = 0
        self.failed = 0
        self.last_error = ""

    async def __aenter__(self) -> CotSender:
        family = socket.AF_INET6 if ":" in self.address[0] else socket.AF_INET
        self._socket = socket.socket(family, socket.SOCK_DGRAM)
        if family == socket.AF_INET:
            # A multicast group on the local network only, as ATAK's own mesh sends.
            self._socket.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, 1)
        self._socket.setblocking(False)
        return self

    async def __aexit__(self, *exc: object) -> None:
        if self._socket is not None:
            self._socket.close()
            self._socket = None

    def put(self, topic: str, message: Mapping[str, Any], data: bytes) -> None:
        if topic != "tracks" or self._socket is None:
            return
        due, self._last_sent = cot.due(
            message["tracks"],
            self._last_sent,
            int(message["t_exposure_local_ns"]),
            self.config.rate_hz,
        )
        now = self.utc_ns()
        for record in due:
            try:
                self._socket.sendto(
                    cot.event(record, self.vehicle_id, now, self.config.stale_s), self.address
                )
                self.sent += 1
            except OSError as error:  # no route, a full buffer: counted, the flight goes on
                self.failed += 1
                self.last_error = f"{self.config.address}: {error}"

    def status(self) -> Dict[str, Any]:
        return {
            "address": self.config.address,
            "sent": self.sent,
            "failed": self.failed,
            "last_error": self.last_error,
        }
