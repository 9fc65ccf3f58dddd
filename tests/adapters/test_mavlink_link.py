"""The pymavlink link against the simulated autopilot: real MAVLink bytes on loopback UDP."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from dataclasses import replace
from typing import Any, Dict, List, Optional

import pytest

from onboard.adapters.pymavlink_import import mavutil
from onboard.core.camera_protocol import Command
from onboard.core.targets import MavlinkOut
from onboard.core.telemetry import Telemetry
from onboard.sim.autopilot import SimAutopilot
from tests.adapters.harness import DEFAULTS, fly, free_udp_port
from tests.helpers import ROOT

MS = 1_000_000


def agl_error(
    now_ns: int, telemetry: Telemetry, autopilot: SimAutopilot, link: Any
) -> Optional[Dict[str, Any]]:
    probe_ns = now_ns - 50 * MS
    state = telemetry.state_at(probe_ns)
    if state.altitude_agl is None:
        return None
    truth = autopilot.truth(probe_ns)
    return {
        "source": state.altitude_source,
        "error_m": state.altitude_agl.value - truth.altitude_agl_m,
        "off_nadir": state.off_nadir_deg,
        "true_off_nadir": truth.off_nadir_deg(),
    }


def test_climbing_the_state_follows_the_truth() -> None:
    flown = fly(5.0, probe=agl_error, start_at_s=5.2)  # in the 5 m/s take-off climb
    health = flown.health
    assert health.state == "ok"
    assert health.system_id == 1
    assert flown.link.autopilot_type == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    # After the first second, when TIMESYNC has settled the clock.
    errors = [abs(p["error_m"]) for p in flown.probes[10:] if p["source"] == "rangefinder"]
    assert len(errors) > 15
    assert max(errors) < 0.2
    estimate = flown.telemetry.clock_estimate()
    assert estimate is not None
    assert estimate.source == "timesync"


def test_companion_identity_and_stream_requests() -> None:
    heard: Dict[str, Any] = {}

    def listen(autopilot: SimAutopilot) -> None:
        heard["autopilot"] = autopilot

    flown = fly(2.5, before_link=listen)
    autopilot = flown.autopilot
    # It asked for streams; the sim acknowledged what an ArduPilot has.
    requested = {int(p1) for _, p1, _ in autopilot.commands}
    assert {30, 31, 33, 132, 285} <= requested
    assert flown.link.stream_acks.get(0, 0) > 0  # MAV_RESULT_ACCEPTED
    assert flown.link.stream_acks.get(3, 0) > 0  # UNSUPPORTED: ALTITUDE on ArduPilot
    # ATTITUDE_QUATERNION is off after boot and came because we asked.
    assert flown.telemetry.counts.get("ATTITUDE_QUATERNION", 0) > 0
    assert autopilot.timesync_answers > 5


def test_mavlink1_frames_are_read() -> None:
    flown = fly(2.5, mavlink1=True, gimbal="legacy")
    assert flown.health.state == "ok"
    counts = flown.telemetry.counts
    assert counts.get("ATTITUDE", 0) > 20
    assert counts.get("MOUNT_STATUS", 0) > 5  # id 158 fits MAVLink 1
    assert "GIMBAL_DEVICE_ATTITUDE_STATUS" not in counts
    state = flown.telemetry.state_at(time.monotonic_ns() - 100 * MS)
    assert state.off_nadir_deg == pytest.approx(0.0, abs=0.5)


def test_px4_profile_gives_altitude_and_no_terrain_report() -> None:
    flown = fly(2.5, profile="px4", start_at_s=10.0)
    counts = flown.telemetry.counts
    assert counts.get("ALTITUDE", 0) > 10
    assert "TERRAIN_REPORT" not in counts
    assert flown.link.autopilot_type == mavutil.mavlink.MAV_AUTOPILOT_PX4


def test_garbage_and_crc_errors_are_counted_and_survived() -> None:
    flown = fly(
        3.0, probe=agl_error, garbage_every_s=0.2, jitter_ms=20.0, loss=0.05, start_at_s=6.0
    )
    health = flown.health
    assert health.state == "ok"
    assert health.bad_frames > 5
    assert 0.0 < health.loss_fraction < 0.15
    assert max(abs(p["error_m"]) for p in flown.probes[-10:]) < 0.3


def test_a_second_autopilot_is_ignored() -> None:
    def intruder(autopilot: SimAutopilot) -> None:
        # Another flight controller (system 2) on the same link, claiming 999 m.
        port = int(autopilot.options.connection.rsplit(":", 1)[1])
        other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=2)

        def chatter() -> None:
            time.sleep(1.5)  # system 1 has been heard and locked onto by now
            for i in range(60):
                other.mav.heartbeat_send(2, 3, 0, 0, 4)
                other.mav.global_position_int_send(i * 50, 0, 0, 999_000, 999_000, 0, 0, 0, 0)
                time.sleep(0.04)
            other.close()

        threading.Thread(target=chatter, daemon=True).start()

    flown = fly(4.5, before_link=intruder, start_at_s=8.0)
    assert flown.health.system_id == 1
    assert flown.health.other_systems > 20
    state = flown.telemetry.state_at(time.monotonic_ns() - 100 * MS)
    assert state.altitude_relative_m is not None
    assert state.altitude_relative_m < 100.0


@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_commands_to_our_camera_are_served_only_through_the_locked_autopilot(backend: str) -> None:
    """A ground station's command to the camera component, routed by the autopilot from its
    radio, is answered back the same way, from the camera's own component; the same
    command sent straight to the link from another address is refused, never answered."""
    radio = free_udp_port()
    station = mavutil.mavlink_connection(
        f"udpin:127.0.0.1:{radio}", source_system=255, source_component=190
    )
    served: List[Command] = []
    acks: List[Any] = []

    def answer(command: Command) -> List[MavlinkOut]:
        served.append(command)
        return [MavlinkOut("command_ack", (("command", command.command), ("result", 0)))]

    def probe(t_ns: int, telemetry: Telemetry, autopilot: SimAutopilot, link: Any) -> None:
        if not served and link.lock.locked is not None and not link._components:
            link.serve_component(100, MavlinkOut("heartbeat", (
                ("type", 30), ("autopilot", 8), ("base_mode", 0), ("custom_mode", 0),
                ("system_status", 4)
            )), answer)  # fmt: skip
        return None

    def intruder(autopilot: SimAutopilot) -> None:
        port = int(autopilot.options.connection.rsplit(":", 1)[1])
        other = mavutil.mavlink_connection(
            f"udpout:127.0.0.1:{port}", source_system=255, source_component=190
        )

        def chatter() -> None:
            time.sleep(2.0)  # locked by now
            for _ in range(20):
                other.mav.command_long_send(1, 100, 512, 0, 259, 0, 0, 0, 0, 0, 0)
                # The ground station by the radio: the autopilot has to be heard first.
                station.mav.command_long_send(1, 100, 512, 0, 260, 0, 0, 0, 0, 0, 0)
                message = station.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
                if message is not None:
                    acks.append(message)
            other.close()

        threading.Thread(target=chatter, daemon=True).start()

    try:
        flown = fly(
            5.0,
            backend,
            before_link=intruder,
            probe=probe,
            radio_connection=f"udpout:127.0.0.1:{radio}",
        )
    finally:
        station.close()
    assert served, "no command reached the camera"
    assert {c.params[0] for c in served} == {260.0}, "a command from another address was served"
    assert {(c.source_system, c.source_component) for c in served} == {(255, 190)}
    assert acks
    assert {a.get_srcComponent() for a in acks} == {100}
    assert flown.link.commands_served == len(served)
    assert dict(flown.health.refused)["other system"] >= 10  # the intruder's, counted
    assert flown.autopilot.routed["COMMAND_LONG"] >= len(served)


def test_the_configured_system_id_is_the_one_locked() -> None:
    flown = fly(2.0, system_id=7, telemetry_changes={"system_id": 7})
    assert flown.health.system_id == 7
    flown = fly(2.0, system_id=7, telemetry_changes={"system_id": 3})
    assert flown.health.state == "waiting"
    assert dict(flown.health.refused)["before the lock"] > 0  # system 7's, never locked


def test_a_reboot_is_detected_and_streams_are_asked_for_again() -> None:
    flown = fly(6.0, reboot_at_s=2.0, start_at_s=0.0)
    assert flown.autopilot.reboots == 1
    assert flown.health.reboots == 1
    assert flown.health.time_travel == 2  # the two times before the third confirmed it
    # Streams were requested at lock and again after the reboot.
    requests = [c for c in flown.autopilot.commands if int(c[1]) == 31]
    assert len(requests) >= 2
    assert flown.health.state == "ok"
    estimate = flown.telemetry.clock_estimate()
    assert estimate is not None
    assert estimate.reboots == 1


def test_a_silent_link_is_lost_and_comes_back() -> None:
    # Locked by 2 s (heartbeats come at 1 Hz), silent from 2.5 to 5 s.
    flown = fly(7.0, silence_at_s=2.5, silence_s=2.5, telemetry_changes={"link_timeout_ms": 1000.0})
    assert flown.health.link_losses == 1
    assert flown.health.state == "ok"
    requests = [c for c in flown.autopilot.commands if int(c[1]) == 31]
    assert len(requests) >= 2  # asked again when the link came back


def test_without_timesync_message_times_keep_the_clock() -> None:
    flown = fly(2.5, answer_timesync=False)
    estimate = flown.telemetry.clock_estimate()
    assert estimate is not None
    assert estimate.source == "message_times"
    true_offset = time.monotonic_ns() - flown.autopilot.boot_ns(time.monotonic_ns())
    assert abs(estimate.offset_at(time.monotonic_ns()) - true_offset) < 20 * MS


def test_fixed_camera_off_nadir_follows_the_airframe() -> None:
    camera = replace(DEFAULTS.camera, mount="fixed")

    def compare(
        now_ns: int, telemetry: Telemetry, autopilot: SimAutopilot, link: Any
    ) -> Optional[Dict[str, Any]]:
        state = telemetry.state_at(now_ns - 50 * MS)
        if state.off_nadir_deg is None:
            return None
        return {
            "error": state.off_nadir_deg - autopilot.truth(now_ns - 50 * MS).off_nadir_deg(True)
        }

    flown = fly(2.5, gimbal="fixed", camera=camera, probe=compare, start_at_s=40.0)
    assert "GIMBAL_DEVICE_ATTITUDE_STATUS" not in flown.telemetry.counts
    assert len(flown.probes) > 10
    assert max(abs(p["error"]) for p in flown.probes) < 0.5


def unknown_id_frame(message_id: int) -> bytes:
    """A well-formed MAVLink 2 frame of a message id no dialect knows."""
    import struct

    from pymavlink.generator import mavcrc

    payload = bytes(range(10))
    header = struct.pack(
        "<BBBBBBBHB", 0xFD, len(payload), 0, 0, 7, 1, 1, message_id & 0xFFFF, message_id >> 16
    )
    crc = mavcrc.x25crc(header[1:] + payload)
    return header + payload + struct.pack("<H", crc.crc)


def test_random_bytes_and_unknown_ids_do_not_break_the_link() -> None:
    def noise(autopilot: SimAutopilot) -> None:
        port = int(autopilot.options.connection.rsplit(":", 1)[1])

        def send() -> None:
            import random

            time.sleep(1.5)  # after the lock: the link is listening and counting
            rng = random.Random(9)
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
                for i in range(50):
                    sender.sendto(bytes(rng.getrandbits(8) for _ in range(64)), ("127.0.0.1", port))
                    sender.sendto(unknown_id_frame(42000 + i), ("127.0.0.1", port))
                    time.sleep(0.01)

        import threading

        threading.Thread(target=send, daemon=True).start()

    flown = fly(3.0, before_link=noise)
    assert flown.health.state == "ok"
    # A random start byte can swallow the frame after it (then a bad frame):
    # some unknown ids are counted as such, the rest inside bad frames.
    assert flown.health.unknown_ids >= 10
    assert flown.health.bad_frames > 0
    assert flown.telemetry.counts.get("ATTITUDE", 0) > 20


def test_a_serial_port_is_read(tmp_path: Any) -> None:
    # A pseudo-terminal stands in for the Jetson's UART (/dev/ttyTHS0,921600):
    # the link opens the slave side as a serial port through pyserial, an
    # "autopilot" writes MAVLink into the master side.
    import asyncio
    import os
    import pty
    import threading

    from onboard.adapters.mavlink_link import MavlinkLink

    master, slave = pty.openpty()
    device = os.ttyname(slave)
    stop = threading.Event()

    def autopilot() -> None:
        sender = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        i = 0
        while not stop.is_set():
            for message in (
                sender.heartbeat_encode(2, 3, 0, 0, 4),
                sender.attitude_encode(1000 + 50 * i, 0.0, -0.1, 0.5, 0, 0, 0),
            ):
                os.write(master, message.pack(sender))
                sender.seq = (sender.seq + 1) % 256
            i += 1
            time.sleep(0.05)

    writer = threading.Thread(target=autopilot, daemon=True)
    writer.start()
    config = replace(DEFAULTS.telemetry, connection=f"{device},921600")
    telemetry = Telemetry(config, DEFAULTS.camera)

    async def run() -> Any:
        async with MavlinkLink(config, telemetry) as link:
            assert await link.wait_locked(5.0)
            await asyncio.sleep(1.0)
            return link.health()

    try:
        health = asyncio.run(run())
    finally:
        stop.set()
        writer.join(2)
        os.close(master)
        os.close(slave)
    assert health.system_id == 1
    assert telemetry.counts.get("ATTITUDE", 0) > 10
    state = telemetry.state_at(time.monotonic_ns() - 100 * MS)
    assert state.attitude is not None


def test_a_connection_that_cannot_open_is_one_line() -> None:
    import asyncio

    from onboard.adapters.mavlink_link import MavlinkLink, MavlinkLinkError

    config = replace(DEFAULTS.telemetry, connection="/dev/does-not-exist,921600")

    async def run() -> None:
        async with MavlinkLink(config, Telemetry(config, DEFAULTS.camera)):
            pass

    with pytest.raises(MavlinkLinkError, match="'/dev/does-not-exist,921600' cannot be opened"):
        asyncio.run(run())


DIALECTS = r"""
import json, sys
import onboard
from onboard.adapters.pymavlink_import import mavutil

def dialects():
    return sorted(m for m in sys.modules if m.startswith("pymavlink.dialects.v20."))

at_import = dialects()
link = mavutil.mavlink_connection("udpout:127.0.0.1:9", dialect="ardupilotmega")
link.close()
print(json.dumps({"at_import": at_import, "after_connection": dialects(),
                  "version": mavutil.mavlink.WIRE_PROTOCOL_VERSION}))
"""


def test_the_one_dialect_is_loaded_at_import_and_connections_load_no_other() -> None:
    """pymavlink's default dialect is ``all``; every connection here names
    ``ardupilotmega``, a second 2 MB module loaded (and, without a .pyc, compiled: 65 MB
    of heap) when the first connection opened, after the models had loaded."""
    env = {k: v for k, v in os.environ.items() if k not in ("MAVLINK_DIALECT", "MAVLINK20")}
    done = subprocess.run(
        [sys.executable, "-c", DIALECTS], cwd=str(ROOT), env=env,
        capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    loaded = json.loads(done.stdout)
    assert loaded["at_import"] == ["pymavlink.dialects.v20.ardupilotmega"]
    assert loaded["after_connection"] == loaded["at_import"]
    assert loaded["version"] == "2.0"
