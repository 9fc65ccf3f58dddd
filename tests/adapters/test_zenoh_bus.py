"""The Zenoh bus with real sessions on loopback: messages, liveliness, info, configuration."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import socket
import time
from typing import Any, Callable, List

import pytest
import zenoh

from onboard.adapters.sockets import free_port
from onboard.adapters.zenoh_bus import ZenohBus, session_entries
from onboard.config import ConfigError, default_config, load_config
from tests.conftest import WriteToml

DEFAULTS = default_config().zenoh


def free_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"


def ground_station(endpoint: str) -> Any:
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("connect/endpoints", json.dumps([endpoint]))
    return zenoh.open(config)


def wait_for(condition: Callable[[], bool], timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.02)
    return condition()


def test_messages_liveliness_and_info_reach_a_ground_station() -> None:
    endpoint = free_endpoint()
    config = dataclasses.replace(DEFAULTS, vehicle_id="uav-7", listen=(endpoint,))
    received: List[Any] = []
    presence: List[Any] = []
    subscribers: List[Any] = []
    sessions: List[Any] = []

    async def fly() -> None:
        async with ZenohBus(config, info=lambda: {"version": "test"}) as bus:
            # The vehicle first, then a ground station connecting to it (as in the field).
            gcs = ground_station(endpoint)
            subscribers.append(
                gcs.declare_subscriber(
                    "onboard/*/detections",
                    lambda s: received.append((str(s.key_expr), s.payload.to_bytes())),
                )
            )
            # history: tokens declared before the ground station came are reported too.
            subscribers.append(
                gcs.liveliness().declare_subscriber(
                    "onboard/*/alive",
                    lambda s: presence.append((str(s.key_expr), str(s.kind))),
                    history=True,
                )
            )
            sessions.append(gcs)
            assert wait_for(lambda: len(presence) == 1), "no liveliness token seen"

            def heard() -> bool:
                # The link may take a moment: publish until the ground station hears.
                bus.publish("detections", {"frame": 1})
                return bool(received)

            assert wait_for(heard), "no detections message heard"
            replies = [r.ok.payload.to_bytes() for r in gcs.get("onboard/uav-7/info")]
            assert [json.loads(r) for r in replies] == [{"version": "test"}]
            assert bus.published["detections"] >= 1

    asyncio.run(fly())
    assert wait_for(lambda: len(presence) == 2)
    assert presence == [
        ("onboard/uav-7/alive", "SampleKind.PUT"),
        ("onboard/uav-7/alive", "SampleKind.DELETE"),
    ]
    assert received[0] == ("onboard/uav-7/detections", b'{"frame":1}')
    for subscriber in subscribers:
        subscriber.undeclare()
    sessions[0].close()


def test_tls_and_passwords_become_zenoh_keys_it_accepts() -> None:
    config = dataclasses.replace(
        DEFAULTS,
        mode="client",
        connect=("tls/127.0.0.1:7448",),
        listen=(),
        tls_root_ca="ca.pem",
        tls_certificate="me.pem",
        tls_private_key="me.key",
        username="pilot",
        password="secret",
    )
    entries = dict(session_entries(config))
    assert entries["mode"] == '"client"'
    assert entries["transport/link/tls/root_ca_certificate"] == '"ca.pem"'
    assert entries["transport/auth/usrpwd/user"] == '"pilot"'
    zconfig = zenoh.Config()
    for name, value in entries.items():
        zconfig.insert_json5(name, value)  # raises on a key zenoh does not know
    assert "tls" not in json.dumps(session_entries(DEFAULTS))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            '[zenoh]\nvehicle_id = "a/b"\n',
            "zenoh.vehicle_id must be letters, digits, '-' or '_', got " + '"a/b"',
        ),
        ('[zenoh]\nmode = "router"\n', "zenoh.mode must be one of"),
        (
            '[zenoh]\ntls_certificate = "me.pem"\n',
            "zenoh.tls_private_key and tls_certificate must be given together",
        ),
    ],
)
def test_bad_zenoh_settings_are_one_line(write_toml: WriteToml, text: str, message: str) -> None:
    path = write_toml(text)
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    assert str(caught.value).startswith(f"{path}: {message}")
