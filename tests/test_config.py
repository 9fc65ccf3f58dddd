"""The configuration: the documented example, and one clear line for every bad file."""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path
from typing import List

import pytest

from onboard.config import (
    REFERENCE_HEADING,
    SCHEMA,
    ConfigError,
    default_config,
    load_config,
    render_example,
    render_reference,
)
from onboard.core.resize import plan_for_altitude
from tests.conftest import WriteToml
from tests.helpers import EXAMPLE_CONFIG, ROOT, assert_one_line_error, run_onboard


def test_the_example_documents_every_key_of_the_schema() -> None:
    # The committed file is what `onboard config example` prints; regenerate it
    # with `onboard config example > deploy/onboard.example.toml`.
    assert EXAMPLE_CONFIG.read_text(encoding="utf-8") == render_example()
    text = EXAMPLE_CONFIG.read_text(encoding="utf-8")
    for section in SCHEMA:
        assert f"[{section.name}]" in text
        for key in section.keys:
            assert f"{key.name} = " in text, key.name
            if key.unit:
                assert f"[{key.unit}]" in text


def test_the_example_loads_to_the_defaults() -> None:
    assert load_config(EXAMPLE_CONFIG) == default_config()


def test_an_empty_file_is_the_defaults(write_toml: WriteToml) -> None:
    assert load_config(write_toml("")) == default_config()


def test_keys_left_out_keep_their_defaults(write_toml: WriteToml) -> None:
    text = "[camera]\nfocal_length_mm = 8.8\n[adaptive]\nbuckets_px = []\n"
    config = load_config(write_toml(text))
    defaults = default_config()
    assert config.camera.focal_length_mm == 8.8
    assert config.camera.sensor_width_mm == defaults.camera.sensor_width_mm
    assert config.adaptive.buckets_px == ()
    assert config.adaptive.stride_px == defaults.adaptive.stride_px


def test_values_take_their_python_types(write_toml: WriteToml) -> None:
    config = load_config(
        write_toml(
            "[camera]\nfocal_length_mm = 8\nprincipal_point_px = [640, 361.5]\n"
            'mount = "fixed"\nfixed_pitch_deg = -45\n'
            "distortion = [0.1, -0.05, 0, 0]\n"
        )
    )
    assert isinstance(config.camera.focal_length_mm, float)
    assert config.camera.principal_point_px == (640.0, 361.5)
    assert config.camera.mount == "fixed"
    assert config.camera.fixed_pitch_deg == -45.0
    assert config.camera.distortion == (0.1, -0.05, 0.0, 0.0)
    # A loaded configuration drives the core as it is.
    assert plan_for_altitude((1280, 720), 30.0, config.camera, config.adaptive).input_wh


def test_schema_and_value_types_name_the_same_keys() -> None:
    for section in SCHEMA:
        assert [k.name for k in section.keys] == [f.name for f in fields(section.type)]


BAD_FILES = [
    pytest.param(
        "[detector]\nclass_score_thresholds = { person = 1.5 }\n",
        "onboard.toml: detector.class_score_thresholds person must be within [0, 1], "
        "got { person = 1.5 }",
        id="class-threshold-range",
    ),
    pytest.param(
        '[detector]\nclass_score_thresholds = { person = "high" }\n',
        "onboard.toml: detector.class_score_thresholds must be a table of finite numbers",
        id="class-threshold-type",
    ),
    pytest.param(
        "[experts]\nbev_max_off_nadir_deg = 95\n",
        "onboard.toml: experts.bev_max_off_nadir_deg must be within [0, 90], got 95",
        id="expert-threshold",
    ),
    pytest.param(
        "[experts]\nbev_modle = 'x.onnx'\n",
        "onboard.toml: unknown key experts.bev_modle (did you mean experts.bev_model?)",
        id="expert-typo",
    ),
    pytest.param(
        "[camera]\nfocal_length_mm = -4\n",
        "onboard.toml: camera.focal_length_mm must be > 0, got -4",
        id="out-of-range",
    ),
    pytest.param(
        '[camera]\nfocal_length_mm = "4.5"\n',
        'onboard.toml: camera.focal_length_mm must be a number, got "4.5" (a string)',
        id="string-for-number",
    ),
    pytest.param(
        "[camera]\nimage_width_px = 1280.0\n",
        "onboard.toml: camera.image_width_px must be an integer, got 1280.0 (float)",
        id="float-for-integer",
    ),
    pytest.param(
        "[adaptive]\nstride_px = true\n",
        "onboard.toml: adaptive.stride_px must be an integer, got true (a boolean)",
        id="boolean-for-integer",
    ),
    pytest.param(
        "[camera]\nsensor_width_mm = nan\n",
        "onboard.toml: camera.sensor_width_mm must be a finite number, got nan",
        id="nan",
    ),
    pytest.param(
        '[camera]\nmount = "gimball"\n',
        'onboard.toml: camera.mount must be one of "gimbal", "fixed", got "gimball"',
        id="bad-choice",
    ),
    pytest.param(
        "[camera]\nfixed_pitch_deg = -120\n",
        "onboard.toml: camera.fixed_pitch_deg must be within [-90, 90], got -120",
        id="angle-range",
    ),
    pytest.param(
        "[camera]\nprincipal_point_px = [640]\n",
        "onboard.toml: camera.principal_point_px must have 2 values, got [640]",
        id="list-length",
    ),
    pytest.param(
        '[camera]\ndistortion = [0.1, "x"]\n',
        'onboard.toml: camera.distortion must be a list of numbers, got [0.1, "x"] (a list)',
        id="list-element-type",
    ),
    pytest.param(
        "[adaptive]\nbuckets_px = [256, 128, 1536]\n",
        "onboard.toml: adaptive.buckets_px must be strictly increasing, got [256, 128, 1536]",
        id="buckets-order",
    ),
    pytest.param(
        "[camera]\nfocal_lenght_mm = 4.5\n",
        "onboard.toml: unknown key camera.focal_lenght_mm (did you mean camera.focal_length_mm?)",
        id="unknown-key-close",
    ),
    pytest.param(
        "[camera]\nzoom = 2\n",
        "onboard.toml: unknown key camera.zoom",
        id="unknown-key",
    ),
    pytest.param(
        "[camrea]\nfocal_length_mm = 4.5\n",
        "onboard.toml: unknown section [camrea] (did you mean camera?)",
        id="unknown-section",
    ),
    pytest.param(
        "camera = 5\n",
        "onboard.toml: camera must be a table, got 5 (int)",
        id="section-not-a-table",
    ),
    pytest.param(
        "[camera]\nsensor_height_mm = 4.55\n",
        "onboard.toml: camera.sensor_height_mm gives 6.32 µm pixels vertically but "
        "sensor_width_mm gives 4.82 µm horizontally",
        id="full-sensor-height-with-a-16-9-image",
    ),
    pytest.param(
        "[camera]\nprincipal_point_px = [2000, 360]\n",
        "onboard.toml: camera.principal_point_px must lie inside the 1280×720 image",
        id="principal-point-outside",
    ),
    pytest.param(
        "[adaptive]\nmin_input_side_px = 60\n",
        "onboard.toml: adaptive.min_input_side_px must be a multiple of stride_px (8), got 60",
        id="min-side-stride",
    ),
    pytest.param(
        "[adaptive]\nmin_input_side_px = 2048\n",
        "onboard.toml: adaptive.min_input_side_px must be <= max_input_side_px (1536), got 2048",
        id="min-above-max",
    ),
    pytest.param(
        "[adaptive]\nbuckets_px = [128, 260, 1536]\n",
        "onboard.toml: adaptive.buckets_px must be multiples of stride_px (8), got 260",
        id="bucket-stride",
    ),
    pytest.param(
        "[adaptive]\nbuckets_px = [128, 1024]\n",
        "onboard.toml: adaptive.buckets_px must end at max_input_side_px (1536), got [128, 1024]",
        id="buckets-short-of-max",
    ),
    pytest.param(
        '[recorder]\ndirectory = "../../etc"\n',
        "onboard.toml: recorder.directory must be absolute or stay below the working "
        "directory (no '..'), got \"../../etc\"",
        id="recorder-climbs-out",
    ),
    pytest.param(
        "[telemetry]\nmin_amsl_m = 20000\n",
        "onboard.toml: telemetry.min_amsl_m must be below max_amsl_m (10000), got 20000",
        id="amsl-envelope-upside-down",
    ),
    pytest.param(
        "[adaptive]\nmax_upscale = 0.5\n",
        "onboard.toml: adaptive.max_upscale must be >= 1, got 0.5",
        id="upscale-below-one",
    ),
    # Accepted before, and nothing could fly them (issue 34).
    pytest.param(
        "[telemetry]\nmax_agl_m = 1e300\n",
        "onboard.toml: telemetry.max_agl_m must be within [0, 10000]",
        id="agl-envelope-1e300",
    ),
    pytest.param(
        "[telemetry]\nhistory_s = 1e308\n",
        "onboard.toml: telemetry.history_s must be within [0, 600]",
        id="history-1e308",
    ),
    pytest.param(
        "[adaptive]\nmax_input_side_px = 1000000000\n",
        "onboard.toml: adaptive.max_input_side_px must be within [8, 8192]",
        id="input-side-1e9",
    ),
    pytest.param(
        "[camera]\ndistortion = [1e30, 0, 0, 0]\n",
        "onboard.toml: camera.distortion values must be within [-100, 100], got [1e+30, 0, 0, 0]",
        id="distortion-1e30",
    ),
    pytest.param(
        f'[zenoh]\nvehicle_id = "{"a" * 900_000}"\n',
        "onboard.toml: zenoh.vehicle_id must be at most 4096 characters a string",
        id="vehicle-id-900-kb",
    ),
    pytest.param(
        f'[zenoh]\nvehicle_id = "{"uav-" * 17}"\n',
        "onboard.toml: zenoh.vehicle_id must be at most 64 long",
        id="vehicle-id-too-long",
    ),
    pytest.param(
        '[telemetry]\nconnection = "garbage"\n',
        "onboard.toml: telemetry.connection must be udpin:HOST:PORT",
        id="connection-garbage",
    ),
    pytest.param(
        '[telemetry]\nconnection = "udpin:127.0.0.1:99999"\n',
        "onboard.toml: telemetry.connection must be udpin:HOST:PORT, udpout:HOST:PORT, "
        "tcp:HOST:PORT or a serial device with its baud rate such as /dev/ttyTHS0,921600: "
        "no port within 1-65535",
        id="connection-port-99999",
    ),
    pytest.param(
        "[mavlink_camera]\ncomponent_id = 99\n",
        "onboard.toml: mavlink_camera.component_id must be 0 or within [100, 105], got 99",
        id="camera-component",
    ),
    pytest.param(
        '[mavlink_camera]\nmodel = "' + "é" * 17 + '"\n',
        "onboard.toml: mavlink_camera.model must be at most 32 bytes in UTF-8",
        id="camera-model-bytes",
    ),
    pytest.param(
        '[mavlink_camera]\nstream = "rtsp"\n',
        'onboard.toml: mavlink_camera.stream_uri is needed for stream "rtsp"',
        id="camera-stream-without-uri",
    ),
    pytest.param(
        '[mavlink_camera]\nstream = "rtp-udp"\nstream_uri = "udp://0.0.0.0:5600"\n',
        "onboard.toml: mavlink_camera.stream_uri must be the UDP port for stream 'rtp-udp', "
        "got 'udp://0.0.0.0:5600'",
        id="camera-udp-stream-not-a-port",
    ),
    pytest.param(
        '[mavlink_camera]\nstream = "rtsp"\nstream_uri = "http://cam/live"\n',
        "onboard.toml: mavlink_camera.stream_uri must be a rtsp:// URL for stream 'rtsp'",
        id="camera-rtsp-stream-not-rtsp",
    ),
    pytest.param(
        '[mavlink_camera]\nstream_uri = "rtsp://cam/live"\n',
        'onboard.toml: mavlink_camera.stream_uri is set, but stream is "none"',
        id="camera-uri-without-stream",
    ),
    pytest.param(
        '[video_out]\nurl = "rtsp://127.0.0.1:8554/live"\n',
        "onboard.toml: video_out.url must be udp://HOST:PORT with a port within 1-65535, "
        'such as udp://127.0.0.1:5600, got "rtsp://127.0.0.1:8554/live"',
        id="video-url-not-udp",
    ),
    pytest.param(
        '[video_out]\nurl = "udp://127.0.0.1:99999"\n',
        "onboard.toml: video_out.url must be udp://HOST:PORT with a port within 1-65535, "
        'such as udp://127.0.0.1:5600, got "udp://127.0.0.1:99999"',
        id="video-url-port",
    ),
    pytest.param(
        "[video_out]\nwidth_px = 1279\n",
        "onboard.toml: video_out.width_px must be even (H.264 encodes 4:2:0 pictures), got 1279",
        id="video-odd-width",
    ),
    pytest.param(
        '[video_out]\nencoder = "nvenc"\n',
        'onboard.toml: video_out.encoder must be one of "x264", "jetson", got "nvenc"',
        id="video-encoder",
    ),
    pytest.param(
        '[detector]\nprecision = "int4"\n',
        'onboard.toml: detector.precision must be one of "fp32", "int8", got "int4"',
        id="detector-precision",
    ),
]


@pytest.mark.parametrize(("text", "message"), BAD_FILES)
def test_bad_values_name_file_key_and_value(write_toml: WriteToml, text: str, message: str) -> None:
    path = write_toml(text)
    with pytest.raises(ConfigError) as caught:
        load_config(path)
    line = str(caught.value)
    assert "\n" not in line
    assert line.startswith(f"{path}: ")
    assert line.replace(str(path), "onboard.toml").startswith(message)


def test_toml_syntax_errors_say_where(write_toml: WriteToml) -> None:
    path = write_toml("[camera]\nfocal_length_mm = 4.5\nimage_width_px 1280\n")
    with pytest.raises(ConfigError, match=r"TOML syntax error: .*line 3") as caught:
        load_config(path)
    assert str(caught.value).startswith(f"{path}: ")


def test_a_duplicate_key_is_a_syntax_error(write_toml: WriteToml) -> None:
    with pytest.raises(ConfigError, match=r"TOML syntax error: .*line 3"):
        load_config(write_toml("[camera]\nfocal_length_mm = 4.5\nfocal_length_mm = 8\n"))


def test_a_missing_file(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.toml"
    with pytest.raises(ConfigError, match=r"nowhere\.toml: no such file$"):
        load_config(missing)


def test_a_directory(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="is a directory"):
        load_config(tmp_path)


def test_binary_garbage(write_toml: WriteToml) -> None:
    with pytest.raises(ConfigError, match=r"not UTF-8 text \(byte 9\)"):
        load_config(write_toml(b"[camera]\n\xff\xfe"))


def test_hostile_files_are_refused_before_they_are_parsed(write_toml: WriteToml) -> None:
    # /dev/zero hung `config check` at 7.6 GB of RSS in 8 s; 5,000 nested arrays raised a
    # RecursionError with 3,002 lines of traceback.
    with pytest.raises(ConfigError, match="/dev/zero: not a regular file"):
        load_config("/dev/zero")
    with pytest.raises(ConfigError, match="more than config files may hold"):
        load_config(write_toml(b"# " + b"x" * (1024 * 1024) + b"\n"))
    for depth in (20, 5000):
        nested = b"[camera]\ndistortion = " + b"[" * depth + b"]" * depth + b"\n"
        with pytest.raises(ConfigError, match="nested deeper than 16 levels"):
            load_config(write_toml(nested))


# The same failures through the command a user runs: one line, status 2, no traceback.
CLI_CASES = [
    pytest.param("missing", "no such file", id="missing-file"),
    pytest.param("[camera\n", "TOML syntax error", id="syntax"),
    pytest.param('[camera]\nimage_width_px = "wide"\n', "must be an integer", id="wrong-type"),
    pytest.param("[camera]\nfocal_length_mm = -4\n", "must be > 0, got -4", id="out-of-range"),
    pytest.param("[adaptive]\nstrides_px = 8\n", "did you mean adaptive.stride_px?", id="unknown"),
]


@pytest.mark.parametrize(("text", "fragment"), CLI_CASES)
@pytest.mark.parametrize("command", [["plan", "--altitude-m", "50"], ["config", "check"]])
def test_the_command_line_prints_one_line_and_exits_2(
    write_toml: WriteToml, text: str, fragment: str, command: List[str]
) -> None:
    path = write_toml(text)
    if text == "missing":
        path.unlink()
    where = [str(path)] if command[0] == "config" else ["--config", str(path)]
    args = [*command, *where]
    line = assert_one_line_error(run_onboard(*args), fragment)
    assert line.startswith(f"{path}: ")


def test_per_class_thresholds_are_an_inline_table(write_toml: WriteToml) -> None:
    config = load_config(
        write_toml("[detector]\nclass_score_thresholds = { person = 0.2, car = 0.45 }\n")
    )
    assert config.detector.class_score_thresholds == (("person", 0.2), ("car", 0.45))


def test_the_manual_lists_every_key_as_declared() -> None:
    # Regenerate with `onboard config reference` (the page's part from REFERENCE_HEADING on).
    page = (ROOT / "docs" / "configuration.md").read_text(encoding="utf-8")
    assert REFERENCE_HEADING in page
    assert page[page.index(REFERENCE_HEADING) :] == render_reference()
    for section in SCHEMA:
        assert f"### `[{section.name}]`" in page
        for key in section.keys:
            assert f"| `{key.name}` |" in page


def test_one_parser_reads_a_listen_address_for_the_settings_and_config_check() -> None:
    from onboard.settings import host_port

    assert host_port("127.0.0.1:7448") == ("127.0.0.1", 7448)
    assert host_port("[::1]:7448?iface=lo#meta") == ("::1", 7448)
    assert host_port(":14551") == ("", 14551)  # udpin:0.0.0.0 spelled short
    for bad in ("127.0.0.1", "127.0.0.1:port", "127.0.0.1:70000", "[::1]"):
        with pytest.raises(ValueError, match="no port"):
            host_port(bad)
