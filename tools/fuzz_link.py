"""Hostile MAVLink through the real link: what reaches the vehicle state, and what does not.

    python3 tools/dev.py tool fuzz_link [--frames 20000] [--seed 1] [--json]

An "autopilot" on loopback UDP (its own port; heartbeats at 5 Hz, so the link locks onto
it) sends, among its ordinary position and attitude stream, frames of every message the
telemetry reads with well-formed CRCs but hostile fields — NaN, infinities, 1e30, the
integer limits, random values — plus frames with flipped bytes and random datagrams.
A spoofer on another port sends the same ids. Throughout, the state is sampled at 20 Hz;
printed at the end: the frames sent by kind, the link's refusals and the gates' rejections
by reason, the state's worst values (each within the envelope, or none), and the peak RSS.
Exits 1 when a sampled value left the envelope (a height beyond [telemetry] max_agl_m, a
latitude or longitude outside WGS-84, a quaternion that is not one).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import random
import resource
import socket
import sys
import threading
import time
from dataclasses import replace
from typing import Any, Callable, Dict, List, Sequence

from onboard.adapters.mavlink_link import MavlinkLink
from onboard.adapters.pymavlink_import import mavutil
from onboard.config import default_config
from onboard.core.telemetry import Telemetry
from onboard.types import VehicleState

HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 1e30, -1e30, 3.4e38, 0.0, -5.0, 1e9)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def _value(rng: random.Random, kind: str) -> Any:
    """A hostile value for a field of ``kind`` ("f": float, "i32", "u16", ...)."""
    if kind == "f":
        return rng.choice(HOSTILE_FLOATS) if rng.random() < 0.7 else rng.uniform(-1e6, 1e6)
    bits = int(kind[1:])
    low, high = (
        (-(1 << (bits - 1)), (1 << (bits - 1)) - 1) if kind[0] == "i" else (0, (1 << bits) - 1)
    )
    return rng.choice((low, high, 0, rng.randint(low, high)))


#: The messages the telemetry reads, each with its encoder's field kinds.
MESSAGES: Dict[str, Sequence[str]] = {
    "global_position_int": ("u32", "i32", "i32", "i32", "i32", "i16", "i16", "i16", "u16"),
    "attitude": ("u32", "f", "f", "f", "f", "f", "f"),
    "altitude": ("u64", "f", "f", "f", "f", "f", "f"),
    "distance_sensor": ("u32", "u16", "u16", "u16", "u8", "u8", "u8", "u8"),
    "terrain_report": ("i32", "i32", "u16", "f", "f", "u16", "u16"),
    "scaled_pressure": ("u32", "f", "f", "i16"),
    "gps_raw_int": ("u64", "u8", "i32", "i32", "i32", "u16", "u16", "u16", "u16", "u8"),
    "home_position": ("i32", "i32", "i32", "f", "f", "f", "q", "f", "f", "f"),
}


def _hostile(mav: Any, rng: random.Random, name: str) -> bytes:
    args: List[Any] = []
    for kind in MESSAGES[name]:
        if kind == "q":
            args.append([_value(rng, "f") for _ in range(4)])
        else:
            args.append(_value(rng, kind))
    return bytes(getattr(mav, f"{name}_encode")(*args).pack(mav))


def campaign(frames: int, seed: int) -> Dict[str, Any]:
    """Run the campaign; every figure of it."""
    rng = random.Random(seed)
    port = _free_udp_port()
    config = replace(default_config().telemetry, connection=f"udpin:127.0.0.1:{port}")
    telemetry = Telemetry(config, default_config().camera)
    sent: Dict[str, int] = {}
    worst: Dict[str, float] = {"altitude_agl_m": 0.0, "altitude_relative_m": 0.0}
    escaped: List[str] = []
    done = threading.Event()

    def count(kind: str) -> None:
        sent[kind] = sent.get(kind, 0) + 1

    def attack() -> None:
        autopilot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        target = ("127.0.0.1", port)
        start = time.monotonic()
        beat = 0.0
        for index in range(frames):
            now = time.monotonic() - start
            t_ms = 10_000 + int(now * 1000)
            if now >= beat:
                autopilot.sendto(bytes(mav.heartbeat_encode(2, 3, 0, 0, 4).pack(mav)), target)
                beat += 0.2
            if index % 4 == 0:  # the ordinary stream between the attacks
                ordinary = mav.global_position_int_encode(
                    t_ms, 485216000, 90576000, 440000, 40000, 0, 0, 0, 0
                )
                autopilot.sendto(bytes(ordinary.pack(mav)), target)
                count("ordinary")
            roll = rng.random()
            name = rng.choice(sorted(MESSAGES))
            frame = _hostile(mav, rng, name)
            if roll < 0.6:
                autopilot.sendto(frame, target)
                count(f"hostile {name}")
            elif roll < 0.8:
                damaged = bytearray(frame)
                for _ in range(rng.randint(1, 4)):
                    damaged[rng.randrange(len(damaged))] = rng.getrandbits(8)
                autopilot.sendto(bytes(damaged), target)
                count("flipped bytes")
            elif roll < 0.9:
                autopilot.sendto(
                    bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 280))), target
                )
                count("random datagram")
            else:
                spoofer.sendto(frame, target)
                count("spoofed address")
            if index % 50 == 0:
                time.sleep(0.005)
        done.set()
        autopilot.close()
        spoofer.close()

    def check(state: VehicleState) -> None:
        agl, relative = state.altitude_agl_m, state.altitude_relative_m
        for key, value in (("altitude_agl_m", agl), ("altitude_relative_m", relative)):
            if value is not None:
                if not (math.isfinite(value) and abs(value) <= config.max_agl_m):
                    escaped.append(f"{key} {value!r}")
                worst[key] = max(worst[key], abs(value))
        if state.lat_deg is not None and not (
            abs(state.lat_deg) <= 90 and abs(state.lon_deg or 0.0) <= 180
        ):
            escaped.append(f"position {state.lat_deg!r}, {state.lon_deg!r}")
        if state.attitude is not None:
            norm = math.sqrt(sum(c * c for c in state.attitude))
            if not abs(norm - 1.0) < 1e-6:
                escaped.append(f"attitude {state.attitude!r}")

    async def main() -> Dict[str, Any]:
        async with MavlinkLink(config, telemetry) as link:
            thread = threading.Thread(target=attack, daemon=True)
            started = time.monotonic()
            thread.start()
            while not done.is_set():
                await asyncio.sleep(0.05)
                check(telemetry.state_at(time.monotonic_ns()))
            await asyncio.sleep(0.5)
            check(telemetry.state_at(time.monotonic_ns()))
            thread.join(5)
            health = link.health()
            return {
                "frames": frames,
                "seconds": time.monotonic() - started,
                "sent": dict(sorted(sent.items())),
                "link": {
                    "state": health.state,
                    "system_id": health.system_id,
                    "messages_accepted": health.messages,
                    "bad_frames": health.bad_frames,
                    "unknown_ids": health.unknown_ids,
                    "refused": dict(health.refused),
                },
                "rejected": dict(sorted(telemetry.gates.rejected.items())),
                "worst": worst,
                "escaped": escaped,
                "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
            }

    return asyncio.run(main())


def report(figures: Dict[str, Any]) -> str:
    lines = [
        f"fuzz_link: {figures['frames']} attack frames in {figures['seconds']:.1f} s; "
        f"link {figures['link']['state']}, locked onto system {figures['link']['system_id']}",
        "  sent: " + ", ".join(f"{k} {v}" for k, v in figures["sent"].items()),
        f"  link: {figures['link']['messages_accepted']} accepted, "
        f"{figures['link']['bad_frames']} bad frames, {figures['link']['unknown_ids']} unknown "
        "ids, refused " + json.dumps(figures["link"]["refused"]),
        "  rejected by the gates: " + ", ".join(f"{k} {v}" for k, v in figures["rejected"].items()),
        f"  worst state: |AGL| {figures['worst']['altitude_agl_m']:.1f} m, |relative| "
        f"{figures['worst']['altitude_relative_m']:.1f} m; values out of the envelope: "
        f"{len(figures['escaped'])}",
        f"  peak RSS {figures['peak_rss_mb']:.0f} MB",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str], out: Callable[[str], None] = print) -> int:
    parser = argparse.ArgumentParser(prog="fuzz_link", description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.frames < 1:
        raise SystemExit(f"fuzz_link: --frames must be >= 1, got {args.frames}")
    figures = campaign(args.frames, args.seed)
    out(json.dumps(figures, indent=1) if args.json else report(figures))
    return 1 if figures["escaped"] else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
