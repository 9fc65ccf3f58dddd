"""`onboard plan` and `onboard config`, run as a user runs them."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import List

import pytest

from onboard import __version__
from onboard.config import default_config, load_config, render_example
from onboard.core.resize import bucket_shapes, plan_for_altitude
from onboard.pipeline import open_expert
from tests.adapters.harness import free_udp_port
from tests.adapters.test_zenoh_bus import free_endpoint
from tests.conftest import WriteToml
from tests.helpers import EXAMPLE_CONFIG, ROOT, assert_one_line_error, run_onboard

DEFAULTS = default_config()
#: `onboard plan` plans for the bundled BEV expert, whose own reference wins over the config's.
BEV_POLICY = open_expert("bev", DEFAULTS).policy(DEFAULTS.adaptive)


def test_plan_json_is_the_core_plan() -> None:
    done = run_onboard("plan", "--altitude-m", "50", "--config", str(EXAMPLE_CONFIG), "--json")
    assert done.returncode == 0, done.stderr
    record = json.loads(done.stdout)
    plan = plan_for_altitude((1280, 720), 50.0, DEFAULTS.camera, BEV_POLICY)
    assert record["altitude_agl_m"] == 50.0
    assert record["gsd_native_m_per_px"] == pytest.approx(plan.gsd_native_m_per_px)
    assert record["gsd_target_m_per_px"] == pytest.approx(plan.gsd_target_m_per_px)
    assert record["scale"] == pytest.approx(plan.scale)
    assert record["resized_wh"] == list(plan.resized_wh)
    assert record["input_wh"] == list(plan.input_wh)
    assert record["clamped"] is False
    assert record["clamp"] is None
    assert len(record["gsd_native_xy_m_per_px"]) == 2
    policy = BEV_POLICY
    car_length_px = math.sqrt(
        policy.reference_area_px2 * policy.reference_length_m / policy.reference_width_m
    )
    assert record["reference_length_px"] == pytest.approx(car_length_px, rel=1e-3)


def test_plan_json_reports_a_clamp() -> None:
    done = run_onboard("plan", "--altitude-m", "2", "--json")
    record = json.loads(done.stdout)
    assert record["clamped"] is True
    assert record["clamp"] == "min_side"
    assert record["scale"] > record["ideal_scale"]


def test_plan_text_names_the_figures_a_user_checks() -> None:
    done = run_onboard("plan", "--altitude-m", "50")
    assert done.returncode == 0, done.stderr
    plan = plan_for_altitude((1280, 720), 50.0, DEFAULTS.camera, BEV_POLICY)
    for needle in (
        "native GSD",
        "target GSD",
        "built-in defaults",
        f"{plan.resized_wh[0]} × {plan.resized_wh[1]} px",
        f"{plan.input_wh[0]} × {plan.input_wh[1]} px, bucket {plan.bucket_px}",
    ):
        assert needle in done.stdout, needle


def test_plan_for_another_frame_size() -> None:
    done = run_onboard("plan", "--altitude-m", "50", "--frame", "640x360", "--json")
    record = json.loads(done.stdout)
    assert record["native_wh"] == [640, 360]
    full = plan_for_altitude((1280, 720), 50.0, DEFAULTS.camera, BEV_POLICY)
    # Half the pixels over the same sensor: twice the GSD, twice the scale.
    assert record["scale"] == pytest.approx(2 * full.scale)


def test_sweep_table_covers_every_altitude_and_lists_the_shapes_to_warm_up() -> None:
    done = run_onboard("plan", "--sweep", "5:120:5", "--config", str(EXAMPLE_CONFIG))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    header = next(i for i, line in enumerate(lines) if line.split()[:1] == ["alt_m"])
    rows = [line.split() for line in lines[header + 1 :] if line.split()[0].isdigit()]
    assert [float(r[0]) for r in rows] == [float(a) for a in range(5, 121, 5)]
    shapes = bucket_shapes((1280, 720), load_config(EXAMPLE_CONFIG).adaptive)
    assert f"Input shapes to build and warm up: {len(shapes)} buckets" in done.stdout
    for width, height in shapes:
        assert f"{width}×{height}" in lines[-1]


def test_sweep_json_has_one_record_per_altitude() -> None:
    done = run_onboard("plan", "--sweep", "10:20:2.5", "--json")
    records = json.loads(done.stdout)
    assert [r["altitude_agl_m"] for r in records] == [10.0, 12.5, 15.0, 17.5, 20.0]
    for record in records:
        plan = plan_for_altitude((1280, 720), record["altitude_agl_m"], DEFAULTS.camera, BEV_POLICY)
        assert record["input_wh"] == list(plan.input_wh)


def test_sweep_steps_do_not_drift() -> None:
    records = json.loads(run_onboard("plan", "--sweep", "1:2:0.1", "--json").stdout)
    assert len(records) == 11
    assert records[-1]["altitude_agl_m"] == pytest.approx(2.0)


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--sweep", "5:120"], "--sweep must be START:STOP:STEP"),
        (["--sweep", "a:b:c"], "--sweep must be START:STOP:STEP"),
        (["--sweep", "0:120:5"], "--sweep START must be > 0 m above ground, got 0"),
        (["--sweep", "50:10:5"], "--sweep STOP must be >= START (50), got 10"),
        (["--sweep", "5:120:0"], "--sweep STEP must be > 0, got 0"),
        (["--sweep", "1:100000:0.001"], "more than 10000"),
        (
            ["--altitude-m", "0"],
            "--altitude-m must be within (0, 500] m above ground ([telemetry] max_agl_m), got 0",
        ),
        (
            ["--altitude-m", "-3"],
            "--altitude-m must be within (0, 500] m above ground ([telemetry] max_agl_m), got -3",
        ),
        (
            ["--altitude-m", "nan"],
            "--altitude-m must be within (0, 500] m above ground ([telemetry] max_agl_m), got nan",
        ),
        (
            ["--altitude-m", "1e300"],
            "--altitude-m must be within (0, 500] m above ground ([telemetry] max_agl_m), "
            "got 1e+300",
        ),
        (
            ["--sweep", "5:1e9:1e8"],
            "--sweep STOP must be within (0, 500] m above ground ([telemetry] max_agl_m), "
            "got 9e+08",
        ),
        # A height so small that the frame's scale underflows (issue 34: a traceback).
        (["--altitude-m", "1e-300"], "no plan at 1e-300 m above ground"),
        (["--sweep", "1e-300:1:1"], "no plan at 1e-300 m above ground"),
        (["--altitude-m", "50", "--frame", "1280"], "--frame must be WIDTHxHEIGHT"),
        (["--altitude-m", "50", "--frame", "0x720"], "--frame must be WIDTHxHEIGHT"),
    ],
)
def test_bad_plan_arguments_get_one_line(args: List[str], fragment: str) -> None:
    line = assert_one_line_error(run_onboard("plan", *args), fragment)
    assert line.startswith("onboard plan: ")


@pytest.mark.parametrize(
    ("command", "args", "fragment"),
    [
        # Each was a traceback or a run that never ended (issue 34).
        ("sim-autopilot", ["--clock-drift-ppm", "nan"], "--clock-drift-ppm must be within"),
        ("sim-autopilot", ["--system-id", "999"], "--system-id must be within [1, 255]"),
        ("sim-autopilot", ["--system-id", "0"], "--system-id must be within [1, 255]"),
        ("sim-autopilot", ["--start-at-s", "1e300"], "--start-at-s must be within [0, "),
        ("sim-autopilot", ["--reboot-at-s", "nan"], "--reboot-at-s must be within [0, "),
        ("sim-autopilot", ["--silence-at-s", "-5"], "--silence-at-s must be within [0, "),
        ("sim", ["--start-at-s", "1e300"], "the survey of seed 0"),
        (
            "sim",
            ["--video-out", "rtsp://127.0.0.1:8554/x"],
            "--video-out 'rtsp://127.0.0.1:8554/x'",
        ),
        ("sim", ["--video-out", "udp://127.0.0.1:0"], "must be udp://HOST:PORT with a port"),
        ("replay", ["--video-out", "udp://:5600", "missing.mcap"], "must be udp://HOST:PORT"),
    ],
)
def test_bad_simulation_arguments_get_one_line(
    command: str, args: List[str], fragment: str
) -> None:
    target = f"udpout:127.0.0.1:{free_udp_port()}"
    extra = ["--mavlink", target] if command == "sim-autopilot" else []
    line = assert_one_line_error(run_onboard(command, *extra, *args), fragment)
    assert line.startswith(f"onboard {command}: ")


def test_config_example_prints_the_documented_file() -> None:
    done = run_onboard("config", "example")
    assert done.returncode == 0
    assert done.stdout == render_example() == EXAMPLE_CONFIG.read_text(encoding="utf-8")


def _on_free_ports(text: str) -> str:
    """``text`` with the default ports (7447, 14550) moved to free ones: `config check`
    binds what the configuration listens on, and other programs here use the defaults."""
    zenoh, mavlink = free_endpoint(), free_udp_port()
    return text.replace("tcp/127.0.0.1:7447", zenoh).replace(
        "udpin:127.0.0.1:14550", f"udpin:127.0.0.1:{mavlink}"
    )


def test_config_check_accepts_the_example(write_toml: WriteToml) -> None:
    example = write_toml(_on_free_ports(EXAMPLE_CONFIG.read_text(encoding="utf-8")))
    done = run_onboard("config", "check", str(example))
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith(f"{example}: valid")
    # A file of the user's own, with a fixed camera, is summarised too.
    path = write_toml(f'{ports_toml()}[camera]\nmount = "fixed"\n')
    done = run_onboard("config", "check", str(path))
    assert "fixed mount" in done.stdout, done.stderr


def ports_toml() -> str:
    """A [telemetry] and [zenoh] section on free ports of this machine."""
    return (
        f'[telemetry]\nconnection = "udpin:127.0.0.1:{free_udp_port()}"\n'
        f'[zenoh]\nlisten = ["{free_endpoint()}"]\n'
    )


def test_config_check_checks_what_run_will_meet(write_toml: WriteToml, tmp_path: Path) -> None:
    import socket

    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        held = holder.getsockname()[1]
        text = (
            f'[telemetry]\nconnection = "udpin:127.0.0.1:{free_udp_port()}"\n'
            f'[zenoh]\nlisten = ["tcp/127.0.0.1:{held}"]\ntls_root_ca = "{tmp_path}/ca.pem"\n'
            f'[experts]\nbev_model = "{EXAMPLE_CONFIG}"\n'
            f'[capture]\nsource = "folder:{tmp_path}/frames"\n'
        )
        path = write_toml(text)
        done = run_onboard("config", "check", str(path))
    assert done.returncode == 2
    assert done.stdout == ""
    assert "Traceback" not in done.stderr
    lines = done.stderr.splitlines()
    assert lines == [
        f"{path}: zenoh.tls_root_ca {tmp_path}/ca.pem: no such file",
        f"{path}: zenoh.listen tcp/127.0.0.1:{held}: port {held} is in use by another process",
        f"{path}: capture.source folder:{tmp_path}/frames: no such folder",
        lines[3],
    ]
    assert lines[3].startswith(f"{path}: {EXAMPLE_CONFIG}: onnxruntime cannot load it")


@pytest.mark.parametrize(
    ("endpoint", "fragment"),
    [
        ("garbage-endpoint", "must be PROTOCOL/ADDRESS"),
        ("tcp/999.1.1.1:7447", "must name an IP address or a host name, not '999.1.1.1'"),
        ("tcp/127.0.0.1:99999", "port within 0-65535"),
        ("foo/127.0.0.1:1", "must use a protocol Zenoh knows"),
        ("tls/127.0.0.1:7447", "needs tls_certificate and tls_private_key"),
    ],
)
def test_zenoh_endpoints_are_checked_before_run_opens_them(
    write_toml: WriteToml, endpoint: str, fragment: str
) -> None:
    path = write_toml(f'[zenoh]\nlisten = ["{endpoint}"]\n')
    assert_one_line_error(run_onboard("config", "check", str(path)), str(path), fragment)


def test_version() -> None:
    done = run_onboard("--version")
    assert done.returncode == 0
    assert done.stdout.strip() == f"onboard-detector {__version__}"


def test_the_console_command_is_installed() -> None:
    # `pip install` put `onboard` beside this interpreter.
    command = Path(sys.executable).parent / "onboard"
    assert command.exists(), command
    done = subprocess.run(
        [str(command), "plan", "--altitude-m", "30", "--json"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["altitude_agl_m"] == 30.0
