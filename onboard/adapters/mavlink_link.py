"""The MAVLink link over pymavlink: one connection, read on a thread, fed into the core.

An async context manager that owns the connection (UDP in or out, TCP, or a
serial port: any pymavlink connection string). A reader thread parses frames
without blocking the event loop and hands each message to the loop through a
bounded queue (full: the message is dropped and counted). On the loop side it
behaves as a companion computer does:

- a HEARTBEAT every second as MAV_TYPE_ONBOARD_CONTROLLER with
  MAV_AUTOPILOT_INVALID, from component 191 unless configured otherwise;
- it locks onto the first autopilot whose heartbeat is steady (or the
  configured system and component: :mod:`onboard.core.autopilot_lock`), takes
  state only from that autopilot's component, its gimbals and the address its
  heartbeats come from, and sends only there (a stray datagram from another
  port no longer receives our packets); everything else is counted, by reason;
- with ``signing_key`` it verifies MAVLink 2 signatures (unsigned and wrongly
  signed frames are rejected and counted) and signs its own frames; the
  signature is checked before a stream's timestamp is stored
  (:mod:`onboard.core.signing`), so forged frames cannot poison it; without,
  signed frames are counted as signed by an unknown key;
- a ``udpin`` port that another process has bound already is a one-line error,
  not a stream taken silently;
- it asks for the streams it needs with MAV_CMD_SET_MESSAGE_INTERVAL once
  locked, and again after the autopilot reboots or the link comes back;
- it runs TIMESYNC and answers the autopilot's own TIMESYNC requests.

Nothing that arrives raises out of the link: bad frames, unknown ids, other
systems, silence and reboots are counted in :meth:`MavlinkLink.health`.
"""

from __future__ import annotations

import asyncio
import errno
import socket
import threading
import time
from typing import Any, Callable, Dict, Hashable, List, Optional, Sequence, Tuple, cast

from onboard.adapters.link_base import (
    MAV_CMD_SET_MESSAGE_INTERVAL,
    TelemetryLinkBase,
    route,
    undecodable,
)
from onboard.adapters.protocols import MavlinkConnection, UdpServerConnection
from onboard.adapters.pymavlink_import import DIALECT, mavutil
from onboard.adapters.sockets import bind_problem, grow_receive_buffer, kernel_drops
from onboard.core import signing
from onboard.core.autopilot_lock import AutopilotLock
from onboard.core.camera_protocol import Command, CommandHandler
from onboard.core.link_health import LinkHealth
from onboard.core.mavlink_map import STREAMS_HZ
from onboard.core.targets import MavlinkOut
from onboard.core.telemetry import Telemetry
from onboard.errors import OnboardError
from onboard.ports import RawListener
from onboard.sections import TelemetryConfig
from onboard.settings import host_port

QUEUE_LIMIT = 4096
#: The largest datagram a UDP link reads (pymavlink's own limit).
UDP_MAX_PACKET_LEN = 65535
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
        self._queue: Optional[asyncio.Queue[Tuple[int, Any, Optional[Hashable]]]] = None
        self._loop: Optional[asyncio.AbstractEventLoop] = None
        self._stop = threading.Event()
        self._reader: Optional[threading.Thread] = None
        self._target: Optional[Tuple[int, int]] = None
        self.lock = AutopilotLock(
            config.system_id,
            config.component_id,
            int(config.link_timeout_ms * 1e6),
            config.state_components,
            relock_after_ns=int(config.relock_after_s * 1e9),
            pinned=_pinned_address(config),
        )
        self.streams_requested = 0
        #: Signed frames refused, by the reason of :func:`onboard.core.signing.check`
        #: (written by the reader thread only).
        self.signature_refusals: Dict[str, int] = {}
        #: The last autopilot HEARTBEAT of each sender (its autopilot type, at the lock).
        self._heartbeats: Dict[Tuple[int, int], Any] = {}
        #: Other components of ours (serve_component): heartbeat and command handler, and
        #: the encoder of each (its own sequence numbers).
        self._components: Dict[int, Tuple[MavlinkOut, CommandHandler]] = {}
        self._component_mavs: Dict[int, Any] = {}
        #: Commands to those components, from the locked autopilot's address, answered.
        self.commands_served = 0

    @property
    def _connection(self) -> MavlinkConnection:
        assert self._conn is not None, "use the link inside `async with`"
        return self._conn

    # -- lifecycle ---------------------------------------------------------------

    async def __aenter__(self) -> MavlinkLink:
        _refuse_a_bound_port(self.config.connection)
        try:
            self._conn = mavutil.mavlink_connection(
                self.config.connection,
                source_system=self.config.source_system,
                source_component=self.config.source_component,
                dialect=DIALECT,
                autoreconnect=True,
                robust_parsing=True,
            )
        except Exception as error:  # pymavlink raises bare OSErrors, SerialExceptions, ...
            raise MavlinkLinkError(
                f"telemetry.connection {self.config.connection!r} cannot be opened: {error}"
            ) from None
        if isinstance(self._conn, mavutil.mavudp):
            # Room for bursts and floods before the kernel drops the autopilot's datagrams.
            self.stats.receive_buffer_bytes = grow_receive_buffer(
                self._conn.port, self.config.receive_buffer_bytes
            )
        if self.config.signing_key:
            self._connection.setup_signing(
                bytes.fromhex(self.config.signing_key), sign_outgoing=True
            )
            verify_signatures_first(self._connection.mav, self.signature_refusals)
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
            self._read_kernel_drops()  # the last count, while the socket is open
            self._conn.close()

    # -- the reader thread -------------------------------------------------------

    def _read_forever(self) -> None:
        conn = self._connection
        udp = isinstance(conn, mavutil.mavudp)
        while not self._stop.is_set():
            try:
                # Over UDP the datagram's address goes with its messages: who sent it is
                # part of who the message is from.
                arrived = self._read_udp(conn) if udp else [(conn.recv_msg(), None)]
            except Exception:
                arrived = []
                self.stats.bad_frames += 1
            arrived = [(m, a) for m, a in arrived if m is not None]
            if not arrived:
                try:
                    conn.select(0.05)
                except Exception:
                    self._stop.wait(0.05)
                continue
            arrival = self._now_ns()
            assert self._loop is not None
            try:
                for msg, address in arrived:
                    self._loop.call_soon_threadsafe(self._enqueue, arrival, msg, address)
            except RuntimeError:
                return  # the loop is closed: we are shutting down

    @staticmethod
    def _read_udp(conn: Any) -> List[Tuple[Any, Optional[Hashable]]]:
        try:
            data, address = conn.port.recvfrom(UDP_MAX_PACKET_LEN)
        except BlockingIOError:
            return []
        except OSError as error:
            if error.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                return []
            raise
        messages = conn.mav.parse_buffer(data) or []
        return [(m, address) for m in messages]

    def _enqueue(self, arrival_ns: int, msg: Any, address: Optional[Hashable]) -> None:
        assert self._queue is not None
        try:
            self._queue.put_nowait((arrival_ns, msg, address))
        except asyncio.QueueFull:
            self.stats.queue_drops += 1

    # -- the loop side -----------------------------------------------------------

    async def _consume(self) -> None:
        assert self._queue is not None
        while True:
            arrival_ns, msg, address = await self._queue.get()
            try:
                self._handle(arrival_ns, msg, address)
            except Exception:
                self.stats.bad_frames += 1

    def _handle(self, arrival_ns: int, msg: Any, address: Optional[Hashable] = None) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA" and "signature" in str(getattr(msg, "reason", "")).lower():
            # A signed frame refused was counted by its reason when its signature was
            # checked ("signature: <why>"); what is left had no signature at all.
            if not _signed(bytes(getattr(msg, "data", b""))):
                self.stats.refuse("unsigned")
            return
        if undecodable(kind, self.stats):
            return
        sender = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == "HEARTBEAT":
            event = None
            if self._is_autopilot(msg):
                self._heard(address)
                event = self.lock.heartbeat(sender, address, arrival_ns)
                self._heartbeats[sender] = msg
        else:
            event = self.lock.message(sender, address, arrival_ns)
        if event is not None:
            self._lock(sender, self._heartbeats[sender], event)
        if kind == "COMMAND_LONG" and self._for_a_component(msg, address):
            self._serve(arrival_ns, msg)
            return
        if not self.lock.accepts(sender, address):
            return
        frame = bytes(msg.get_msgbuf())
        for listener in self._raw_listeners:
            listener(arrival_ns, "in", frame)
        recovered = self.stats.note_message(arrival_ns, sender, msg.get_seq(), kind)
        self._deliver(arrival_ns, kind, msg, frame)
        if self._needs_streams_again(recovered):
            self._request_streams()

    def _for_a_component(self, msg: Any, address: Optional[Hashable]) -> bool:
        """A command to a component we serve, from the locked autopilot's address: the
        autopilot (or the router at that address) routes a ground station's commands to
        us. From anywhere else it is the lock's to refuse and count."""
        return (
            int(msg.target_system) == self.config.source_system
            and int(msg.target_component) in self._components
            and self.lock.locked is not None
            and address == self.lock.address
        )

    def _serve(self, arrival_ns: int, msg: Any) -> None:
        component = int(msg.target_component)
        for listener in self._raw_listeners:
            listener(arrival_ns, "in", bytes(msg.get_msgbuf()))
        params = tuple(float(getattr(msg, f"param{i}")) for i in range(1, 8))
        command = Command(
            msg.get_srcSystem(), msg.get_srcComponent(), int(msg.command), cast(Any, params)
        )
        self.commands_served += 1
        self.send(self._components[component][1](command), component)

    def serve_component(
        self, component: int, heartbeat: MavlinkOut, on_command: CommandHandler
    ) -> None:
        """Speak for another component of ours too (the camera): its HEARTBEAT with ours,
        the commands addressed to it to ``on_command``, its answers sent from it. Its own
        sequence numbers; the link's signing."""
        mav = mavutil.mavlink.MAVLink(None, self.config.source_system, component)
        mav.signing = self._connection.mav.signing
        self._components[component] = (heartbeat, on_command)
        self._component_mavs[component] = mav

    def _deliver(self, arrival_ns: int, kind: str, msg: Any, frame: bytes) -> None:
        """A message the checks above let through, to what reads it: here the core, through
        :func:`route` (the MAVSDK backend hands the frame to MAVSDK instead)."""
        route(kind, msg, arrival_ns, self.telemetry, self)

    @staticmethod
    def _is_autopilot(msg: Any) -> bool:
        return (
            msg.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID
            and msg.type not in NOT_AUTOPILOTS
        )

    def _heard(self, address: Optional[Hashable]) -> None:
        """An autopilot's heartbeat from ``address``: before the lock our heartbeats go to
        every address an autopilot beats from (a udpin link has no other way to reach one)."""
        conn = self._connection
        if self.lock.locked is None and address is not None and getattr(conn, "udp_server", False):
            server = cast(UdpServerConnection, conn)
            server.clients.add(address)
            server.clients_last_alive[address] = time.time()

    def _lock(self, sender: Tuple[int, int], heartbeat: Any, event: str) -> None:
        relock = self._target is not None
        self._target = sender
        self.stats.system_id = sender[0]
        self.stats.note_event(event)
        self.autopilot_type = heartbeat.autopilot
        self._connection.target_system, self._connection.target_component = sender
        if relock:
            self.stats.reset_sequences()
        assert self.locked is not None
        self.locked.set()
        self._request_streams()

    def _send(self, message: Any, mav: Any = None) -> None:
        conn = self._connection
        mav = conn.mav if mav is None else mav
        address = self.lock.address
        if address is not None and getattr(conn, "udp_server", False):
            # Replies go to the locked autopilot only, whoever else has written to us.
            server = cast(UdpServerConnection, conn)
            server.clients = {address}
            server.clients_last_alive = {address: time.time()}
        try:
            buf = message.pack(mav)
            mav.seq = (mav.seq + 1) % 256
            conn.write(buf)
        except OSError:
            return  # nobody at the other end yet: the next beat tries again
        for listener in self._raw_listeners:
            listener(self._now_ns(), "out", bytes(buf))

    def send(self, messages: Sequence[MavlinkOut], component: Optional[int] = None) -> int:
        """Encode each message by its name and send it to the locked autopilot (which
        routes it on to the ground station), from our component or from ``component``
        (one :meth:`serve_component` serves); none before an autopilot is locked."""
        if self._target is None or self._conn is None:
            self.unsent += len(messages)
            return 0
        mav = self._connection.mav if component is None else self._component_mavs[component]
        for message in messages:
            self._send(getattr(mav, f"{message.name}_encode")(**message.as_kwargs()), mav)
        return len(messages)

    def health(self) -> LinkHealth:
        conn = self._conn
        if conn is not None and not self.config.signing_key:
            # Without a key nothing is verified: say how many frames carried a signature.
            self.stats.signed_unverified = int(conn.mav.signing.sig_count)
        for reason, count in self.lock.refused.items():
            self.stats.refused[reason] = count
        self._read_kernel_drops()
        for reason, count in list(self.signature_refusals.items()):
            self.stats.refused[f"signature: {reason}"] = count
        self.stats.other_systems = self.lock.refused.get("other system", 0)
        return super().health()

    def _read_kernel_drops(self) -> None:
        conn = self._conn
        if isinstance(conn, mavutil.mavudp) and conn.port.fileno() >= 0:
            drops = kernel_drops(conn.port)
            if drops is not None:  # a closed socket says nothing: the last count stays
                self.stats.kernel_drops = drops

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
        for component, (heartbeat, _) in self._components.items():
            mav = self._component_mavs[component]
            self._send(mav.heartbeat_encode(**heartbeat.as_kwargs()), mav)

    def on_timesync_request(self, ts1: int) -> None:
        # The autopilot asks us: answer with our time, echoing its ts1.
        self._send(self._connection.mav.timesync_encode(self._now_ns(), ts1))

    def _send_timesync(self, ts1: int) -> None:
        self._send(self._connection.mav.timesync_encode(0, ts1))


def _pinned_address(config: TelemetryConfig) -> Optional[Tuple[str, int]]:
    """``autopilot_address`` as the (IP, port) that ``recvfrom`` reports, for a UDP link;
    None when unset or the link is not UDP (a serial port has one autopilot)."""
    if not config.autopilot_address or not config.connection.startswith(("udp", "udpin")):
        return None
    host, port = host_port(config.autopilot_address)
    try:
        return socket.gethostbyname(host), port
    except OSError as error:
        raise MavlinkLinkError(
            f"telemetry.autopilot_address {config.autopilot_address!r}: {host} does not "
            f"resolve ({error})"
        ) from None


def _refuse_a_bound_port(connection: str) -> None:
    """A one-line error when ``udpin:HOST:PORT`` is bound by another process already (its
    socket would share the port and take the stream, silently)."""
    if not connection.startswith("udpin:"):
        return
    try:
        host, port = host_port(connection[len("udpin:") :])
    except ValueError:
        return  # pymavlink says what is wrong with the string itself
    problem = bind_problem(socket.SOCK_DGRAM, host, port)
    # Only a held port: any other problem, pymavlink's own error names better.
    if problem is not None and problem.in_use:
        raise MavlinkLinkError(
            f"telemetry.connection {connection!r}: {problem.text} (a second service, a GCS or "
            "a router on the same port)"
        )


def _signed(frame: bytes) -> bool:
    """Whether ``frame`` is a MAVLink 2 frame whose header says it carries a signature."""
    return len(frame) > 2 and frame[0] == 0xFD and bool(frame[2] & 0x01)


def verify_signatures_first(mav: Any, refusals: Dict[str, int]) -> None:
    """Make ``mav`` (a pymavlink ``MAVLink``) check each signed frame with
    :func:`onboard.core.signing.check`: the signature before the timestamp, so that a
    frame without the key's signature stores nothing (pymavlink 2.4.50 stores the
    stream's timestamp first: one forged frame with a timestamp near 2⁴⁸ shuts the real
    autopilot out). The streams' timestamps stay in pymavlink's own book; a refusal is
    counted in ``refusals`` by its reason."""
    book = mav.signing

    def check_signature(msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        verdict = signing.check(
            book.secret_key,
            bytes(msgbuf),
            src_system,
            src_component,
            book.stream_timestamps,
            book.timestamp,
        )
        if verdict.refusal is not None:
            refusals[verdict.refusal] = refusals.get(verdict.refusal, 0) + 1
            return False
        book.stream_timestamps[verdict.stream] = verdict.timestamp
        # What we send next is stamped after the newest genuine frame, as the spec asks.
        book.timestamp = max(book.timestamp, verdict.timestamp)
        return True

    mav.check_signature = check_signature
