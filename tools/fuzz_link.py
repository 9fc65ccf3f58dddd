"""Hostile MAVLink through the real link: what reaches the vehicle state, and what does not.

    python3 tools/dev.py tool fuzz_link [--frames 20000] [--seed 1] [--json]
        [--scenario-s 10] [--only flood|poison|teleport ...]

An "autopilot" on loopback UDP (its own port; heartbeats at 5 Hz, so the link locks onto
it) sends, among its ordinary position and attitude stream, frames of every message the
telemetry reads with well-formed CRCs but hostile fields — NaN, infinities, 1e30, the
integer limits, random values — plus frames with flipped bytes and random datagrams.
A spoofer on another port sends the same ids. Throughout, the state is sampled at 20 Hz;
printed at the end: the frames sent by kind, the link's refusals and the gates' rejections
by reason, the state's worst values (each within the envelope, or none), and the peak RSS.
Then three scenarios of their own (:func:`scenarios`): a spoofer's flood while the
autopilot falls silent, signing poisoned by forged timestamps, and teleports from the
locked autopilot — each must leave the lock, the signed link and the position true.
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
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

from onboard.adapters.pymavlink_import import mavutil
from onboard.adapters.sockets import free_port
from onboard.adapters.telemetry_source import open_link
from onboard.config import default_config
from onboard.core.telemetry import Telemetry
from onboard.sections import BACKENDS
from onboard.types import VehicleState

HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 1e30, -1e30, 3.4e38, 0.0, -5.0, 1e9)


def _free_udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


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


def campaign(frames: int, seed: int, backend: str = "pymavlink") -> Dict[str, Any]:
    """Run the campaign; every figure of it."""
    rng = random.Random(seed)
    port = _free_udp_port()
    config = replace(
        default_config().telemetry, backend=backend, connection=f"udpin:127.0.0.1:{port}"
    )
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
        async with open_link(config, telemetry) as link:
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
                "backend": backend,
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


#: The key both ends of the poisoning scenario sign with, and one the forger does not have.
SCENARIO_KEY = bytes(range(32))
FORGER_KEY = bytes(32)
#: The autopilot's relative altitude in the scenarios, and the spoofer's.
TRUE_RELATIVE_M = 40.0
SPOOFED_RELATIVE_M = 300.0


def _run_scenario(
    seconds: float,
    send: Callable[[int, threading.Event, Dict[str, int]], None],
    watch: Callable[[VehicleState], None],
    **changes: Any,
) -> Dict[str, Any]:
    """One scenario through a real link on a free port: ``send`` in a thread for
    ``seconds``, the state sampled at 20 Hz by ``watch``; the link's figures at the end."""
    port = _free_udp_port()
    config = replace(default_config().telemetry, connection=f"udpin:127.0.0.1:{port}", **changes)
    telemetry = Telemetry(config, default_config().camera)
    sent: Dict[str, int] = {}
    done = threading.Event()

    async def main() -> Dict[str, Any]:
        async with open_link(config, telemetry) as link:
            thread = threading.Thread(target=send, args=(port, done, sent), daemon=True)
            thread.start()
            stop = time.monotonic() + seconds
            while time.monotonic() < stop:
                await asyncio.sleep(0.05)
                watch(telemetry.state_at(time.monotonic_ns()))
            done.set()
            thread.join(5)
            health = link.health()
        return {
            "sent": dict(sorted(sent.items())),
            "events": list(health.events),
            "link_state": health.state,
            "refused": dict(health.refused),
            "kernel_drops": health.kernel_drops,
            "rejected": dict(sorted(telemetry.gates.rejected.items())),
        }

    return asyncio.run(main())


#: Where the scenarios' autopilot is (1e-7 degrees, as GLOBAL_POSITION_INT says it).
LAT_E7, LON_E7 = 485216000, 90576000
#: One position a scenario sends: (its kind for the counts, lat e7, lon e7, relative m).
Position = Tuple[str, int, int, float]


def stream(
    out: socket.socket,
    mav: Any,
    port: int,
    done: threading.Event,
    sent: Dict[str, int],
    positions: Callable[[float], Optional[Sequence[Position]]],
) -> None:
    """Every 50 ms until ``done``: the positions ``positions(seconds since the start)``
    gives, from ``out``, with a heartbeat at 5 Hz; None: silence (no heartbeat either)."""
    start = time.monotonic()
    beat = 0.0
    target = ("127.0.0.1", port)
    while not done.is_set():
        now = time.monotonic() - start
        these = positions(now)
        if these is not None:
            if now >= beat:
                out.sendto(bytes(mav.heartbeat_encode(2, 3, 0, 0, 4).pack(mav)), target)
                beat = now + 0.2
            t_ms = 10_000 + int(now * 1000)
            for kind, lat_e7, lon_e7, relative_m in these:
                amsl_mm, relative_mm = int((400 + relative_m) * 1000), int(relative_m * 1000)
                msg = mav.global_position_int_encode(
                    t_ms, lat_e7, lon_e7, amsl_mm, relative_mm, 0, 0, 0, 0
                )
                out.sendto(bytes(msg.pack(mav)), target)
                sent[kind] = sent.get(kind, 0) + 1
        time.sleep(0.05)


def _sockets(count: int) -> List[socket.socket]:
    return [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(count)]


SCENARIOS = ("flood", "poison", "teleport")


def scenarios(
    seconds: float, only: Sequence[str] = SCENARIOS, backend: str = "pymavlink"
) -> Dict[str, Dict[str, Any]]:
    """The attacks of issue 34, each through its own real link for ``seconds``:

    - **flood**: a spoofer with the autopilot's ids on another port floods ten times the
      autopilot's rate, and the autopilot falls silent for a third of the run (a flood
      drowns it): the lock must stay, and no spoofed value reach the state;
    - **poison**: with a signing key, 256 HEARTBEATs as the autopilot with a signature
      made without the key and a timestamp near 2⁴⁸, then the autopilot's signed stream:
      its values must reach the state;
    - **teleport**: the locked autopilot itself sends bursts of positions at (0, 0)
      between its true ones: no state position may be away from the truth.
    """
    found: Dict[str, Dict[str, Any]] = {}
    spoofed: List[float] = []

    def flood(port: int, done: threading.Event, sent: Dict[str, int]) -> None:
        autopilot, spoofer = _sockets(2)
        real = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        fake = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        flood_of = [("spoofer", LAT_E7, LON_E7, SPOOFED_RELATIVE_M)] * 10

        def spoof() -> None:  # once the autopilot is locked (a first speaker needs a pin)
            if not done.wait(min(1.0, seconds / 6)):
                stream(spoofer, fake, port, done, sent, lambda now: flood_of)

        def true(now: float) -> Optional[List[Position]]:  # the middle third: drowned
            drowned = seconds / 3 <= now < 2 * seconds / 3
            return None if drowned else [("autopilot", LAT_E7, LON_E7, TRUE_RELATIVE_M)]

        threading.Thread(target=spoof, daemon=True).start()
        stream(autopilot, real, port, done, sent, true)
        autopilot.close()
        spoofer.close()

    def watch_spoofed(state: VehicleState) -> None:
        if state.altitude_relative_m is not None:
            spoofed.append(state.altitude_relative_m)

    if "flood" in only:
        found["flood"] = _run_scenario(
            seconds, flood, watch_spoofed, relock_after_s=30.0, backend=backend
        )
        found["flood"]["spoofed_values_in_state"] = sum(
            1 for v in spoofed if abs(v - SPOOFED_RELATIVE_M) < 1.0
        )
        found["flood"]["samples"] = len(spoofed)

    believed: List[float] = []

    def poison(port: int, done: threading.Event, sent: Dict[str, int]) -> None:
        (out,) = _sockets(1)
        autopilot = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        forger = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        for mav, key, timestamp in (
            (autopilot, SCENARIO_KEY, None),
            (forger, FORGER_KEY, 2**48 - 300),
        ):
            mav.signing.secret_key, mav.signing.sign_outgoing = key, True
            mav.signing.link_id = 0
            mav.signing.timestamp = timestamp or int((time.time() - 1420070400) * 100_000)
        for _ in range(256):
            frame = forger.heartbeat_encode(2, 3, 0, 0, 4).pack(forger)
            out.sendto(bytes(frame), ("127.0.0.1", port))
            sent["poisoned heartbeats"] = sent.get("poisoned heartbeats", 0) + 1
        signed = [("signed autopilot", LAT_E7, LON_E7, TRUE_RELATIVE_M)]
        stream(out, autopilot, port, done, sent, lambda now: signed)
        out.close()

    def watch_believed(state: VehicleState) -> None:
        if state.altitude_relative_m is not None:
            believed.append(state.altitude_relative_m)

    if "poison" in only:
        key = SCENARIO_KEY.hex()
        found["poison"] = _run_scenario(
            seconds, poison, watch_believed, signing_key=key, backend=backend
        )
        found["poison"]["autopilot_values_in_state"] = len(believed)

    strays: List[float] = []

    def teleport(port: int, done: threading.Event, sent: Dict[str, int]) -> None:
        (out,) = _sockets(1)
        mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        rng = random.Random(5)

        def positions(now: float) -> List[Position]:
            if rng.random() < 0.3:  # a burst of 5-50 positions at (0, 0)
                return [("teleported positions", 0, 0, TRUE_RELATIVE_M)] * rng.randint(5, 50)
            return [("true positions", LAT_E7, LON_E7, TRUE_RELATIVE_M)]

        stream(out, mav, port, done, sent, positions)
        out.close()

    def watch_position(state: VehicleState) -> None:
        if state.lat_deg is not None and state.lon_deg is not None:
            north = (state.lat_deg - LAT_E7 / 1e7) * 111_320.0
            east = (state.lon_deg - LON_E7 / 1e7) * 111_320.0 * math.cos(math.radians(48.5))
            strays.append(math.hypot(north, east))

    if "teleport" in only:
        found["teleport"] = _run_scenario(seconds, teleport, watch_position, backend=backend)
        found["teleport"]["positions_sampled"] = len(strays)
        found["teleport"]["positions_off_by_100_m"] = sum(1 for d in strays if d > 100.0)
    return found


def report(figures: Dict[str, Any]) -> str:
    lines = [
        f"fuzz_link: {figures['frames']} attack frames in {figures['seconds']:.1f} s; "
        f"link {figures['link']['state']}, locked onto system {figures['link']['system_id']} "
        f"(backend {figures['backend']})",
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
    for name, found in figures.get("scenarios", {}).items():
        sent = ", ".join(f"{k} {v}" for k, v in found["sent"].items())
        kept = {
            "flood": f"spoofed values in the state {found.get('spoofed_values_in_state')} of "
            f"{found.get('samples')} samples; kernel drops {found.get('kernel_drops')}",
            "poison": f"the signed autopilot's values in the state: "
            f"{found.get('autopilot_values_in_state')} samples",
            "teleport": f"positions off the truth by 100 m: "
            f"{found.get('positions_off_by_100_m')} of {found.get('positions_sampled')}",
        }[name]
        lines.append(
            f"  {name}: sent {sent}; locks {found['events']}; link {found['link_state']}; "
            f"{kept}; refused {json.dumps(found['refused'])}"
        )
    return "\n".join(lines)


def scenario_failures(found: Dict[str, Dict[str, Any]]) -> List[str]:
    """What a scenario let through: each a line (empty: all held)."""
    failures = []
    flood = found.get("flood")
    if flood is not None:
        if flood["events"] != ["locked onto autopilot 1/1"]:
            failures.append(f"flood: the lock changed: {flood['events']}")
        if flood["spoofed_values_in_state"]:
            failures.append(
                f"flood: {flood['spoofed_values_in_state']} spoofed values reached the state"
            )
    poison = found.get("poison")
    if poison is not None and not poison["autopilot_values_in_state"]:
        failures.append("poison: the signed autopilot was shut out")
    teleport = found.get("teleport")
    if teleport is not None and teleport["positions_off_by_100_m"]:
        failures.append(f"teleport: {teleport['positions_off_by_100_m']} positions off the truth")
    return failures


def main(argv: Sequence[str], out: Callable[[str], None] = print) -> int:
    parser = argparse.ArgumentParser(prog="fuzz_link", description=__doc__.split("\n")[0])
    parser.add_argument("--frames", type=int, default=20000)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    parser.add_argument(
        "--scenario-s",
        type=float,
        default=10.0,
        help="seconds of each scenario (flood, poison, teleport); 0: none",
    )
    parser.add_argument("--only", nargs="+", choices=SCENARIOS, help="these scenarios only")
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="pymavlink",
        help="the telemetry backend attacked (MAVSDK decodes what the same checks let in)",
    )
    args = parser.parse_args(argv)
    if args.frames < 1:
        raise SystemExit(f"fuzz_link: --frames must be >= 1, got {args.frames}")
    if not (math.isfinite(args.scenario_s) and 0 <= args.scenario_s <= 3600):
        raise SystemExit(f"fuzz_link: --scenario-s must be within [0, 3600], got {args.scenario_s}")
    figures = campaign(args.frames, args.seed, args.backend)
    if args.scenario_s:
        figures["scenarios"] = scenarios(args.scenario_s, args.only or SCENARIOS, args.backend)
    failures = scenario_failures(figures.get("scenarios", {}))
    figures["failures"] = failures
    out(json.dumps(figures, indent=1) if args.json else report(figures))
    for failure in failures:
        out(f"fuzz_link: FAILED {failure}")
    return 1 if figures["escaped"] or failures else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
