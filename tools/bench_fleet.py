"""A fleet on loopback: three vehicles, two ground stations, peer-to-peer and then through
`onboard router`, in the same run.

    python3 tools/dev.py bench fleet [--seconds 60] [--direct-seconds 20] [--rate-hz 10] [--json]

Each vehicle is a process of its own with the service's Zenoh sink
(:class:`onboard.adapters.zenoh_bus.ZenohBus`, its ``[zenoh]`` mapping, its
liveliness token) publishing a detections message of the service's size
(``--boxes`` detections, ~2.5 kB) at ``--rate-hz`` and a status message at
1 Hz; each payload carries its sequence number and its CLOCK_MONOTONIC send
time (one clock for every process of the machine). The two ground stations are
two Zenoh sessions of this process, subscribed to ``onboard/**``; the latency is
the receive time in the subscriber's callback less the send time.

1. Peer-to-peer: each vehicle a peer listening on a port of its own, each
   station a peer connected to all three (how ground stations talk to vehicles
   today), ``--direct-seconds``.
2. Through the router: `onboard router` (a process, access control on, one
   user:password each), vehicles and stations its clients, ``--seconds``.
   Meanwhile a rogue vehicle (uav-9's credentials) publishes under uav-1's key
   and a station publishes a status: both refused by the router, counted here by
   what arrived (nothing should).
3. The router killed (SIGKILL) and a new `onboard router` started at once
   while the vehicles publish: the time from the kill to each station's first
   message from each vehicle (the new router's own start, a Python process,
   included).

Loss is counted over the messages sent in phases 1 and 2 (every sequence
number sent, at every station). Prints figures; asserts nothing. Goals: lost 0,
the router adds at most 2 ms at p99, back within 2 s of a restart.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence, Tuple

ROOT = Path(__file__).resolve().parent.parent
VEHICLES = ("uav-1", "uav-2", "uav-3")
STATIONS = ("gcs-a", "gcs-b")
ROGUE = "uav-9"


def free_endpoint() -> str:
    import socket

    from tools.bench_recorder import free_port

    return f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"


def zenoh_config_for(**fields: Any) -> Any:
    """The service's ``[zenoh]`` with these fields (loopback, no scouting)."""
    from onboard.config import default_config

    return dataclasses.replace(default_config().zenoh, multicast_scouting=False, **fields)


def open_session(**fields: Any) -> Any:
    import zenoh

    from onboard.adapters.zenoh_bus import session_entries, zenoh_config

    return zenoh.open(zenoh_config(session_entries(zenoh_config_for(**fields))))


def detections_payload(vehicle: str, seq: int, boxes: int) -> Dict[str, Any]:
    """A detections message of the service's size (its keys, ``boxes`` detections)."""
    return {
        "schema": "onboard.detections/1",
        "vehicle_id": vehicle,
        "seq": seq,
        "sent_ns": time.monotonic_ns(),
        "frame": {"index": seq, "t_boot_ns": seq * 100_000_000, "size": [1920, 1080]},
        "detections": [
            {
                "class": "car",
                "score": 0.8731,
                "box_px": [812.4 + i, 433.1, 861.9 + i, 470.6],
                "lat": 48.5341234 + i * 1e-5,
                "lon": 9.0587123,
                "track_id": i + 1,
                "sigma_m": 1.37,
            }
            for i in range(boxes)
        ],
    }


# ---------------------------------------------------------------------------
# A vehicle (a process of its own)
# ---------------------------------------------------------------------------


def vehicle_main(args: argparse.Namespace) -> int:
    from onboard.adapters.zenoh_bus import ZenohBus

    fields: Dict[str, Any] = {"vehicle_id": args.id, "mode": args.mode}
    if args.mode == "peer":
        fields.update(listen=(args.listen,), connect=())
    else:
        fields.update(
            listen=(), connect=(args.connect,), username=args.id, password="pw-" + args.id
        )
    config = zenoh_config_for(**fields)

    async def fly() -> int:
        from onboard.core.messages import encoded

        sent = 0
        async with ZenohBus(config) as bus:
            print("ready", flush=True)
            start = float(sys.stdin.readline())  # the common start, CLOCK_MONOTONIC s
            period = 1.0 / args.rate_hz
            count = round(args.seconds * args.rate_hz)
            for seq in range(count):
                delay = start + seq * period - time.monotonic()
                if delay > 0:
                    await asyncio.sleep(delay)
                message = detections_payload(args.id, seq, args.boxes)
                bus.put("detections", message, encoded(message))
                if seq % round(args.rate_hz) == 0:
                    status = {
                        "schema": "onboard.status/1",
                        "seq": seq,
                        "sent_ns": time.monotonic_ns(),
                    }
                    bus.put("status", status, encoded(status))
                sent += 1
            await asyncio.sleep(1.0)  # the last messages leave before the session closes
            print(json.dumps({"sent": sent, "dropped": bus.dropped}), flush=True)
        return 0

    return asyncio.run(fly())


# ---------------------------------------------------------------------------
# The benchmark
# ---------------------------------------------------------------------------


class Station:
    """A ground station's session: every detections sample's (vehicle, seq, latency)."""

    def __init__(self, session: Any) -> None:
        self.session = session
        self.lock = threading.Lock()
        self.got: List[Tuple[str, int, bytes]] = []  # (key, received ns, payload)
        self.subscriber = session.declare_subscriber("onboard/**", self._sample)

    def _sample(self, sample: Any) -> None:
        now = time.monotonic_ns()
        key = str(sample.key_expr)
        data = sample.payload.to_bytes()
        with self.lock:
            self.got.append((key, now, data))

    def close(self) -> None:
        self.subscriber.undeclare()
        self.session.close()

    def detections(self, since_ns: int = 0) -> List[Tuple[str, int, int, int]]:
        """(vehicle, seq, sent ns, received ns) of the detections received after ``since_ns``."""
        with self.lock:
            got = [g for g in self.got if g[1] >= since_ns]
        out = []
        for key, received, data in got:
            if not key.endswith("/detections"):
                continue
            message = json.loads(data)
            if "seq" in message:
                out.append((message["vehicle_id"], message["seq"], message["sent_ns"], received))
        return out

    def keys_with(self, needle: bytes) -> int:
        with self.lock:
            return sum(1 for g in self.got if needle in g[2])


def start_vehicle(
    vehicle: str, mode: str, endpoint: str, args: argparse.Namespace, seconds: float
) -> subprocess.Popen[str]:
    where = ["--listen", endpoint] if mode == "peer" else ["--connect", endpoint]
    process = subprocess.Popen(
        [
            sys.executable, "-m", "tools.bench_fleet", "vehicle", "--id", vehicle,
            "--mode", mode, *where, "--seconds", str(seconds),
            "--rate-hz", str(args.rate_hz), "--boxes", str(args.boxes),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=str(ROOT),
    )  # fmt: skip
    assert process.stdout is not None
    line = process.stdout.readline()
    if line.strip() != "ready":
        raise SystemExit(f"bench fleet: vehicle {vehicle} did not start: {line!r}")
    return process


def go(vehicles: Sequence[subprocess.Popen[str]], lead_s: float) -> float:
    """Tell every vehicle the common start (``lead_s`` from now); returns it."""
    start = time.monotonic() + lead_s
    for process in vehicles:
        assert process.stdin is not None
        process.stdin.write(f"{start}\n")
        process.stdin.flush()
    return start


def finish(vehicles: Sequence[subprocess.Popen[str]]) -> List[Dict[str, int]]:
    reports = []
    for process in vehicles:
        out, _ = process.communicate(timeout=120)
        reports.append(json.loads(out.strip().splitlines()[-1]))
    return reports


def percentile(values: Sequence[float], q: float) -> float:
    ordered = sorted(values)
    if not ordered:
        return float("nan")
    rank = min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))
    return ordered[rank]


def delivery(stations: Sequence[Station], expected: int, below_seq: int) -> Dict[str, Any]:
    """Received and lost (sequence numbers below ``below_seq``, every vehicle, every
    station), latency p50/p99 in ms."""
    latencies: List[float] = []
    received = 0
    for station in stations:
        seen = {(v, s): (sent, got) for v, s, sent, got in station.detections() if s < below_seq}
        received += len(seen)
        latencies += [(got - sent) / 1e6 for sent, got in seen.values()]
    return {
        "expected": expected,
        "received": received,
        "lost": expected - received,
        "p50_ms": percentile(latencies, 50),
        "p99_ms": percentile(latencies, 99),
        "max_ms": max(latencies) if latencies else float("nan"),
    }


def direct_phase(args: argparse.Namespace) -> Dict[str, Any]:
    endpoints = {v: free_endpoint() for v in VEHICLES}
    vehicles = [start_vehicle(v, "peer", endpoints[v], args, args.direct_seconds) for v in VEHICLES]
    stations = [
        Station(open_session(mode="peer", listen=(), connect=tuple(endpoints.values())))
        for _ in STATIONS
    ]
    go(vehicles, lead_s=2.0)
    reports = finish(vehicles)
    time.sleep(0.5)
    count = round(args.direct_seconds * args.rate_hz)
    result = delivery(stations, count * len(VEHICLES) * len(STATIONS), count)
    result["sent"] = sum(r["sent"] for r in reports)
    for station in stations:
        station.close()
    return result


def start_router(toml: Path) -> Tuple[subprocess.Popen[str], float]:
    """`onboard router`, and the CLOCK_MONOTONIC time it said it listens."""
    process = subprocess.Popen(
        [sys.executable, "-u", "-m", "onboard", "router", "--config", str(toml)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=str(ROOT),
    )
    assert process.stdout is not None
    line = process.stdout.readline()
    if not line.startswith("onboard router: listening"):
        raise SystemExit(f"bench fleet: the router did not start: {line!r}")
    return process, time.monotonic()


def router_phase(args: argparse.Namespace, folder: Path) -> Dict[str, Any]:
    users = [*VEHICLES, ROGUE, *STATIONS]
    (folder / "users.txt").write_text("".join(f"{u}:pw-{u}\n" for u in users))
    endpoint = free_endpoint()
    toml = folder / "router.toml"
    toml.write_text(
        f'[router]\nlisten = ["{endpoint}"]\n'
        f"vehicles = {json.dumps([*VEHICLES, ROGUE])}\n"
        f"ground_stations = {json.dumps(list(STATIONS))}\n"
        f'usrpwd_dictionary = "{folder / "users.txt"}"\n'
    )
    router, _ = start_router(toml)
    restart_s = args.restart_window_s
    vehicles = [
        start_vehicle(v, "client", endpoint, args, args.seconds + restart_s) for v in VEHICLES
    ]
    client = {"mode": "client", "listen": (), "connect": (endpoint,)}
    stations = [Station(open_session(username=s, password="pw-" + s, **client)) for s in STATIONS]
    rogue = open_session(username=ROGUE, password="pw-" + ROGUE, **client)
    pushy = open_session(username=STATIONS[1], password="pw-" + STATIONS[1], **client)
    start = go(vehicles, lead_s=2.0)
    refused = 0
    # The rogue's puts, at the vehicles' rate, over the measured window.
    while time.monotonic() < start + args.seconds:
        rogue.put(f"onboard/{VEHICLES[0]}/detections", b'{"rogue": "uav-9 as uav-1"}')
        pushy.put(f"onboard/{VEHICLES[1]}/status", b'{"rogue": "a station publishing"}')
        refused += 2
        time.sleep(1.0 / args.rate_hz)
    count = round(args.seconds * args.rate_hz)
    # The restart: a second into the window after the measured one.
    time.sleep(max(0.0, start + args.seconds + 1.0 - time.monotonic()))
    router.kill()
    router.wait()
    killed_ns = time.monotonic_ns()
    router, listening = start_router(toml)
    listening_ns = int(listening * 1e9)
    reports = finish(vehicles)
    time.sleep(0.5)
    result = delivery(stations, count * len(VEHICLES) * len(STATIONS), count)
    back: List[float] = []
    for station in stations:
        for vehicle in VEHICLES:
            firsts = [got for v, _, _, got in station.detections(killed_ns) if v == vehicle]
            back.append((min(firsts) - killed_ns) / 1e9 if firsts else float("inf"))
    arrived = sum(station.keys_with(b'"rogue"') for station in stations)
    result.update(
        sent=sum(r["sent"] for r in reports),
        dropped_by_vehicles=sum(r["dropped"] for r in reports),
        refused_sent=refused,
        refused_arrived=arrived,
        back_after_kill_s=[min(back), max(back)],
        router_restart_s=(listening_ns - killed_ns) / 1e9,
    )
    for session in (rogue, pushy):
        session.close()
    for station in stations:
        station.close()
    router.send_signal(signal.SIGTERM)
    router.communicate(timeout=30)
    return result


def run(args: argparse.Namespace) -> Dict[str, Any]:
    with tempfile.TemporaryDirectory(prefix="onboard-fleet-") as folder:
        direct = direct_phase(args)
        routed = router_phase(args, Path(folder))
    return {
        "vehicles": len(VEHICLES),
        "stations": len(STATIONS),
        "rate_hz": args.rate_hz,
        "payload_bytes": len(json.dumps(detections_payload("uav-1", 0, args.boxes))),
        "direct": direct,
        "router": routed,
        "router_adds_p50_ms": routed["p50_ms"] - direct["p50_ms"],
        "router_adds_p99_ms": routed["p99_ms"] - direct["p99_ms"],
    }


def report(r: Dict[str, Any], direct_s: float, routed_s: float) -> List[str]:
    d, t = r["direct"], r["router"]

    def delivered(phase: Dict[str, Any]) -> str:
        return (
            f"received {phase['received']} of {phase['expected']}, lost {phase['lost']}; "
            f"latency p50 {phase['p50_ms']:.2f} ms, p99 {phase['p99_ms']:.2f} ms, "
            f"max {phase['max_ms']:.2f} ms"
        )

    first, last = t["back_after_kill_s"]
    return [
        f"bench fleet: {r['vehicles']} vehicles x {r['rate_hz']:g} Hz detections "
        f"({r['payload_bytes'] / 1000:.1f} kB) + 1 Hz status, "
        f"{r['stations']} ground stations, loopback",
        f"  peer-to-peer ({direct_s:g} s): {delivered(d)}",
        f"  through the router ({routed_s:g} s): {delivered(t)}",
        f"  the router adds p50 {r['router_adds_p50_ms']:+.2f} ms, "
        f"p99 {r['router_adds_p99_ms']:+.2f} ms (goal: p99 <= +2 ms)",
        f"  refused: {t['refused_sent']} publications (uav-9 under onboard/uav-1/, "
        f"a station's status), {t['refused_arrived']} arrived",
        "  router restart (SIGKILL, a new `onboard router` at once; its line 'listening' "
        f"read {t['router_restart_s']:.2f} s after the kill): every station hears every "
        f"vehicle again {first:.3f}-{last:.3f} s after the kill (goal: <= 2 s)",
    ]


def main(argv: Optional[Sequence[str]] = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["vehicle"]:
        vehicle = argparse.ArgumentParser(prog="bench fleet vehicle")
        vehicle.add_argument("vehicle")
        vehicle.add_argument("--id", required=True)
        vehicle.add_argument("--mode", choices=["peer", "client"], required=True)
        vehicle.add_argument("--listen", default="")
        vehicle.add_argument("--connect", default="")
        vehicle.add_argument("--seconds", type=float, required=True)
        vehicle.add_argument("--rate-hz", type=float, required=True)
        vehicle.add_argument("--boxes", type=int, required=True)
        return vehicle_main(vehicle.parse_args(argv))
    parser = argparse.ArgumentParser(prog="bench fleet", description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="through the router")
    parser.add_argument("--direct-seconds", type=float, default=20.0, help="peer-to-peer")
    parser.add_argument(
        "--rate-hz", type=float, default=10.0, help="detections a second, each vehicle"
    )
    parser.add_argument("--boxes", type=int, default=15, help="detections a message")
    parser.add_argument(
        "--restart-window-s",
        type=float,
        default=6.0,
        help="publishing after the measured window, across the router's restart",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    for name in ("seconds", "direct_seconds", "rate_hz", "restart_window_s"):
        if not getattr(args, name) > 0:
            parser.error(f"--{name.replace('_', '-')} must be > 0")
    result = run(args)
    if args.json:
        print(json.dumps(result))
    else:
        print("\n".join(report(result, args.direct_seconds, args.seconds)))
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
