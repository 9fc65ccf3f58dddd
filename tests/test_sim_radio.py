"""`onboard sim --radio ENDPOINT`: the simulated autopilot's second MAVLink port, reached by
MAVProxy (a real router, from the registry) and a ground station behind it, as they would
reach a real vehicle's telemetry radio."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

from tests.adapters.harness import free_udp_port
from tests.helpers import assert_one_line_error, run_onboard
from tests.test_systemd_notify import sim_toml
from tests.test_tracks_out import MavlinkGroundStation, needs_mavproxy, start_mavproxy

#: What a ground station shows of a vehicle, from the radio alone.
SHOWN = ("HEARTBEAT", "GLOBAL_POSITION_INT", "ATTITUDE", "GPS_RAW_INT")


@needs_mavproxy
def test_mavproxy_and_a_ground_station_reach_the_simulated_autopilot_by_its_radio(
    tmp_path: Path,
) -> None:
    radio, gcs_port = free_udp_port(), free_udp_port()
    router = start_mavproxy(radio, gcs_port, tmp_path)
    station = MavlinkGroundStation(gcs_port)
    sim = subprocess.Popen(
        [sys.executable, "-m", "onboard", "sim", "--config", str(sim_toml(tmp_path)),
         "--duration", "120", "--radio", f"udpout:127.0.0.1:{radio}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        # Until the station has heard each (a busy machine warms the models up slowly).
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline and sim.poll() is None:
            if all(station.of(kind, component=1) for kind in SHOWN):
                break
            time.sleep(0.5)
        for kind in SHOWN:
            heard = station.of(kind, component=1)
            assert heard, f"the ground station heard no {kind} by the radio"
            assert {m.get_srcSystem() for m in heard} == {1}
        position = station.of("GLOBAL_POSITION_INT", component=1)[-1]
        assert position.lat != 0
        assert position.relative_alt > 0
    finally:
        sim.terminate()
        output, _ = sim.communicate(timeout=60)
        station.close()
        router.terminate()
        router.wait(10)
    assert f"its radio on udpout:127.0.0.1:{radio}" in output


def test_a_radio_that_is_no_endpoint_is_a_one_line_error() -> None:
    for command in ("sim", "sim-autopilot"):
        for bad in ("udpout:127.0.0.1:99999", "/dev/ttyUSB0,fast"):
            done = run_onboard(command, "--radio", bad, "--duration", "1")
            assert_one_line_error(done, "--radio")
            assert f"onboard {command}: --radio" in done.stderr
