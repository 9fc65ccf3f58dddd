"""Telemetry benchmark: estimates against the simulated autopilot's truth, and parser speed.

    python3 tools/dev.py bench telemetry [--duration S] [--jitter-ms J] [--loss L]

For each backend (pymavlink, MAVSDK) in the same run, the simulated ArduPilot
flies from just before take-off with 0–J ms latency jitter, L packet loss and a
20 ppm clock drift, over real MAVLink on loopback UDP, while the link feeds
the telemetry. Measured, against the truth:

- clock-offset error: our estimate of local − autopilot time, every 0.25 s
  after a 5 s settling time (goal ≤ 1 ms);
- altitude above ground at arbitrary instants 0.1–1 s in the past (where a
  frame's exposure falls) during the 5 m/s take-off climb (goal ≤ 0.2 m);
- attitude and camera off-nadir angle at the same instants;
- parser throughput in messages/s: pymavlink's parser alone with and without
  fastcrc (a subprocess that cannot import it), and parser + table + state.

Prints figures; asserts nothing. Loopback only.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import math
import random
import socket
import statistics
import subprocess
import sys
import time
from typing import Any, Dict, List, Sequence

from onboard.adapters import sockets
from onboard.adapters.pymavlink_import import mavutil
from onboard.adapters.telemetry_source import open_link
from onboard.config import default_config
from onboard.core.geometry import quat_angle_between
from onboard.core.telemetry import Telemetry
from onboard.sim.autopilot import SimAutopilot, SimOptions

MS = 1_000_000


def free_udp_port() -> int:
    return sockets.free_port(socket.SOCK_DGRAM)


def percentiles(values: Sequence[float]) -> Dict[str, float]:
    ordered = sorted(values)
    if not ordered:
        return {"n": 0, "median": math.nan, "p95": math.nan, "max": math.nan}
    return {
        "n": len(ordered),
        "median": statistics.median(ordered),
        "p95": ordered[min(len(ordered) - 1, int(0.95 * len(ordered)))],
        "max": ordered[-1],
    }


async def fly(backend: str, duration_s: float, jitter_ms: float, loss: float) -> Dict[str, Any]:
    defaults = default_config()
    port = free_udp_port()
    config = dataclasses.replace(
        defaults.telemetry, backend=backend, connection=f"udpin:127.0.0.1:{port}"
    )
    telemetry = Telemetry(config, defaults.camera)
    options = SimOptions(
        connection=f"udpout:127.0.0.1:{port}",
        jitter_ms=jitter_ms,
        loss=loss,
        clock_drift_ppm=20.0,
        start_at_s=4.0,
        seed=7,
    )
    # The autopilot is another process, as a real one is another machine: in
    # this process it would share the GIL, and its replies would wait for it.
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "onboard",
            "sim-autopilot",
            "--announce",
            "--mavlink",
            options.connection,
            "--jitter-ms",
            str(jitter_ms),
            "--loss",
            str(loss),
            "--clock-drift-ppm",
            "20",
            "--start-at-s",
            "4",
            "--seed",
            "7",
            "--duration",
            str(duration_s + 3),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    assert process.stdout is not None
    clocks = json.loads(process.stdout.readline())
    # The same options give the same flight: its truth, on its clocks.
    autopilot = SimAutopilot(options)
    autopilot.adopt_clocks(clocks["start_local_ns"], clocks["boot_local_ns"])
    rng = random.Random(11)
    clock_errors_ms: List[float] = []
    agl_errors_m: List[float] = []
    attitude_errors_deg: List[float] = []
    off_nadir_errors_deg: List[float] = []
    agl_by_source: Dict[str, List[float]] = {}
    ticks = 0
    try:
        async with open_link(config, telemetry) as link:
            start = time.monotonic_ns()
            end = start + int(duration_s * 1e9)
            while time.monotonic_ns() < end:
                await asyncio.sleep(0.05)
                now = time.monotonic_ns()
                if now - start < 5_000_000_000:
                    continue  # settling: the first TIMESYNC exchanges
                ticks += 1
                estimate = telemetry.clock_estimate(now)
                if estimate is not None and ticks % 5 == 0:
                    true_offset = now - autopilot.boot_ns(now)
                    clock_errors_ms.append(abs(estimate.offset_at(now) - true_offset) / MS)
                instant = now - rng.randint(100 * MS, 1000 * MS)
                state = telemetry.state_at(instant)
                truth = autopilot.truth(instant)
                climbing = abs(truth.velocity_ned_m_s[2] + 5.0) < 0.01
                if climbing and state.altitude_agl is not None:
                    error = abs(state.altitude_agl.value - truth.altitude_agl_m)
                    agl_errors_m.append(error)
                    agl_by_source.setdefault(state.altitude_agl.source, []).append(error)
                if state.attitude is not None:
                    attitude_errors_deg.append(
                        math.degrees(quat_angle_between(state.attitude, truth.attitude))
                    )
                if state.off_nadir_deg is not None:
                    off_nadir_errors_deg.append(abs(state.off_nadir_deg - truth.off_nadir_deg()))
            health = link.health()
    finally:
        try:
            process.wait(30)
        except subprocess.TimeoutExpired:
            process.terminate()
            process.wait(10)
    summary = process.stdout.read()
    return {
        "backend": backend,
        "clock_error_ms": percentiles(clock_errors_ms),
        "agl_error_m": percentiles(agl_errors_m),
        "agl_error_by_source_m": {k: percentiles(v) for k, v in agl_by_source.items()},
        "attitude_error_deg": percentiles(attitude_errors_deg),
        "off_nadir_error_deg": percentiles(off_nadir_errors_deg),
        "messages": health.messages,
        "loss_fraction": health.loss_fraction,
        "autopilot": summary.strip().splitlines()[-1] if summary.strip() else "",
    }


def sample_frames(count: int) -> bytes:
    """A realistic mix of the autopilot's messages, packed as MAVLink 2."""
    sender = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    makers = [
        lambda i: sender.attitude_encode(i, 0.01, -0.02, 1.0, 0, 0, 0),
        lambda i: sender.attitude_quaternion_encode(i, 1.0, 0.0, 0.0, 0.0, 0, 0, 0),
        lambda i: sender.global_position_int_encode(
            i, 485216000, 90576000, 400000, 30000, 0, 0, 0, 0
        ),
        lambda i: sender.scaled_pressure_encode(i, 970.0, 0.0, 1500),
        lambda i: sender.distance_sensor_encode(i, 20, 5000, 2500, 0, 0, 25, 255),
        lambda i: sender.gimbal_device_attitude_status_encode(
            0, 0, i, 32, [0.7071, 0, -0.7071, 0], 0, 0, 0, 0
        ),
    ]
    out = bytearray()
    for i in range(count):
        message = makers[i % len(makers)](1000 + i)
        out += message.pack(sender)
        sender.seq = (sender.seq + 1) % 256
    return bytes(out)


PARSE_ONLY = """
import os, sys, time
os.environ["MAVLINK20"] = "1"
if sys.argv[1] == "no-fastcrc":
    sys.modules["fastcrc"] = None  # an import of it now fails: pymavlink's own CRC
from pymavlink import mavutil
data = open(sys.argv[2], "rb").read()
parser = mavutil.mavlink.MAVLink(None)
started = time.perf_counter()
count = 0
for i in range(0, len(data), 4096):
    count += len(parser.parse_buffer(data[i:i + 4096]) or [])
print(count / (time.perf_counter() - started))
"""


def parser_rates(count: int) -> Dict[str, float]:
    import os
    import tempfile

    data = sample_frames(count)
    with tempfile.NamedTemporaryFile(suffix=".mavlink", delete=False) as file:
        file.write(data)
        path = file.name
    rates: Dict[str, float] = {}
    try:
        for mode in ("fastcrc", "no-fastcrc"):
            done = subprocess.run(
                [sys.executable, "-c", PARSE_ONLY, mode, path],
                capture_output=True,
                text=True,
                check=True,
            )
            rates[mode] = float(done.stdout.strip())
    finally:
        os.unlink(path)
    # Parser + table + timelines, in this process (fastcrc if installed).
    defaults = default_config()
    telemetry = Telemetry(defaults.telemetry, defaults.camera)
    parser = mavutil.mavlink.MAVLink(None)
    started = time.perf_counter()
    handled = 0
    for i in range(0, len(data), 4096):
        for message in parser.parse_buffer(data[i : i + 4096]) or []:
            handled += 1
            telemetry.handle(message.get_type(), message, handled * MS)
    rates["parse_and_state"] = handled / (time.perf_counter() - started)
    return rates


def fmt(stats: Dict[str, float], digits: int = 2) -> str:
    return (
        f"median {stats['median']:.{digits}f}  p95 {stats['p95']:.{digits}f}  "
        f"max {stats['max']:.{digits}f}  (n={stats['n']:.0f})"
    )


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="bench telemetry", description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=30.0, help="seconds per backend")
    parser.add_argument("--jitter-ms", type=float, default=50.0)
    parser.add_argument("--loss", type=float, default=0.05)
    parser.add_argument("--messages", type=int, default=60_000, help="for the parser rate")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    results = [
        asyncio.run(fly(b, args.duration, args.jitter_ms, args.loss))
        for b in ("pymavlink", "mavsdk")
    ]
    rates = parser_rates(args.messages)
    if args.json:
        print(json.dumps({"flights": results, "parser_msgs_per_s": rates}))
        return 0
    print(
        f"Telemetry against the simulated ArduPilot's truth: jitter 0–{args.jitter_ms:g} ms, "
        f"loss {100 * args.loss:g} %, clock drift 20 ppm, {args.duration:g} s per backend "
        f"(5 s settling), loopback UDP"
    )
    for result in results:
        print(
            f"\n[{result['backend']}]  {result['messages']} messages received, "
            f"link loss {100 * result['loss_fraction']:.1f} %"
        )
        print(f"  clock offset error (ms)          {fmt(result['clock_error_ms'], 3)}  goal <= 1")
        print(f"  AGL error, 5 m/s climb (m)       {fmt(result['agl_error_m'], 3)}  goal <= 0.2")
        for source, stats in sorted(result["agl_error_by_source_m"].items()):
            print(f"    from {source:<27} {fmt(stats, 3)}")
        print(f"  attitude error (deg)             {fmt(result['attitude_error_deg'], 3)}")
        print(f"  off-nadir error (deg)            {fmt(result['off_nadir_error_deg'], 3)}")
    ratio = rates["fastcrc"] / rates["no-fastcrc"]
    print(
        f"\nParser: {rates['fastcrc']:,.0f} msg/s with fastcrc, {rates['no-fastcrc']:,.0f} "
        f"without ({ratio:.2f}x); parser + table + timelines {rates['parse_and_state']:,.0f} "
        f"msg/s ({args.messages:,} MAVLink 2 frames, one core)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
