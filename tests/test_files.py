"""onboard.files: every file read whole is read bounded, and only if it ends (issue 34).

``/dev/zero`` as ``labels_file`` grew ``config check`` to 23.9 GB; TLS files on it were
called valid; ``onboard detect`` on a FIFO blocked for ever. Each is one line now."""

from __future__ import annotations

import asyncio
import dataclasses
import os
from pathlib import Path

import pytest

from onboard.adapters.zenoh_bus import ZenohBus, ZenohBusError
from onboard.config import default_config
from onboard.files import LIMITS, FileRefused, check_file, read_bounded, read_text_bounded
from tests.adapters.harness import free_udp_port
from tests.conftest import WriteToml
from tests.helpers import assert_one_line_error, run_onboard

fifo_needed = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no FIFOs on this system")


@fifo_needed
def test_devices_and_fifos_are_refused_without_reading_or_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)  # nobody writes to it: opening it to read would block
    for path in ("/dev/zero", str(fifo)):
        with pytest.raises(FileRefused, match="not a regular file"):
            read_bounded(path, "labels", "labels file")
        with pytest.raises(FileRefused, match="not a regular file"):
            check_file(path, "tls", "zenoh.tls_root_ca")
    with pytest.raises(FileRefused, match="is a directory"):
        read_bounded(str(tmp_path), "labels", "labels file")
    with pytest.raises(FileRefused, match="no such file"):
        read_bounded(str(tmp_path / "none"), "labels", "labels file")


def test_a_file_beyond_its_kinds_limit_is_refused_and_one_within_is_read(tmp_path: Path) -> None:
    big = tmp_path / "labels.txt"
    big.write_bytes(b"car\n" * (LIMITS["labels"] // 4 + 1))
    with pytest.raises(FileRefused, match="more than labels files may hold"):
        read_bounded(str(big), "labels", "labels file")
    with pytest.raises(FileRefused, match="more than labels files may hold"):
        check_file(str(big), "labels", "labels file")
    small = tmp_path / "names.txt"
    small.write_text("car\nvan\n", encoding="utf-8")
    assert read_text_bounded(str(small), "labels", "labels file") == "car\nvan\n"
    small.write_bytes(b"\xff\xfe")
    with pytest.raises(FileRefused, match="not UTF-8 text"):
        read_text_bounded(str(small), "labels", "labels file")


@pytest.mark.parametrize(
    ("section", "key"),
    [
        ("experts", "bev_labels_file"),
        ("zenoh", "tls_root_ca"),
        ("zenoh", "usrpwd_dictionary"),
    ],
)
def test_config_check_refuses_a_file_that_never_ends_in_one_line(
    write_toml: WriteToml, section: str, key: str
) -> None:
    extra = 'username = "a"\npassword = "b"\n' if key == "usrpwd_dictionary" else ""
    text = (
        f'[telemetry]\nconnection = "udpin:127.0.0.1:{free_udp_port()}"\n'
        f'[{section}]\n{key} = "/dev/zero"\n{extra}'
    )
    done = run_onboard("config", "check", str(write_toml(text)))
    assert done.returncode == 2, done
    assert "Traceback" not in done.stderr
    assert any("/dev/zero: not a regular file" in line for line in done.stderr.splitlines())


def test_router_refuses_a_dictionary_that_never_ends(write_toml: WriteToml) -> None:
    port = free_udp_port()
    text = (
        f'[router]\nlisten = ["tcp/127.0.0.1:{port}"]\nusrpwd_dictionary = "/dev/zero"\n'
        'vehicles = ["drone"]\nground_stations = ["gcs"]\naccess_control = true\n'
    )
    done = run_onboard("router", "--config", str(write_toml(text)))
    assert_one_line_error(done, "router.usrpwd_dictionary /dev/zero: not a regular file")


@fifo_needed
def test_detect_on_a_fifo_is_one_line_not_a_hang(tmp_path: Path) -> None:
    fifo = tmp_path / "frame.jpg"
    os.mkfifo(fifo)
    done = run_onboard("detect", str(fifo), "--altitude-m", "50")
    assert_one_line_error(done, f"image {fifo}: not a regular file")


def test_log_import_of_a_device_is_one_line(tmp_path: Path) -> None:
    done = run_onboard("log", "import", "/dev/zero", str(tmp_path / "out.mcap"))
    assert_one_line_error(done, "log /dev/zero: not a regular file")


def test_the_bus_refuses_tls_files_that_never_end_before_zenoh_reads_them() -> None:
    config = dataclasses.replace(
        default_config().zenoh,
        mode="client",
        connect=("tls/127.0.0.1:1",),
        listen=(),
        tls_root_ca="/dev/zero",
    )

    async def main() -> None:
        async with ZenohBus(config, info=lambda: {}):
            pass

    with pytest.raises(ZenohBusError, match=r"zenoh\.tls_root_ca /dev/zero: not a regular file"):
        asyncio.run(main())


def test_detect_refuses_a_strip_no_plan_can_keep_usable(tmp_path: Path) -> None:
    import cv2
    import numpy as np

    strip = tmp_path / "strip.png"
    cv2.imwrite(str(strip), np.full((1, 100_000, 3), 128, np.uint8))
    done = run_onboard("detect", str(strip), "--altitude-m", "50")
    assert_one_line_error(done, "100000×1 px is more elongated than 24:1")
