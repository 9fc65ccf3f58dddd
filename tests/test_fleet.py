"""A fleet through a real Zenoh router: `onboard router` with access control, a vehicle
(`onboard sim` as a client) that starts before its router, ground stations, a vehicle
that publishes under another's key, and the router restarted mid-flight."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import pytest
import zenoh

from onboard.adapters.zenoh_bus import session_entries, zenoh_config
from onboard.config import default_config
from tests.adapters.harness import free_udp_port
from tests.adapters.test_zenoh_bus import free_endpoint
from tests.helpers import ROOT, assert_one_line_error, run_onboard
from tests.test_service import launch_sim, start_sim, validator, wait_flown

USERS = "uav-1:pw1\nuav-2:pw2\nuav-3:pw3\nuav-9:pw9\ngcs-a:pwa\ngcs-b:pwb\n"


def router_toml(
    folder: Path, endpoint: str, extra: str = "", vehicles: Tuple[str, ...] = ("uav-3", "uav-9")
) -> Path:
    (folder / "users.txt").write_text(USERS)
    toml = folder / "router.toml"
    toml.write_text(
        f'[router]\nlisten = ["{endpoint}"]\nvehicles = {json.dumps(list(vehicles))}\n'
        f'ground_stations = ["gcs-a", "gcs-b"]\nusrpwd_dictionary = "{folder / "users.txt"}"\n'
        + extra
    )
    return toml


def start_router(toml: Path) -> subprocess.Popen[str]:
    """`onboard router`, returned once it says it listens."""
    process = subprocess.Popen(
        [sys.executable, "-u", "-m", "onboard", "router", "--config", str(toml)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=str(ROOT),
    )
    assert process.stdout is not None
    assert process.stderr is not None
    line = process.stdout.readline()
    assert line.startswith("onboard router: listening on "), line + process.stderr.read()
    return process


def client(endpoint: str, user: str, password: str) -> Any:
    """A Zenoh client of the router with these credentials (the service's own mapping)."""
    config = dataclasses.replace(
        default_config().zenoh,
        mode="client",
        listen=(),
        connect=(endpoint,),
        username=user,
        password=password,
    )
    return zenoh.open(zenoh_config(session_entries(config)))


class Observer:
    """A ground station's view: every sample under onboard/ and the presence changes."""

    def __init__(self, session: Any) -> None:
        self.lock = threading.Lock()
        self.samples: List[Tuple[float, str, bytes]] = []
        self.presence: List[Tuple[str, str]] = []
        self._declared = [
            session.declare_subscriber("onboard/**", self._sample),
            session.liveliness().declare_subscriber("onboard/*/alive", self._alive, history=True),
        ]

    def _sample(self, sample: Any) -> None:
        with self.lock:
            self.samples.append((time.monotonic(), str(sample.key_expr), sample.payload.to_bytes()))

    def _alive(self, sample: Any) -> None:
        with self.lock:
            kind = "PUT" if sample.kind == zenoh.SampleKind.PUT else "DELETE"
            self.presence.append((str(sample.key_expr), kind))

    def keys(self, since: float = 0.0) -> List[str]:
        with self.lock:
            return [k for t, k, _ in self.samples if t >= since]

    def first(self, key: str, since: float, timeout_s: float) -> Optional[float]:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self.lock:
                hit = [t for t, k, _ in self.samples if t >= since and k == key]
            if hit:
                return hit[0]
            time.sleep(0.02)
        return None

    def last(self, key: str) -> Dict[str, Any]:
        with self.lock:
            payload = [p for _, k, p in self.samples if k == key][-1]
        message: Dict[str, Any] = json.loads(payload)
        return message


def vehicle_toml(folder: Path, endpoint: str, vehicle: str = "uav-3", extra: str = "") -> Path:
    """A vehicle of the router's: a client with its id as its username (USERS' password)."""
    toml = folder / f"{vehicle}.toml"
    toml.write_text(
        f'[telemetry]\nconnection = "udpin:127.0.0.1:{free_udp_port()}"\n'
        f'[zenoh]\nvehicle_id = "{vehicle}"\nmode = "client"\nlisten = []\n'
        f'connect = ["{endpoint}"]\nusername = "{vehicle}"\npassword = "pw{vehicle[-1]}"\n'
        "[recorder]\nenabled = false\n" + extra
    )
    return toml


def test_a_fleet_flies_through_the_router_with_its_roles_enforced(tmp_path: Path) -> None:
    endpoint = free_endpoint()
    # The vehicle boots before the router (a ground station switched on later): it
    # flies on, counting what it could not send.
    sim = start_sim(vehicle_toml(tmp_path, endpoint), until_s=3.0)
    router = start_router(router_toml(tmp_path, endpoint))
    sessions = []
    try:
        station = client(endpoint, "gcs-a", "pwa")
        sessions.append(station)
        seen = Observer(station)
        started = time.monotonic()
        assert seen.first("onboard/uav-3/status", started, 60) is not None, seen.keys()
        assert seen.first("onboard/uav-3/detections", started, 60) is not None, seen.keys()
        status = seen.last("onboard/uav-3/status")
        validator("status").validate(status)
        assert status["zenoh"]["mode"] == "client"
        assert status["zenoh"]["open"] is True
        assert status["zenoh"]["dropped"] > 0, status["zenoh"]
        assert ("onboard/uav-3/alive", "PUT") in seen.presence, seen.presence

        # A vehicle publishing under another's key, a ground station publishing anything
        # but a target selection: refused by the router. What each may do still arrives.
        rogue = client(endpoint, "uav-9", "pw9")
        other_station = client(endpoint, "gcs-b", "pwb")
        sessions += [rogue, other_station]
        time.sleep(0.5)  # the subscriptions reach the new clients through the router
        before = time.monotonic()
        for _ in range(20):
            rogue.put("onboard/uav-3/detections", b'{"rogue": true}')
            rogue.put("elsewhere/uav-3", b"{}")
            other_station.put("onboard/uav-3/status", b'{"rogue": true}')
        rogue.put("onboard/uav-9/status", b'{"own": true}')
        other_station.put("onboard/uav-9/target", b'{"track_id": null}')
        assert seen.first("onboard/uav-9/status", before, 10) is not None
        assert seen.first("onboard/uav-9/target", before, 10) is not None
        with seen.lock:
            payloads = [p for t, _, p in seen.samples if t >= before]
        assert not [p for p in payloads if b"rogue" in p], "a refused publication arrived"
        assert "elsewhere/uav-3" not in seen.keys(before)

        # The ground station's command line, through the router with its credentials.
        gcs_toml = tmp_path / "gcs.toml"
        gcs_toml.write_text('[zenoh]\nmode = "client"\nusername = "gcs-b"\npassword = "pwb"\n')
        done = run_onboard(
            "gcs", "--config", str(gcs_toml), "--connect", endpoint,
            "--vehicle", "uav-3", "--json", "--count", "2", "--duration", "60",
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        lines = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
        assert sum(1 for m in lines if m.get("schema") == "onboard.detections/1") == 2

        # The router restarted mid-flight: the vehicle and the station come back.
        router.kill()
        router.wait()
        restarted = time.monotonic()
        router = start_router(tmp_path / "router.toml")
        back = seen.first("onboard/uav-3/detections", restarted, 30)
        assert back is not None, "no detections after the router's restart"
        print(f"reconnected {back - restarted:.2f} s after the router's restart")
        assert seen.presence.count(("onboard/uav-3/alive", "PUT")) == 2, seen.presence
        assert ("onboard/uav-3/alive", "DELETE") in seen.presence
    finally:
        for session in sessions:
            session.close()
        sim.send_signal(signal.SIGINT)
        sim.communicate(timeout=60)
        router.send_signal(signal.SIGTERM)
        out, err = router.communicate(timeout=30)
    assert router.returncode == 0, err
    assert "onboard router: stopped" in out


FLEET = ("uav-1", "uav-2", "uav-3")
STATIONS = ("gcs-a", "gcs-b")


def start_station(folder: Path, user: str, endpoint: str, duration_s: float) -> Any:
    """`onboard gcs --json` of every vehicle as a user starts it, with ``user``'s
    credentials; what it prints goes to ``folder/user.out`` (a file, not a pipe: a pipe
    read only after another station's would fill and stall it)."""
    toml = folder / f"{user}.toml"
    toml.write_text(f'[zenoh]\nmode = "client"\nusername = "{user}"\npassword = "pw{user[-1]}"\n')
    command = ["gcs", "--config", str(toml), "--connect", endpoint, "--vehicle", "*"]
    with open(folder / f"{user}.out", "w") as out, open(folder / f"{user}.err", "w") as err:
        return subprocess.Popen(
            [sys.executable, "-m", "onboard", *command, "--json", "--duration", str(duration_s)],
            stdout=out,
            stderr=err,
            text=True,
            cwd=str(ROOT),
        )


def test_three_simulated_flights_and_two_ground_stations_share_one_router(
    tmp_path: Path,
) -> None:
    # Three full `onboard sim` (their own autopilots, cameras and models) as the router's
    # clients, and two `onboard gcs` as users start them: each station hears every vehicle.
    endpoint = free_endpoint()
    router = start_router(router_toml(tmp_path, endpoint, vehicles=FLEET))
    # 2 Hz: three flights share this machine's cores with the rest of the suite.
    sims = [
        launch_sim(vehicle_toml(tmp_path, endpoint, vehicle, "[capture]\nrate_hz = 2.0\n"))
        for vehicle in FLEET
    ]
    try:
        for sim in sims:
            wait_flown(sim, until_s=1.0)
            assert sim.poll() is None, sim.communicate()[1]
        stations = [start_station(tmp_path, user, endpoint, 12.0) for user in STATIONS]
        for station in stations:
            station.wait(timeout=120)
    finally:
        for sim in sims:
            sim.send_signal(signal.SIGINT)
        ended = [sim.communicate(timeout=60) for sim in sims]
        router.send_signal(signal.SIGTERM)
        router.communicate(timeout=30)
    for station, user in zip(stations, STATIONS):
        assert station.returncode == 0, (tmp_path / f"{user}.err").read_text()
        counts: Dict[Tuple[str, str], int] = {}
        for line in (tmp_path / f"{user}.out").read_text().splitlines():
            message = json.loads(line)
            topic = message["schema"].split(".")[1].split("/")[0]
            if topic != "presence":
                validator(topic).validate(message)
            key = (message["vehicle_id"], topic)
            counts[key] = counts.get(key, 0) + 1
        print(user, {f"{v} {t}": n for (v, t), n in sorted(counts.items())})
        for vehicle in FLEET:
            for topic in ("presence", "status", "detections", "tracks"):
                assert counts.get((vehicle, topic), 0) >= 1, (user, vehicle, topic, counts)
        assert {vehicle for vehicle, _ in counts} == set(FLEET), counts
    for sim, (_, err) in zip(sims, ended):
        assert sim.returncode == 0, err


@pytest.mark.parametrize(
    ("extra", "fragments"),
    [
        ("vehicles = []\nground_stations = []\n", ["access_control needs vehicles"]),
        ('vehicles = ["uav-3", "uav-7"]\n', ["'uav-7' has no user:password line"]),
        ('ground_stations = ["uav-3"]\n', ["both name 'uav-3'"]),
        ('usrpwd_dictionary = "/nonexistent/users.txt"\n', ["/nonexistent/users.txt"]),
    ],
)
def test_a_router_that_cannot_enforce_its_roles_says_why(
    tmp_path: Path, extra: str, fragments: List[str]
) -> None:
    (tmp_path / "users.txt").write_text(USERS)
    toml = tmp_path / "router.toml"
    keys = {
        "listen": f'["{free_endpoint()}"]',
        "vehicles": '["uav-3"]',
        "ground_stations": '["gcs-a"]',
        "usrpwd_dictionary": f'"{tmp_path / "users.txt"}"',
    }
    for line in extra.splitlines():
        name, _, value = line.partition(" = ")
        keys[name] = value
    toml.write_text("[router]\n" + "".join(f"{k} = {v}\n" for k, v in keys.items()))
    assert_one_line_error(run_onboard("router", "--config", str(toml)), *fragments)


def test_a_router_on_a_port_in_use_says_so(tmp_path: Path) -> None:
    endpoint = free_endpoint()
    router = start_router(router_toml(tmp_path, endpoint))
    try:
        second = tmp_path / "second"
        second.mkdir()
        done = run_onboard("router", "--config", str(router_toml(second, endpoint)))
        assert_one_line_error(done, "router: cannot listen on", endpoint)
    finally:
        router.send_signal(signal.SIGTERM)
        router.communicate(timeout=30)
    assert router.returncode == 0


def test_the_same_router_for_zenohd_is_a_configuration_zenoh_reads(tmp_path: Path) -> None:
    endpoint = free_endpoint()
    done = run_onboard(
        "router", "--config", str(router_toml(tmp_path, endpoint)), "--zenohd-config"
    )
    assert done.returncode == 0, done.stderr
    tree = json.loads(done.stdout)
    assert tree["mode"] == "router"
    assert tree["listen"]["endpoints"] == [endpoint]
    assert tree["access_control"]["default_permission"] == "deny"
    assert tree["transport"]["auth"]["usrpwd"]["dictionary_file"].endswith("users.txt")
    zenoh.Config.from_json5(done.stdout)  # raises on a key or value zenoh does not take


def test_the_router_tells_systemd_it_is_ready_once_it_listens(tmp_path: Path) -> None:
    endpoint = free_endpoint()
    path = tmp_path / "notify"
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as manager:
        manager.bind(str(path))
        manager.settimeout(30)
        done = subprocess.run(
            [sys.executable, "-m", "onboard", "router", "--config",
             str(router_toml(tmp_path, endpoint)), "--duration", "0.5"],
            cwd=str(ROOT), env={**os.environ, "NOTIFY_SOCKET": str(path)},
            capture_output=True, text=True, timeout=60, check=False,
        )  # fmt: skip
        said = [manager.recv(4096).decode(), manager.recv(4096).decode()]
    assert done.returncode == 0, done.stderr
    assert said[0] == f"READY=1\nSTATUS=listening on {endpoint}\n"
    assert said[1] == "STOPPING=1\n"


def test_config_check_finds_what_the_router_would_refuse(tmp_path: Path) -> None:
    # The router unit's ExecStartPre: a role's user without a line fails before the start.
    toml = router_toml(tmp_path, free_endpoint())
    toml.write_text(toml.read_text().replace('"gcs-b"]', '"gcs-b", "gcs-c"]'))
    done = run_onboard("config", "check", str(toml))
    assert_one_line_error(done, f"{toml}: router: 'gcs-c' has no user:password line")
    ok = run_onboard("config", "check", str(router_toml(tmp_path, free_endpoint())))
    assert ok.returncode == 0, ok.stderr
