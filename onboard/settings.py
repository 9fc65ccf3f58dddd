"""How a configuration key is declared: once, as a field of its section's dataclass.

``setting(default, unit, doc, *checks)`` is a :func:`dataclasses.field` whose
metadata carries the unit, the documentation, the checks and, for an
optional key, an example value. The field's annotation is its type, its name
the key and the section's docstring the section's documentation; the loader,
the one-line errors and the generated example (:mod:`onboard.config`) all
read them from there. Standard library only: the value types use it.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import re
from typing import Any, Callable, Optional, Sequence, Tuple, TypeVar

T = TypeVar("T")

#: A check returns None when a value is acceptable, else what it must be.
Check = Callable[[Any], Optional[str]]

#: The key of a field's metadata that holds its :class:`Setting`.
METADATA_KEY = "onboard.setting"


@dataclasses.dataclass(frozen=True)
class Setting:
    """What a key's field says besides its type and default."""

    unit: str
    doc: str
    checks: Tuple[Check, ...]
    #: For an optional key (default None), a value to show, commented out, in the example.
    example: Any = None


def setting(default: T, unit: str, doc: str, *checks: Check, example: Any = None) -> T:
    """A configuration key: its default, unit ("" for none), documentation and checks."""
    meta = {METADATA_KEY: Setting(unit, doc, tuple(checks), example)}
    field: T = dataclasses.field(default=default, metadata=meta)
    return field


def greater_than(limit: float) -> Check:
    return lambda value: None if value > limit else f"must be > {limit:g}"


def at_least(limit: float) -> Check:
    return lambda value: None if value >= limit else f"must be >= {limit:g}"


def within(low: float, high: float) -> Check:
    return lambda value: None if low <= value <= high else f"must be within [{low:g}, {high:g}]"


def one_of(choices: Sequence[str]) -> Check:
    quoted = ", ".join(f'"{c}"' for c in choices)
    return lambda value: None if value in choices else f"must be one of {quoted}"


def length_in(lengths: Sequence[int]) -> Check:
    allowed = ", ".join(str(n) for n in lengths)
    return lambda value: None if len(value) in lengths else f"must have {allowed} values"


def zero_or_within(low: float, high: float) -> Check:
    return lambda value: (
        None if value == 0 or low <= value <= high else f"must be 0 or within [{low:g}, {high:g}]"
    )


def bytes_at_most(most: int) -> Check:
    """A string that fits a MAVLink field of ``most`` bytes, in UTF-8."""
    return lambda value: (
        None if len(value.encode("utf-8")) <= most else f"must be at most {most} bytes in UTF-8"
    )


def length_at_most(most: int) -> Check:
    return lambda value: None if len(value) <= most else f"must be at most {most} long"


def each(check: Check) -> Check:
    """``check`` on every value of a list."""

    def check_each(values: Sequence[Any]) -> Optional[str]:
        for value in values:
            problem = check(value)
            if problem is not None:
                return f"values {problem}"
        return None

    return check_each


def each_value(check: Check) -> Check:
    """``check`` on every value of a table (name, value pairs)."""

    def checked(pairs: Sequence[Tuple[str, float]]) -> Optional[str]:
        for name, value in pairs:
            problem = check(value)
            if problem is not None:
                return f"{name} {problem}"
        return None

    return checked


def not_empty(value: Any) -> Optional[str]:
    if isinstance(value, str):
        return None if value.strip() else "must not be empty"
    return None if value else "must not be empty"


#: Zenoh's link protocols whose address is HOST:PORT, and those whose address is a path.
ZENOH_IP_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
ZENOH_PATH_PROTOCOLS = ("unixsock-stream", "unixpipe", "serial")
_HOSTNAME = re.compile(
    r"^(?=.{1,253}$)[A-Za-z0-9]([A-Za-z0-9-]{0,62})(\.[A-Za-z0-9]([A-Za-z0-9-]{0,62}))*\.?$"
)


def host_port(address: str) -> Tuple[str, int]:
    """``HOST:PORT`` (with Zenoh's ``?options`` and ``#metadata`` dropped, an IPv6 host's
    brackets taken off) as (host, port); ValueError when there is no port number within
    0–65535. The one parser of a listen address, for the settings and for ``config check``."""
    host, colon, port = address.split("?", 1)[0].split("#", 1)[0].rpartition(":")
    if not colon or not port.isdigit() or int(port) > 65535:
        raise ValueError(f"no port within 0-65535 in {address!r}")
    return host.strip("[]"), int(port)


def udp_address(value: str) -> Optional[str]:
    """``HOST:PORT`` to send datagrams to (an IPv6 host in brackets)."""
    try:
        host, _ = host_port(value)
    except ValueError:
        return "must be HOST:PORT with a port within 0-65535, such as 127.0.0.1:4242"
    return None if host else "must name a host before the port, such as 127.0.0.1:4242"


#: The pymavlink network schemes the link opens, each followed by HOST:PORT.
MAVLINK_NETWORK_SCHEMES = ("udpin:", "udpout:", "udp:", "udpbcast:", "tcp:", "tcpin:")


def mavlink_connection(value: str) -> Optional[str]:
    """A connection string the link will open as given: a network scheme with HOST:PORT (a
    port within 1–65535), or a serial device path with an optional baud rate."""
    usage = (
        "must be udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device with "
        "its baud rate such as /dev/ttyTHS0,921600"
    )
    scheme = next((s for s in MAVLINK_NETWORK_SCHEMES if value.startswith(s)), None)
    if scheme is not None:
        try:
            host, port = host_port(value[len(scheme) :])
        except ValueError:
            return f"{usage}: no port within 1-65535"
        if not host or port == 0:
            return f"{usage}: a host and a port within 1-65535"
        return None
    device, comma, baud = value.partition(",")
    if not device.startswith(("/dev/", "COM")):
        return usage
    if comma and not (baud.isdigit() and 50 <= int(baud) <= 20_000_000):
        return f"{usage}: the baud rate must be a number of bits a second"
    return None


def video_url(value: str) -> Optional[str]:
    """``udp://HOST:PORT``: where the RTP stream is sent, a host and a port within 1–65535."""
    usage = "must be udp://HOST:PORT with a port within 1-65535, such as udp://127.0.0.1:5600"
    if not value.startswith("udp://"):
        return usage
    try:
        host, port = host_port(value[len("udp://") :])
    except ValueError:
        return usage
    return None if host and port else usage


def optional_udp_address(value: str) -> Optional[str]:
    """Empty, or ``HOST:PORT`` as :func:`udp_address`."""
    return None if value == "" else udp_address(value)


def zenoh_endpoint(value: str) -> Optional[str]:
    """``PROTOCOL/ADDRESS`` as Zenoh parses it: a known protocol, and for the IP ones a
    host (an IPv4 or [IPv6] literal, or a name) and a port within 0–65535. Checked here,
    not when ``run`` opens the session after warm-up (a traceback, then a restart loop)."""
    protocol, slash, rest = value.partition("/")
    address = rest.split("?", 1)[0].split("#", 1)[0]
    if not slash or not address:
        return "must be PROTOCOL/ADDRESS, such as tcp/127.0.0.1:7447"
    if protocol in ZENOH_PATH_PROTOCOLS:
        return None
    if protocol not in ZENOH_IP_PROTOCOLS:
        known = ", ".join((*ZENOH_IP_PROTOCOLS, *ZENOH_PATH_PROTOCOLS))
        return f"must use a protocol Zenoh knows ({known}), not {protocol!r}"
    try:
        host_port(address)
    except ValueError:
        return "must give HOST:PORT with a port within 0-65535"
    host = address.rpartition(":")[0]
    if not host:
        return "must give HOST:PORT with a port within 0-65535"
    try:
        if host.startswith("["):
            if not host.endswith("]"):
                raise ValueError(host)
            ipaddress.IPv6Address(host[1:-1])
        elif host.replace(".", "").isdigit():
            ipaddress.IPv4Address(host)
        elif not _HOSTNAME.match(host):
            raise ValueError(host)
    except ValueError:
        return f"must name an IP address or a host name, not {host!r}"
    return None


def hex_key(value: str) -> Optional[str]:
    """Empty, or 32 bytes as 64 hexadecimal digits (a MAVLink 2 signing key)."""
    if value == "":
        return None
    try:
        if len(bytes.fromhex(value)) == 32:
            return None
    except ValueError:
        pass
    return "must be 64 hexadecimal digits (32 bytes), or empty"


def stays_inside(value: str) -> Optional[str]:
    """An absolute path, or a relative one that stays below the working directory: a
    relative path with ``..`` in it ("../../etc") climbs out of where the unit runs."""
    if not value.startswith("/") and ".." in value.replace("\\", "/").split("/"):
        return "must be absolute or stay below the working directory (no '..')"
    return None


def strictly_increasing(values: Sequence[float]) -> Optional[str]:
    ok = all(a < b for a, b in zip(values, values[1:]))
    return None if ok else "must be strictly increasing"


def name_chunk(value: str) -> Optional[str]:
    """A name that may stand as one chunk of a Zenoh key expression."""
    ok = bool(value) and all(c.isalnum() or c in "-_" for c in value)
    return None if ok else "must be letters, digits, '-' or '_'"


def unique_and_some(values: Sequence[Any]) -> Optional[str]:
    ok = bool(values) and len(set(values)) == len(values)
    return None if ok else "must list each source at most once, and at least one"
