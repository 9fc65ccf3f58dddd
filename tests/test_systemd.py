"""The systemd unit: systemd accepts it, and it runs commands that exist."""

from __future__ import annotations

import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from onboard.cli import build_parser
from onboard.sections import ServiceConfig
from tests.helpers import ROOT

UNIT = ROOT / "systemd" / "onboard.service"
ROUTER_UNIT = ROOT / "systemd" / "onboard-router.service"
INSTALLED = "/opt/onboard/venv/bin/onboard"
BOTH = pytest.mark.parametrize("source", [UNIT, ROUTER_UNIT], ids=["service", "router"])


def exec_lines(source: Path = UNIT) -> list:
    return [
        line.split("=", 1)[1]
        for line in source.read_text().splitlines()
        if line.startswith(("ExecStart=", "ExecStartPre="))
    ]


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")
@BOTH
def test_systemd_accepts_the_unit_without_a_word(tmp_path: Path, source: Path) -> None:
    # The unit names the Jetson's install path; here, this checkout's command.
    here = str(Path(sys.executable).parent / "onboard")
    unit = tmp_path / source.name
    unit.write_text(source.read_text().replace(INSTALLED, here))
    done = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout + done.stderr == ""


@pytest.mark.parametrize(
    ("source", "config"),
    [(UNIT, "/etc/onboard/onboard.toml"), (ROUTER_UNIT, "/etc/onboard/router.toml")],
)
def test_the_unit_runs_commands_the_cli_has(source: Path, config: str) -> None:
    parser = build_parser()
    lines = exec_lines(source)
    assert [shlex.split(line)[0] for line in lines] == [INSTALLED, INSTALLED]
    for line in lines:
        args = parser.parse_args(shlex.split(line)[1:])
        assert args.config == config


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze here")
@BOTH
def test_the_unit_is_hardened_to_at_most_3_0(tmp_path: Path, source: Path) -> None:
    unit = tmp_path / source.name
    unit.write_text(source.read_text())
    # --threshold: the exit status fails above an exposure of 3.0 (30 in tenths).
    done = subprocess.run(
        ["systemd-analyze", "security", "--offline=yes", "--threshold=30", str(unit)],
        capture_output=True,
        text=True,
        check=False,
    )
    overall = [line for line in done.stdout.splitlines() if "Overall exposure" in line]
    assert done.returncode == 0, overall or done.stderr
    assert float(overall[0].split(":")[1].split()[0]) <= 3.0
    assert done.stderr == ""


def test_the_unit_is_type_notify_with_a_watchdog() -> None:
    keys = dict(
        line.split("=", 1)
        for line in UNIT.read_text().splitlines()
        if "=" in line and line[0].isupper()
    )
    assert keys["Type"] == "notify"
    assert keys["NotifyAccess"] == "main"
    # Fed once a status message: WatchdogSec must span two of them at the default rate.
    assert int(keys["WatchdogSec"]) >= 2 / ServiceConfig().status_hz
    assert keys["Restart"] == "on-failure"
