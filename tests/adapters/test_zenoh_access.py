"""Zenoh access control with real sessions: the right credentials or certificate get the
vehicle's detections; wrong, absent or uncertified ones get nothing."""

from __future__ import annotations

import asyncio
import dataclasses
import io
import shutil
import subprocess
import threading
from pathlib import Path
from typing import Tuple

import pytest

from onboard.adapters.zenoh_bus import ZenohBus
from onboard.config import ConfigError, default_config, load_config
from onboard.gcs import watch
from onboard.sections import ZenohConfig
from tests.adapters.test_zenoh_bus import free_endpoint
from tests.conftest import WriteToml

DEFAULTS = default_config().zenoh


def heard(vehicle: ZenohConfig, station: ZenohConfig, connect: str, listen_s: float) -> int:
    """Detections messages a ground station with ``station``'s credentials hears in
    ``listen_s`` from a vehicle with ``vehicle``'s, publishing every 50 ms."""
    out = io.StringIO()
    result: dict = {}

    def ground() -> None:
        result["seen"] = watch([connect], "uav-9", True, 3, out, listen_s, station)[1]

    async def fly() -> None:
        async with ZenohBus(vehicle) as bus:
            thread = threading.Thread(target=ground, daemon=True)
            thread.start()
            while thread.is_alive():
                bus.publish("detections", {"frame": {"index": 1}})
                await asyncio.sleep(0.05)

    asyncio.run(fly())
    return int(result["seen"]["detections"])


def test_user_and_password_let_in_the_right_peers_only(tmp_path: Path) -> None:
    users = tmp_path / "users.txt"
    users.write_text("gcs:gcs-password\n")
    endpoint = free_endpoint()
    vehicle = dataclasses.replace(
        DEFAULTS,
        vehicle_id="uav-9",
        listen=(endpoint,),
        username="uav-9",
        password="vehicle-password",
        usrpwd_dictionary=str(users),
    )
    right = dataclasses.replace(DEFAULTS, listen=(), username="gcs", password="gcs-password")
    wrong = dataclasses.replace(right, password="guessed")
    assert heard(vehicle, right, endpoint, 20.0) == 3
    assert heard(vehicle, wrong, endpoint, 2.0) == 0
    assert heard(vehicle, dataclasses.replace(DEFAULTS, listen=()), endpoint, 2.0) == 0


def _certificates(folder: Path) -> Tuple[Path, ...]:
    """A CA, and a vehicle's and a ground station's certificate it signed (openssl)."""

    def run(*args: str) -> None:
        subprocess.run(["openssl", *args], cwd=folder, check=True, capture_output=True)

    run(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        "ca.key",
        "-out",
        "ca.pem",
        "-days",
        "2",
        "-subj",
        "/CN=onboard test CA",
    )
    (folder / "san.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    for name in ("vehicle", "gcs"):
        run(
            "req",
            "-newkey",
            "rsa:2048",
            "-nodes",
            "-keyout",
            f"{name}.key",
            "-out",
            f"{name}.csr",
            "-subj",
            "/CN=localhost",
        )
        run(
            "x509",
            "-req",
            "-in",
            f"{name}.csr",
            "-CA",
            "ca.pem",
            "-CAkey",
            "ca.key",
            "-CAcreateserial",
            "-out",
            f"{name}.pem",
            "-days",
            "2",
            "-extfile",
            "san.ext",
        )
    return tuple(folder / f for f in ("ca.pem", "vehicle.pem", "vehicle.key", "gcs.pem", "gcs.key"))


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl to make certificates")
def test_mutual_tls_lets_in_only_peers_with_a_certificate_of_the_ca(tmp_path: Path) -> None:
    ca, vehicle_cert, vehicle_key, gcs_cert, gcs_key = _certificates(tmp_path)
    port = free_endpoint().rsplit(":", 1)[1]
    endpoint = f"tls/localhost:{port}"
    vehicle = dataclasses.replace(
        DEFAULTS,
        vehicle_id="uav-9",
        listen=(endpoint,),
        tls_root_ca=str(ca),
        tls_certificate=str(vehicle_cert),
        tls_private_key=str(vehicle_key),
        tls_mutual=True,
    )
    certified = dataclasses.replace(
        DEFAULTS,
        listen=(),
        tls_root_ca=str(ca),
        tls_certificate=str(gcs_cert),
        tls_private_key=str(gcs_key),
        tls_mutual=True,
    )
    uncertified = dataclasses.replace(DEFAULTS, listen=(), tls_root_ca=str(ca))
    assert heard(vehicle, certified, endpoint, 20.0) == 3
    # TLS without client certificates served a peer that had none; now it is refused.
    assert heard(vehicle, uncertified, endpoint, 2.0) == 0


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (
            '[zenoh]\nusername = "u"\npassword = "p"\n',
            "zenoh.usrpwd_dictionary is needed when the node listens with username and password",
        ),
        ("[zenoh]\ntls_mutual = true\n", "zenoh.tls_mutual needs tls_root_ca"),
    ],
)
def test_access_that_would_refuse_everyone_is_a_configuration_error(
    write_toml: WriteToml, text: str, message: str
) -> None:
    with pytest.raises(ConfigError, match=message):
        load_config(write_toml(text))
