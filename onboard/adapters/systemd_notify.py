"""systemd's notify protocol (sd_notify(3)): READY=1, WATCHDOG=1, STATUS= and STOPPING=1
as datagrams on the AF_UNIX socket ``$NOTIFY_SOCKET`` names.

A sink of the service: each status message decides (in
:func:`onboard.core.readiness.liveness`) whether to say ready, whether to ping the
watchdog, and the status line. Without ``$NOTIFY_SOCKET`` (not under systemd, or a
unit that is not ``Type=notify``) it sends nothing. A failed send is counted in the
status, never raised: the manager's socket must not stop a flight.
"""

from __future__ import annotations

import logging
import os
import socket
import time
from typing import Any, Callable, Dict, Mapping, Optional

from onboard.core.readiness import liveness, warm_up_text
from onboard.ports import Sink
from onboard.sections import ServiceConfig

log = logging.getLogger("onboard.systemd")


def socket_address(value: str) -> str:
    """``$NOTIFY_SOCKET`` as Python's socket module takes it: "@name" is Linux's abstract
    namespace (a leading NUL byte)."""
    return "\0" + value[1:] if value.startswith("@") else value


class SystemdNotify(Sink):
    """Tells systemd when the service is ready, that it is alive, and where it stands."""

    status_name: Optional[str] = "systemd"

    def __init__(
        self,
        config: ServiceConfig,
        environ: Optional[Mapping[str, str]] = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        environ = os.environ if environ is None else environ
        self.config = config
        self.clock_ns = clock_ns
        self.address = environ.get("NOTIFY_SOCKET", "")
        watchdog_usec = environ.get("WATCHDOG_USEC", "")
        watchdog_pid = environ.get("WATCHDOG_PID", "")
        # The watchdog is ours when systemd set it for this process (WATCHDOG_PID, when
        # given, names the main process: a child of ours must not ping for us).
        ours = not watchdog_pid or watchdog_pid == str(os.getpid())
        self.watchdog_s: Optional[float] = (
            int(watchdog_usec) / 1e6 if watchdog_usec.isdigit() and ours else None
        )
        self._socket: Optional[socket.socket] = None
        self.started_ns = clock_ns()
        self.ready = False
        self.ready_without_link = ""
        self.stopping = False
        self.pings = 0
        self.pings_withheld = 0
        self.sent = 0
        self.failed = 0
        self.last_error = ""
        self.last_text = ""
        # In the status message only under a manager: elsewhere there is nothing to say.
        self.status_name = "systemd" if self.address else None

    @property
    def enabled(self) -> bool:
        return bool(self.address)

    def send(self, **fields: str) -> bool:
        """One notification (``READY="1"``, ``STATUS="..."``, ...); False when it failed or
        there is no socket."""
        if not self.enabled:
            return False
        payload = "".join(f"{key}={value}\n" for key, value in fields.items())
        try:
            if self._socket is None:
                self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
                # A manager that stops reading must not stop the service: a full
                # socket fails the send (counted) instead of blocking the event loop.
                self._socket.setblocking(False)
            self._socket.sendto(payload.encode(), socket_address(self.address))
        except OSError as error:
            self.failed += 1
            self.last_error = f"{self.address}: {error}"
            if self.failed == 1:
                log.warning("systemd notify socket %s", self.last_error)
            return False
        self.sent += 1
        return True

    def warm_up_progress(self, done: int, total: int, building: str = "") -> None:
        fields = {"STATUS": warm_up_text(done, total, building)}
        if self.watchdog_s is not None:
            # Warming up is progress: each shape that finishes keeps the watchdog fed.
            fields["WATCHDOG"] = "1"
        self.send(**fields)

    async def __aenter__(self) -> SystemdNotify:
        self.started_ns = self.clock_ns()
        if self.watchdog_s is not None:
            period_s = 1.0 / self.config.status_hz
            if period_s > self.watchdog_s / 2:
                log.warning(
                    "the watchdog (WatchdogSec %g s) is fed once a status message, every "
                    "%g s ([service] status_hz): set WatchdogSec to at least %g s",
                    self.watchdog_s,
                    period_s,
                    2 * period_s,
                )
        return self

    def put(self, topic: str, message: Mapping[str, Any], data: bytes) -> None:
        if topic != "status" or not self.enabled:
            return
        waited_s = (self.clock_ns() - self.started_ns) / 1e9
        now = liveness(
            message,
            waited_s,
            self.config.ready_link_wait_s,
            self.config.detector_stall_s,
            self.ready,
        )
        fields: Dict[str, str] = {}
        if now.ready and not self.ready:
            fields["READY"] = "1"
            self.ready = True
            self.ready_without_link = now.ready_without_link
            if now.ready_without_link:
                log.warning("ready without the autopilot: %s", now.ready_without_link)
        if message.get("state") == "stopping" and not self.stopping:
            fields["STOPPING"] = "1"
            self.stopping = True
        if self.watchdog_s is not None:
            if now.alive:
                fields["WATCHDOG"] = "1"
                self.pings += 1
            else:
                self.pings_withheld += 1
        fields["STATUS"] = now.text
        self.last_text = now.text
        self.send(**fields)

    async def __aexit__(self, *exc: object) -> None:
        if not self.stopping:
            self.send(STOPPING="1", STATUS="stopping")
            self.stopping = True
        if self._socket is not None:
            self._socket.close()
            self._socket = None

    def status(self) -> Dict[str, Any]:
        return {
            "notify_socket": self.enabled,
            "ready": self.ready,
            "ready_without_link": self.ready_without_link,
            "watchdog_s": self.watchdog_s,
            "pings": self.pings,
            "pings_withheld": self.pings_withheld,
            "failed": self.failed,
            "last_error": self.last_error,
            "text": self.last_text,
        }
