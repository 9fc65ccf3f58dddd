"""Who the autopilot is, over real MAVLink on loopback UDP: spoofers, strays, signatures."""

from __future__ import annotations

import asyncio
import socket
import threading
import time
from dataclasses import replace
from typing import Any, Callable, List, Optional, Tuple, cast

import pytest

from onboard.adapters.mavlink_link import MavlinkLink, MavlinkLinkError
from onboard.adapters.pymavlink_import import mavutil
from onboard.adapters.telemetry_source import open_link
from onboard.core.telemetry import Telemetry
from tests.adapters.harness import DEFAULTS, free_udp_port
from tools import fuzz_link
from tools.fuzz_link import LAT_E7, LON_E7

KEY = bytes(range(32))
WRONG_KEY = bytes(range(1, 33))
MS = 1_000_000
#: The attacks below, on both backends: the MAVSDK backend decodes what the same checks
#: let through.
BOTH_BACKENDS = pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])


class Sender:
    """A MAVLink sender of its own (its own UDP port), as a spoofer or an autopilot would be."""

    def __init__(self, port: int, system: int, component: int, key: Optional[bytes] = None):
        self.conn = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=system, source_component=component
        )
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True)
        # Receive what the link sends back (its socket is ours: the same port).
        self.conn.port.setblocking(False)

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(
            mavutil.mavlink.MAV_TYPE_QUADROTOR, mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 4
        )

    def position(self, relative_m: float, t_ms: int) -> None:
        self.conn.mav.global_position_int_send(
            t_ms,
            485216000,
            90576000,
            int((400 + relative_m) * 1000),
            int(relative_m * 1000),
            0,
            0,
            0,
            0,
        )

    def attitude(self, roll_rad: float, t_ms: int) -> None:
        self.conn.mav.attitude_send(t_ms, roll_rad, 0.0, 0.0, 0.0, 0.0, 0.0)

    def received(self) -> int:
        """Datagrams the link sent to this sender."""
        count = 0
        while True:
            try:
                self.conn.port.recvfrom(65535)
            except BlockingIOError:
                return count
            count += 1

    def close(self) -> None:
        self.conn.close()


def run_link(
    seconds: float, scenario: Callable[[int, threading.Event], None], **changes: Any
) -> Tuple[MavlinkLink, int]:
    """A real link on udpin, the scenario's senders in a thread, for ``seconds``; and
    when the senders were told to stop (monotonic ns): ask for the state before it, as
    on a busy machine the link closes long after the last sample."""
    port = free_udp_port()
    config = replace(DEFAULTS.telemetry, connection=f"udpin:127.0.0.1:{port}", **changes)
    telemetry = Telemetry(config, DEFAULTS.camera)
    done = threading.Event()

    async def main() -> Tuple[MavlinkLink, int]:
        async with open_link(config, telemetry) as opened:
            link = cast(MavlinkLink, opened)
            thread = threading.Thread(target=scenario, args=(port, done), daemon=True)
            thread.start()
            await asyncio.sleep(seconds)
            stopped_ns = time.monotonic_ns()
            done.set()
            thread.join(5)
            return link, stopped_ns

    return asyncio.run(main())


def autopilot_stream(sender: Sender, done: threading.Event, relative_m: float = 40.0) -> None:
    """An autopilot: a heartbeat a second (here 5), position and attitude at 20 Hz."""
    start = time.monotonic()
    beat = 0.0
    while not done.is_set():
        now = time.monotonic() - start
        t_ms = int(now * 1000) + 10_000
        if now >= beat:
            sender.heartbeat()
            beat += 0.2
        sender.position(relative_m, t_ms)
        sender.attitude(0.0, t_ms)
        time.sleep(0.05)


@BOTH_BACKENDS
def test_a_spoofer_neither_keeps_the_autopilot_out_nor_changes_the_state(backend: str) -> None:
    seen: List[int] = []

    def scenario(port: int, done: threading.Event) -> None:
        # A sender that speaks first: one HEARTBEAT as system 1, then silence.
        first = Sender(port, 1, 1)
        first.heartbeat()
        time.sleep(0.3)
        autopilot = Sender(port, 1, 1)
        threading.Thread(target=autopilot_stream, args=(autopilot, done), daemon=True).start()
        time.sleep(1.0)
        # Component 99 of the autopilot's system, and the autopilot's own ids from another
        # port: 777 m and a roll of 1 rad, 100 times each.
        component_99 = Sender(port, 1, 99)
        same_ids = Sender(port, 1, 1)
        for i in range(100):
            for spoofer in (component_99, same_ids):
                spoofer.position(777.0, 20_000 + i)
                spoofer.attitude(1.0, 20_000 + i)
            time.sleep(0.005)
        # A stray datagram from yet another port: the link must not start sending to it.
        stray = Sender(port, 200, 1)
        stray.heartbeat()
        done.wait(10)
        seen.append(stray.received() + first.received())
        for sender in (first, component_99, same_ids, stray, autopilot):
            sender.close()

    link, stopped_ns = run_link(3.0, scenario, backend=backend)
    health = link.health()
    assert health.system_id == 1
    assert link.lock.address is not None
    state = link.telemetry.state_at(stopped_ns - 100 * MS)
    assert state.altitude_relative_m == pytest.approx(40.0, abs=0.5)
    assert state.attitude == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-6)
    refused = dict(health.refused)
    assert refused["other component"] >= 200
    assert refused["another address"] >= 200
    assert refused["other system"] >= 1  # the stray's heartbeat
    assert seen == [0]  # neither the first speaker nor the stray got a single packet
    assert list(health.events) == ["locked onto autopilot 1/1"]


def test_a_port_bound_by_another_process_is_one_line() -> None:
    port = free_udp_port()
    holder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    holder.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as pymavlink binds
    holder.bind(("127.0.0.1", port))
    config = replace(DEFAULTS.telemetry, connection=f"udpin:127.0.0.1:{port}")

    async def main() -> None:
        async with MavlinkLink(config, Telemetry(config, DEFAULTS.camera)):
            pass

    try:
        with pytest.raises(MavlinkLinkError, match=f"port {port} is in use by another process"):
            asyncio.run(main())
    finally:
        holder.close()


@BOTH_BACKENDS
def test_with_a_key_only_frames_signed_with_it_are_believed(backend: str) -> None:
    def scenario(port: int, done: threading.Event) -> None:
        signed = Sender(port, 1, 1, KEY)
        unsigned = Sender(port, 2, 1)
        wrong = Sender(port, 3, 1, WRONG_KEY)
        threading.Thread(target=autopilot_stream, args=(signed, done), daemon=True).start()
        for other in (unsigned, wrong):
            threading.Thread(
                target=autopilot_stream, args=(other, done, 777.0), daemon=True
            ).start()
        done.wait(10)
        for sender in (signed, unsigned, wrong):
            sender.close()

    link, stopped_ns = run_link(2.5, scenario, signing_key=KEY.hex(), backend=backend)
    health = link.health()
    assert health.system_id == 1
    state = link.telemetry.state_at(stopped_ns - 100 * MS)
    assert state.altitude_relative_m == pytest.approx(40.0, abs=0.5)
    refused = dict(health.refused)
    # Each refused frame counted once, under what was wrong with it.
    assert refused["unsigned"] > 50
    assert refused["signature: wrong signature"] > 50
    assert "unsigned or wrongly signed" not in refused


def test_without_a_key_signed_frames_are_counted_as_signed_by_an_unknown_key() -> None:
    def scenario(port: int, done: threading.Event) -> None:
        signed = Sender(port, 1, 1, KEY)
        autopilot_stream(signed, done)
        signed.close()

    link, _ = run_link(1.5, scenario)
    health = link.health()
    assert health.system_id == 1
    assert health.signed_unverified > 20


def poisoned_heartbeats(port: int, link_id: int, count: int = 256) -> None:
    """Forged HEARTBEATs as the autopilot (1/1, its link id) with a signature made without
    the key and a timestamp near 2⁴⁸: what poisons pymavlink 2.4.50's signing book."""
    forger = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    forger.signing.secret_key = WRONG_KEY
    forger.signing.sign_outgoing = True
    forger.signing.link_id = link_id
    forger.signing.timestamp = 2**48 - 2 - count
    out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for _ in range(count):
            frame = forger.heartbeat_encode(
                mavutil.mavlink.MAV_TYPE_QUADROTOR,
                mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                0,
                0,
                4,
            ).pack(forger)
            out.sendto(frame, ("127.0.0.1", port))
            time.sleep(0.001)
    finally:
        out.close()


@BOTH_BACKENDS
def test_forged_frames_with_a_far_timestamp_do_not_shut_the_signed_autopilot_out(
    backend: str,
) -> None:
    heights = [40.0]

    def scenario(port: int, done: threading.Event) -> None:
        autopilot = Sender(port, 1, 1, KEY)

        def stream() -> None:
            fuzz_link.stream(
                autopilot.conn.port,
                autopilot.conn.mav,
                port,
                done,
                {},
                lambda t: [("autopilot", LAT_E7, LON_E7, heights[-1])],
            )

        threading.Thread(target=stream, daemon=True).start()
        time.sleep(1.0)
        poisoned_heartbeats(port, autopilot.conn.mav.signing.link_id)
        heights.append(60.0)  # what the autopilot says after the poison must be believed
        done.wait(10)
        autopilot.close()

    link, stopped_ns = run_link(3.0, scenario, signing_key=KEY.hex(), backend=backend)
    health = link.health()
    assert health.system_id == 1
    assert health.state == "ok"
    assert link.telemetry.state_at(stopped_ns - 100 * MS).altitude_relative_m == pytest.approx(
        60.0, abs=0.5
    )
    refused = dict(health.refused)
    assert refused.get("signature: wrong signature", 0) > 0
    assert "signature: old timestamp (a replay)" not in refused


def test_a_replayed_signed_frame_is_refused_as_old() -> None:
    def scenario(port: int, done: threading.Event) -> None:
        autopilot = Sender(port, 1, 1, KEY)
        frames: List[bytes] = []
        for _ in range(5):
            msg = autopilot.conn.mav.heartbeat_encode(
                mavutil.mavlink.MAV_TYPE_QUADROTOR,
                mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                0,
                0,
                4,
            )
            frames.append(msg.pack(autopilot.conn.mav))
        replayer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for frame in frames + frames:  # each frame twice: the second time a replay
            replayer.sendto(frame, ("127.0.0.1", port))
            time.sleep(0.01)
        replayer.close()
        done.wait(10)
        autopilot.close()

    link, _ = run_link(1.0, scenario, signing_key=KEY.hex())
    refused = dict(link.health().refused)
    assert refused.get("signature: old timestamp (a replay)", 0) >= 1


class BoundAutopilot:
    """An autopilot sending from a port it holds already (so the link can be pinned to it)."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.address = f"127.0.0.1:{self.sock.getsockname()[1]}"
        self.mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def stream(self, port: int, done: threading.Event, relative_m: float, pause: Any) -> None:
        """Heartbeats at 5 Hz and positions at 20 Hz to ``port`` until ``done``; silent while
        ``pause()`` is true."""
        here = [("autopilot", LAT_E7, LON_E7, relative_m)]
        fuzz_link.stream(self.sock, self.mav, port, done, {}, lambda t: None if pause(t) else here)

    def close(self) -> None:
        self.sock.close()


def spoofer_flood(port: int, done: threading.Event, relative_m: float = 900.0) -> None:
    """The autopilot's ids from another port, streaming ten times an autopilot's rate."""
    spoofer = Sender(port, 1, 1)
    flood = [("spoofer", LAT_E7, LON_E7, relative_m)] * 10
    fuzz_link.stream(spoofer.conn.port, spoofer.conn.mav, port, done, {}, lambda t: flood)
    spoofer.close()


@BOTH_BACKENDS
def test_a_flooding_spoofer_does_not_take_the_lock_when_the_autopilot_falls_silent(
    backend: str,
) -> None:
    autopilot = BoundAutopilot()

    def scenario(port: int, done: threading.Event) -> None:
        # The autopilot speaks, the spoofer floods beside it, then the autopilot is silent
        # for 4 s (longer than the link timeout, as a flood makes it) and speaks again.
        threading.Thread(
            target=autopilot.stream,
            args=(port, done, 40.0, lambda t: 1.0 <= t < 5.0),
            daemon=True,
        ).start()
        time.sleep(0.5)
        spoofer_flood(port, done)

    link, stopped_ns = run_link(6.5, scenario, relock_after_s=30.0, backend=backend)
    autopilot.close()
    health = link.health()
    assert list(health.events) == ["locked onto autopilot 1/1"]  # never re-locked
    assert link.lock.address == ("127.0.0.1", int(autopilot.address.split(":")[1]))
    state = link.telemetry.state_at(stopped_ns - 100 * MS)
    assert state.altitude_relative_m == pytest.approx(40.0, abs=0.5)
    assert dict(health.refused)["another address"] > 100
    assert health.receive_buffer_bytes > 0
    assert health.kernel_drops is not None  # Linux says how many it dropped (0 here)


@BOTH_BACKENDS
def test_a_pinned_address_keeps_a_spoofer_that_speaks_first_out(backend: str) -> None:
    autopilot = BoundAutopilot()

    def scenario(port: int, done: threading.Event) -> None:
        threading.Thread(target=spoofer_flood, args=(port, done), daemon=True).start()
        time.sleep(1.0)  # the spoofer is steady long before the autopilot speaks
        autopilot.stream(port, done, 40.0, lambda t: False)

    link, stopped_ns = run_link(3.0, scenario, autopilot_address=autopilot.address, backend=backend)
    autopilot.close()
    assert list(link.health().events) == ["locked onto autopilot 1/1"]
    assert link.lock.address == ("127.0.0.1", int(autopilot.address.split(":")[1]))
    state = link.telemetry.state_at(stopped_ns - 100 * MS)
    assert state.altitude_relative_m == pytest.approx(40.0, abs=0.5)
