"""What the adapters use of libraries that carry no types, as Protocols.

pymavlink and parts of mcap are untyped (zenoh has its own stubs); these
describe exactly the calls the adapters make, so that the rest of the package
is checked strictly against them rather than against ``Any``.
"""

from __future__ import annotations

from typing import Any, Dict, Protocol, Set


class McapWriter(Protocol):
    """``mcap.writer.Writer``, as the recorder and ``onboard log recover`` use it."""

    def start(self, profile: str = ..., library: str = ...) -> None: ...

    def register_schema(self, name: str, encoding: str, data: bytes) -> int: ...

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: Dict[str, str] = ...
    ) -> int: ...

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = ...
    ) -> None: ...

    def add_metadata(self, name: str, data: Dict[str, str]) -> None: ...

    def flush(self) -> None: ...

    def finish(self) -> None: ...


class MavlinkMessage(Protocol):
    """A pymavlink message about to be sent."""

    def pack(self, mav: Any) -> bytes: ...


class MavlinkConnection(Protocol):
    """``mavutil.mavlink_connection(...)``, as the link uses it."""

    mav: Any
    target_system: int
    target_component: int

    def recv_msg(self) -> Any: ...

    def select(self, timeout: float) -> bool: ...

    def write(self, buf: bytes) -> None: ...

    def close(self) -> None: ...

    def setup_signing(self, secret_key: bytes, sign_outgoing: bool) -> None: ...


class UdpServerConnection(Protocol):
    """A ``udpin`` connection: pymavlink sends to every address in ``clients``."""

    clients: Set[Any]
    clients_last_alive: Dict[Any, float]


class Undeclarable(Protocol):
    """A Zenoh publisher, queryable, subscriber or liveliness token (``undeclare`` is
    untyped in zenoh's stubs)."""

    def undeclare(self) -> None: ...


class Closable(Protocol):
    """A Zenoh session, as it is closed (``close`` is untyped in zenoh's stubs)."""

    def close(self) -> None: ...
