"""The Zenoh session: JSON messages under ``onboard/<vehicle_id>/``, a liveliness token, ``info``.

Owns one session. Keys: ``onboard/<id>/<topic>`` for every published topic
(``detections``, ``tracks``, ``status``), the liveliness token
``onboard/<id>/alive`` (ground stations see a vehicle appear and vanish, also
when it dies without saying so), the queryable ``onboard/<id>/info``, answered
from a callable, and the subscriber ``onboard/<id>/target``, whose payloads (a
ground station's target selection) go to a callable as they arrived.
Payloads are UTF-8 JSON. The session's configuration comes from ``[zenoh]``
(:func:`session_entries`); the default is a peer on loopback with multicast
scouting off.
"""

from __future__ import annotations

import json
from typing import Any, Callable, Dict, List, Optional, Tuple, Union

import zenoh

from onboard.adapters.protocols import Closable, Undeclarable
from onboard.core.messages import encoded
from onboard.errors import OnboardError
from onboard.ports import Sink
from onboard.types import ZenohConfig

KEY_PREFIX = "onboard"


def session_entries(config: ZenohConfig) -> List[Tuple[str, str]]:
    """(key, JSON5 value) pairs for ``zenoh.Config.insert_json5``, from ``[zenoh]``."""
    entries = [
        ("mode", json.dumps(config.mode)),
        ("scouting/multicast/enabled", json.dumps(config.multicast_scouting)),
        ("listen/endpoints", json.dumps(list(config.listen))),
        ("connect/endpoints", json.dumps(list(config.connect))),
    ]
    tls = {
        "root_ca_certificate": config.tls_root_ca,
        "listen_certificate": config.tls_certificate,
        "listen_private_key": config.tls_private_key,
        "connect_certificate": config.tls_certificate,
        "connect_private_key": config.tls_private_key,
    }
    entries += [(f"transport/link/tls/{k}", json.dumps(v)) for k, v in tls.items() if v]
    if config.tls_mutual:
        entries.append(("transport/link/tls/enable_mtls", "true"))
    if config.username:
        entries += [
            ("transport/auth/usrpwd/user", json.dumps(config.username)),
            ("transport/auth/usrpwd/password", json.dumps(config.password)),
        ]
    if config.usrpwd_dictionary:
        entries.append(
            ("transport/auth/usrpwd/dictionary_file", json.dumps(config.usrpwd_dictionary))
        )
    return entries


class ZenohBusError(OnboardError):
    """The session could not be opened; the message says why, in one line."""


def key(vehicle_id: str, topic: str) -> str:
    return f"{KEY_PREFIX}/{vehicle_id}/{topic}"


class ZenohBus(Sink):
    """One Zenoh session for one vehicle, as a sink of the service: ``async with`` opens
    and closes it in order; every message it is given is published."""

    def __init__(
        self,
        config: ZenohConfig,
        info: Optional[Callable[[], Dict[str, Any]]] = None,
        on_target: Optional[Callable[[bytes], None]] = None,
    ) -> None:
        self.config = config
        self.info = info
        self.on_target = on_target
        self.published: Dict[str, int] = {}
        self._session: Optional[zenoh.Session] = None
        self._publishers: Dict[str, zenoh.Publisher] = {}
        self._declared: List[
            Union[zenoh.LivelinessToken, zenoh.Queryable[None], zenoh.Subscriber[None]]
        ] = []

    async def __aenter__(self) -> ZenohBus:
        zconfig = zenoh.Config()
        where = f"listen {list(self.config.listen)}, connect {list(self.config.connect)}"
        try:
            for name, value in session_entries(self.config):
                zconfig.insert_json5(name, value)
            session = self._session = zenoh.open(zconfig)
        except Exception as error:  # zenoh.ZError: a port in use, a bad file, a bad value
            # One line, not zenoh's traceback after the warm-up.
            first = (
                str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
            )
            raise ZenohBusError(f"zenoh: cannot open the session ({where}): {first}") from None
        vehicle = self.config.vehicle_id
        self._declared.append(session.liveliness().declare_token(key(vehicle, "alive")))
        if self.info is not None:
            self._declared.append(
                session.declare_queryable(key(vehicle, "info"), self._answer_info)
            )
        if self.on_target is not None:
            self._declared.append(session.declare_subscriber(key(vehicle, "target"), self._target))
        return self

    def _target(self, sample: Any) -> None:
        assert self.on_target is not None
        self.on_target(sample.payload.to_bytes())

    def _answer_info(self, query: Any) -> None:
        assert self.info is not None
        query.reply(
            key(self.config.vehicle_id, "info"),
            encoded(self.info()),
            encoding=zenoh.Encoding.APPLICATION_JSON,
        )

    def publish(self, topic: str, record: Dict[str, Any]) -> None:
        """Put one JSON message on ``onboard/<id>/<topic>``."""
        self.put(topic, record, encoded(record))

    def put(self, topic: str, message: Dict[str, Any], data: bytes) -> None:
        publisher = self._publishers.get(topic)
        if publisher is None:
            assert self._session is not None, "publish inside `async with`"
            # Declared as JSON: generic Zenoh tools (zenoh-bridge, z_sub) show it as text.
            publisher = self._session.declare_publisher(
                key(self.config.vehicle_id, topic), encoding=zenoh.Encoding.APPLICATION_JSON
            )
            self._publishers[topic] = publisher
        publisher.put(data)
        self.published[topic] = self.published.get(topic, 0) + 1

    async def __aexit__(self, *exc: object) -> None:
        # The token goes first: ground stations see the vehicle leave before its data stops.
        declared: List[Undeclarable] = [*self._declared, *self._publishers.values()]
        for each in declared:
            each.undeclare()
        self._declared, self._publishers = [], {}
        if self._session is not None:
            session: Closable = self._session
            session.close()
            self._session = None
