"""The configuration: one TOML file → frozen dataclasses, validated.

Every key is declared once, as a field of its section's dataclass in
:mod:`onboard.sections` (its annotation the type; :func:`onboard.settings.setting`
its default, unit, documentation and checks); the sections are the fields of
:class:`Config`. The loader, the error messages and the documented example
(``onboard config example`` → ``deploy/onboard.example.toml``) all come from
there. Errors are one line that names the file, the key and what
is wrong, e.g. ``onboard.toml: camera.focal_length_mm must be > 0, got -4``.
Unknown keys are errors too, with a "did you mean" when a known key is close.
"""

from __future__ import annotations

import difflib
import math
import sys
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Type, Union

from onboard.core.resize import frame_problem
from onboard.errors import OnboardError
from onboard.files import LIMITS, FileRefused, read_bounded
from onboard.sections import (
    AdaptiveConfig,
    CameraConfig,
    CaptureConfig,
    CotConfig,
    DetectorConfig,
    ExpertsConfig,
    GeorefConfig,
    MavlinkCameraConfig,
    RecorderConfig,
    RouterConfig,
    ServiceConfig,
    TargetsConfig,
    TelemetryConfig,
    TrackerConfig,
    VideoOutConfig,
    ZenohConfig,
)
from onboard.settings import METADATA_KEY, Check, Setting

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on the Python 3.8 run
    import tomli as tomllib

#: What this module offers: the loaded configuration, its loaders and renderers, and the
#: sections it is made of (declared in onboard.sections, re-exported here).
__all__ = [
    "REFERENCE_HEADING",
    "SCHEMA",
    "AdaptiveConfig",
    "CameraConfig",
    "CaptureConfig",
    "Config",
    "ConfigError",
    "CotConfig",
    "DetectorConfig",
    "ExpertsConfig",
    "GeorefConfig",
    "MavlinkCameraConfig",
    "RecorderConfig",
    "RouterConfig",
    "ServiceConfig",
    "TargetsConfig",
    "TelemetryConfig",
    "TrackerConfig",
    "VideoOutConfig",
    "ZenohConfig",
    "config_from_mapping",
    "default_config",
    "load_config",
    "render_example",
    "render_reference",
]

#: Two pixel pitches this far apart mean the sensor size does not match the image.
PIXEL_ASPECT_TOLERANCE = 0.03


class ConfigError(OnboardError):
    """A configuration that cannot be used; its message is the one line to print."""


@dataclass(frozen=True)
class Config:
    """The whole validated configuration."""

    camera: CameraConfig
    adaptive: AdaptiveConfig
    telemetry: TelemetryConfig
    detector: DetectorConfig
    experts: ExpertsConfig
    zenoh: ZenohConfig
    capture: CaptureConfig
    georef: GeorefConfig
    service: ServiceConfig
    recorder: RecorderConfig
    tracker: TrackerConfig
    targets: TargetsConfig
    mavlink_camera: MavlinkCameraConfig
    cot: CotConfig
    video_out: VideoOutConfig
    router: RouterConfig


#: Each section's dataclass, by the Config field that holds it.
_SECTION_TYPES: Dict[str, Type[Any]] = {
    "camera": CameraConfig,
    "adaptive": AdaptiveConfig,
    "telemetry": TelemetryConfig,
    "detector": DetectorConfig,
    "experts": ExpertsConfig,
    "zenoh": ZenohConfig,
    "capture": CaptureConfig,
    "georef": GeorefConfig,
    "service": ServiceConfig,
    "recorder": RecorderConfig,
    "tracker": TrackerConfig,
    "targets": TargetsConfig,
    "mavlink_camera": MavlinkCameraConfig,
    "cot": CotConfig,
    "video_out": VideoOutConfig,
    "router": RouterConfig,
}


# ---------------------------------------------------------------------------
# The schema
# ---------------------------------------------------------------------------


def _zenoh_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    if bool(values["tls_certificate"]) != bool(values["tls_private_key"]):
        return ("tls_private_key", "and tls_certificate must be given together")
    if bool(values["username"]) != bool(values["password"]):
        return ("password", "and username must be given together")
    listens = values["mode"] == "peer" and values["listen"]  # a client listens nowhere
    if values["username"] and listens and not values["usrpwd_dictionary"]:
        return (
            "usrpwd_dictionary",
            "is needed when the node listens with username and password: without the "
            "user:password file every peer that connects is refused",
        )
    if values["tls_mutual"] and not values["tls_root_ca"]:
        return ("tls_mutual", "needs tls_root_ca, the CA whose certificates are let in")
    for name in ("listen", "connect"):
        secure = [e for e in values[name] if e.split("/", 1)[0] in ("tls", "quic")]
        if secure and name == "listen" and not values["tls_certificate"]:
            return ("listen", f"{secure[0]} needs tls_certificate and tls_private_key")
        if secure and name == "connect" and not values["tls_root_ca"]:
            return ("connect", f"{secure[0]} needs tls_root_ca (the CA that signed the peer)")
    return None


def _router_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    # Whether the roles name anyone is the router's check (onboard router): a vehicle's
    # file need not configure one.
    both = sorted(set(values["vehicles"]) & set(values["ground_stations"]))
    if both:
        return ("ground_stations", f"and vehicles both name {both[0]!r}: one role a user")
    if bool(values["tls_certificate"]) != bool(values["tls_private_key"]):
        return ("tls_private_key", "and tls_certificate must be given together")
    if values["tls_mutual"] and not values["tls_root_ca"]:
        return ("tls_mutual", "needs tls_root_ca, the CA whose certificates are let in")
    secure = [e for e in values["listen"] if e.split("/", 1)[0] in ("tls", "quic")]
    if secure and not values["tls_certificate"]:
        return ("listen", f"{secure[0]} needs tls_certificate and tls_private_key")
    return None


def _telemetry_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    if values["min_amsl_m"] >= values["max_amsl_m"]:
        return (
            "min_amsl_m",
            f"must be below max_amsl_m ({values['max_amsl_m']:g}), got {values['min_amsl_m']:g}",
        )
    return None


def _mavlink_camera_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    stream, uri = values["stream"], values["stream_uri"]
    if stream == "none":
        return ("stream_uri", 'is set, but stream is "none"') if uri else None
    if not uri:
        return ("stream_uri", f'is needed for stream "{stream}"')
    if stream in ("rtp-udp", "mpegts-udp"):
        if not (uri.isascii() and uri.isdigit() and 1 <= int(uri) <= 65535):
            return ("stream_uri", f"must be the UDP port for stream {stream!r}, got {uri!r}")
        return None
    scheme = "rtsp://" if stream == "rtsp" else "tcp://"
    if not uri.startswith(scheme) or len(uri) == len(scheme) or any(c.isspace() for c in uri):
        return ("stream_uri", f"must be a {scheme} URL for stream {stream!r}, got {uri!r}")
    return None


def _video_out_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    # H.264's 4:2:0 pictures are whole 2 x 2 blocks: an odd side cannot be encoded.
    for key in ("width_px", "height_px"):
        if values[key] % 2:
            return key, f"must be even (H.264 encodes 4:2:0 pictures), got {values[key]}"
    return None


def _capture_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    if values["reopen_max_s"] < values["reopen_initial_s"]:
        return "reopen_max_s", (
            f"must be >= reopen_initial_s ({values['reopen_initial_s']:g}), "
            f"got {values['reopen_max_s']:g}"
        )
    return None


#: Type names as the errors and the example say them.
KINDS = (
    "number",
    "integer",
    "string",
    "boolean",
    "number list",
    "integer list",
    "string list",
    "number table",
    "string table",
)


#: A field's annotation (as written in onboard.sections) → the kind of its TOML value.
KIND_OF_ANNOTATION = {
    "float": "number",
    "int": "integer",
    "str": "string",
    "bool": "boolean",
    "Tuple[float, ...]": "number list",
    "Optional[Tuple[float, float]]": "number list",
    "Tuple[int, ...]": "integer list",
    "Tuple[str, ...]": "string list",
    "Tuple[Tuple[str, float], ...]": "number table",
    "Tuple[Tuple[str, str], ...]": "string table",
}


@dataclass(frozen=True)
class Key:
    """One configuration key, as its field declares it."""

    name: str
    kind: str  # one of KINDS
    unit: str  # "" for none
    doc: str
    #: The default; None means optional and unset (the doc says what that means).
    default: Any
    checks: Tuple[Check, ...] = ()
    #: For an optional key, a value to show (commented out) in the example.
    example: Any = None


#: Checks across the keys of a section: (key, message) for the first problem.
CrossCheck = Callable[[Mapping[str, Any]], Optional[Tuple[str, str]]]


@dataclass(frozen=True)
class Section:
    """One TOML table, loaded into one dataclass whose fields are its keys."""

    name: str
    doc: str
    type: Type[Any]
    keys: Tuple[Key, ...]
    cross_checks: Tuple[CrossCheck, ...] = ()


def _section(name: str, section_type: Type[Any], *cross_checks: CrossCheck) -> Section:
    doc = " ".join((section_type.__doc__ or "").split())
    keys = []
    for field in fields(section_type):
        declared: Setting = field.metadata[METADATA_KEY]
        annotation = field.type if isinstance(field.type, str) else field.type.__name__
        kind = KIND_OF_ANNOTATION[annotation]
        keys.append(
            Key(
                field.name,
                kind,
                declared.unit,
                declared.doc,
                field.default,
                declared.checks,
                declared.example,
            )
        )
    return Section(name, doc, section_type, tuple(keys), cross_checks)


def _camera_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    width_px, height_px = values["image_width_px"], values["image_height_px"]
    problem = frame_problem((width_px, height_px))
    if problem is not None:
        return ("image_height_px", f"with image_width_px {width_px}: {problem}")
    pitch_x_um = 1000.0 * values["sensor_width_mm"] / width_px
    pitch_y_um = 1000.0 * values["sensor_height_mm"] / height_px
    if abs(pitch_x_um - pitch_y_um) > PIXEL_ASPECT_TOLERANCE * max(pitch_x_um, pitch_y_um):
        return (
            "sensor_height_mm",
            f"gives {pitch_y_um:.3g} µm pixels vertically but sensor_width_mm gives "
            f"{pitch_x_um:.3g} µm horizontally: the sensor size must be that of the area "
            f"the {width_px}×{height_px} image covers (a 16:9 mode crops a 4:3 sensor), "
            f"got {_toml(values['sensor_height_mm'])}",
        )
    principal = values["principal_point_px"]
    if principal is not None and not (
        0.0 <= principal[0] <= width_px and 0.0 <= principal[1] <= height_px
    ):
        return (
            "principal_point_px",
            f"must lie inside the {width_px}×{height_px} image, got {_toml(principal)}",
        )
    return None


def _tracker_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    if values["confirm_hits"] > values["confirm_window"]:
        return (
            "confirm_hits",
            f"must be at most confirm_window ({values['confirm_window']}), "
            f"got {values['confirm_hits']}",
        )
    return None


def _adaptive_cross_checks(values: Mapping[str, Any]) -> Optional[Tuple[str, str]]:
    stride = values["stride_px"]
    low, high = values["min_input_side_px"], values["max_input_side_px"]
    for key in ("min_input_side_px", "max_input_side_px"):
        if values[key] % stride:
            return key, f"must be a multiple of stride_px ({stride}), got {values[key]}"
    if low > high:
        return "min_input_side_px", f"must be <= max_input_side_px ({high}), got {low}"
    buckets = values["buckets_px"]
    if buckets:
        odd = [b for b in buckets if b % stride]
        if odd:
            return "buckets_px", f"must be multiples of stride_px ({stride}), got {odd[0]}"
        if buckets[0] < low:
            return "buckets_px", f"must be >= min_input_side_px ({low}), got {buckets[0]}"
        if buckets[-1] != high:
            # Every frame must fit a bucket, and none may exceed the maximum side.
            return (
                "buckets_px",
                f"must end at max_input_side_px ({high}), got {_toml(list(buckets))}",
            )
    return None


#: Cross-key checks by section; everything else about a key is in its declaration.
_CROSS_CHECKS: Dict[str, Tuple[CrossCheck, ...]] = {
    "camera": (_camera_cross_checks,),
    "adaptive": (_adaptive_cross_checks,),
    "zenoh": (_zenoh_cross_checks,),
    "router": (_router_cross_checks,),
    "capture": (_capture_cross_checks,),
    "telemetry": (_telemetry_cross_checks,),
    "tracker": (_tracker_cross_checks,),
    "mavlink_camera": (_mavlink_camera_cross_checks,),
    "video_out": (_video_out_cross_checks,),
}

#: The sections in file order: the fields of Config.
SCHEMA: Tuple[Section, ...] = tuple(
    _section(f.name, _SECTION_TYPES[f.name], *_CROSS_CHECKS.get(f.name, ())) for f in fields(Config)
)


# ---------------------------------------------------------------------------
# Values and their errors
# ---------------------------------------------------------------------------


def _toml(value: Any) -> str:
    """A value as it would be written in TOML, for error messages and the example."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return (
            "{ " + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + " }"
            if value
            else "{}"
        )
    return str(value)


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _is_integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _describe(value: Any) -> str:
    names = {bool: "a boolean", str: "a string", list: "a list", dict: "a table"}
    kind = next((n for t, n in names.items() if isinstance(value, t)), type(value).__name__)
    return f"{_toml(value)} ({kind})"


#: The longest string a key may hold (a path: Linux's PATH_MAX), and the most items of a
#: list or table: a 900 KB vehicle_id was accepted.
MAX_STRING_CHARS = 4096
MAX_ITEMS = 1024


def _too_long(value: Any) -> Optional[str]:
    """Why a string, list or table is too long for any key, or None."""
    items = list(value.values()) if isinstance(value, dict) else value
    if isinstance(items, list):
        if len(items) > MAX_ITEMS:
            return f"must hold at most {MAX_ITEMS} items, got {len(items)}"
        strings = [
            v for v in [*items, *(value if isinstance(value, dict) else [])] if isinstance(v, str)
        ]
    else:
        strings = [items] if isinstance(items, str) else []
    if any(len(v) > MAX_STRING_CHARS for v in strings):
        return f"must be at most {MAX_STRING_CHARS} characters a string"
    return None


def _convert(key: Key, value: Any) -> Tuple[Any, Optional[str]]:
    """The value in its Python form, or the problem with it."""
    if key.kind == "number":
        if not _is_number(value):
            return None, f"must be a number, got {_describe(value)}"
        if not math.isfinite(value):
            return None, f"must be a finite number, got {_toml(value)}"
        return float(value), None
    if key.kind == "integer":
        if not _is_integer(value):
            return None, f"must be an integer, got {_describe(value)}"
        return value, None
    too_long = _too_long(value)
    if too_long is not None:
        return None, too_long
    if key.kind == "string":
        if not isinstance(value, str):
            return None, f"must be a string, got {_describe(value)}"
        return value, None
    if key.kind == "boolean":
        if not isinstance(value, bool):
            return None, f"must be true or false, got {_describe(value)}"
        return value, None
    if key.kind == "number table":
        if not isinstance(value, dict) or not all(
            _is_number(v) and math.isfinite(v) for v in value.values()
        ):
            return None, f"must be a table of finite numbers, got {_describe(value)}"
        return tuple((str(k), float(v)) for k, v in value.items()), None
    if key.kind == "string table":
        if not isinstance(value, dict) or not all(isinstance(v, str) for v in value.values()):
            return None, f"must be a table of strings, got {_describe(value)}"
        return tuple((str(k), v) for k, v in value.items()), None
    if key.kind == "string list":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            return None, f"must be a list of strings, got {_describe(value)}"
        return tuple(value), None
    element_ok, element = (
        (_is_integer, "integers") if key.kind == "integer list" else (_is_number, "numbers")
    )
    if not isinstance(value, list) or not all(element_ok(v) for v in value):
        return None, f"must be a list of {element}, got {_describe(value)}"
    if not all(math.isfinite(v) for v in value):
        return None, f"must be a list of finite numbers, got {_toml(value)}"
    if key.kind == "number list":
        return tuple(float(v) for v in value), None
    return tuple(value), None


def _suggestion(name: str, known: Sequence[str], prefix: str = "") -> str:
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    return f" (did you mean {prefix}{close[0]}?)" if close else ""


def _load_section(section: Section, table: Any, source: str) -> Any:
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: {section.name} must be a table, got {_describe(table)}")
    known = [key.name for key in section.keys]
    for name in table:
        if name not in known:
            raise ConfigError(
                f"{source}: unknown key {section.name}.{name}"
                f"{_suggestion(name, known, section.name + '.')}"
            )
    values: Dict[str, Any] = {}
    for key in section.keys:
        where = f"{source}: {section.name}.{key.name}"
        if key.name not in table:
            values[key.name] = key.default  # declared in the field's own type
            continue
        raw = table[key.name]
        value, problem = _convert(key, raw)
        if problem is None:
            problem = next((p for p in (c(value) for c in key.checks) if p is not None), None)
            if problem is not None:
                problem = f"{problem}, got {_toml(raw)}"
        if problem is not None:
            raise ConfigError(f"{where} {problem}")
        values[key.name] = value
    for cross_check in section.cross_checks:
        found = cross_check(values)
        if found is not None:
            key_name, problem = found
            raise ConfigError(f"{source}: {section.name}.{key_name} {problem}")
    return section.type(**values)


def config_from_mapping(data: Mapping[str, Any], source: str = "<defaults>") -> Config:
    """Validate parsed TOML; ``source`` names the file in the errors."""
    sections = {section.name: section for section in SCHEMA}
    for name in data:
        if name not in sections:
            raise ConfigError(
                f"{source}: unknown section [{name}]{_suggestion(name, list(sections))}"
            )
    loaded = {
        section.name: _load_section(section, data.get(section.name, {}), source)
        for section in SCHEMA
    }
    return Config(**loaded)


def default_config() -> Config:
    """The configuration of an empty file: every default of the schema."""
    return config_from_mapping({})


def load_config(path: Union[str, Path]) -> Config:
    """Read, parse and validate one TOML file; every failure is a ConfigError."""
    source = str(path)
    try:  # /dev/zero, a FIFO, a terminal: reading it hangs or never ends
        raw = read_bounded(source, "config", "")
    except FileRefused as error:
        raise ConfigError(str(error)) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as error:
        raise ConfigError(f"{source}: not UTF-8 text (byte {error.start})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(f"{source}: TOML syntax error: {error}") from None
    except RecursionError:
        raise ConfigError(f"{source}: nested deeper than {MAX_CONFIG_NESTING} levels") from None
    if _nesting(data) > MAX_CONFIG_NESTING:
        raise ConfigError(f"{source}: nested deeper than {MAX_CONFIG_NESTING} levels")
    return config_from_mapping(data, source)


#: A configuration is a few KiB; anything this large is not one.
MAX_CONFIG_BYTES = LIMITS["config"]
#: Sections hold values and lists of lists at most (class_map): 3 levels. Deep nesting
#: is an attack on the parser (5,000 levels: a RecursionError and 3,000 lines of trace).
MAX_CONFIG_NESTING = 16


def _nesting(data: Any) -> int:
    """The deepest level of tables and arrays in ``data``, counted without recursion."""
    deepest, pending = 0, [(data, 1)]
    while pending:
        value, depth = pending.pop()
        deepest = max(deepest, depth)
        if depth > MAX_CONFIG_NESTING:
            break
        children = value.values() if isinstance(value, dict) else value
        if isinstance(value, (dict, list)):
            pending.extend((child, depth + 1) for child in children)
    return deepest


# ---------------------------------------------------------------------------
# The documented example
# ---------------------------------------------------------------------------


def _wrap(text: str, width: int = 78) -> List[str]:
    lines: List[str] = []
    line = "#"
    for word in text.split():
        if len(line) + 1 + len(word) > width:
            lines.append(line)
            line = "#"
        line += " " + word
    lines.append(line)
    return lines


def _example_value(key: Key) -> str:
    if key.kind in ("number table", "string table"):
        return _toml(dict(key.default))
    return _toml(key.default)


def render_example() -> str:
    """A TOML file with every key at its default, each with its unit and meaning."""
    out = [
        "# onboard-detector configuration: every key, its unit and its default.",
        "#",
        "# Generated by `onboard config example` from the declarations in onboard/sections.py;",
        "# a test keeps this file and them equal. Every key may be left out, and",
        "# then takes the default shown here. Unknown keys are errors.",
    ]
    for section in SCHEMA:
        out += ["", *_wrap(section.doc), f"[{section.name}]"]
        for key in section.keys:
            unit = f"[{key.unit}] " if key.unit else ""
            default = "unset" if key.default is None else _example_value(key)
            out += _wrap(f"{unit}{key.doc} Default: {default}.")
            if key.default is None:
                out.append(f"# {key.name} = {_toml(key.example)}")
            else:
                out.append(f"{key.name} = {_example_value(key)}")
    return "\n".join(out) + "\n"


#: The generated part of docs/configuration.md starts with this line.
REFERENCE_HEADING = "## Every key"


def _markdown_cell(text: str) -> str:
    return text.replace("|", "\\|")


def render_reference() -> str:
    """Every section and key as Markdown tables: the reference part of the manual."""
    out = [
        REFERENCE_HEADING,
        "",
        "Generated by `onboard config reference` from the declarations in",
        "`onboard/sections.py`; a test keeps this part of the page and them equal.",
    ]
    for section in SCHEMA:
        out += ["", f"### `[{section.name}]`", "", section.doc, ""]
        out += ["| key | type | unit | default | meaning |", "| --- | --- | --- | --- | --- |"]
        for key in section.keys:
            default = "unset" if key.default is None else f"`{_example_value(key)}`"
            out.append(
                f"| `{key.name}` | {key.kind} | {key.unit or ''} | {_markdown_cell(default)} | "
                f"{_markdown_cell(key.doc)} |"
            )
    return "\n".join(out) + "\n"
