"""The Zenoh session: JSON messages under ``onboard/<vehicle_id>/``, a liveliness token, ``info``.

Owns one session. Keys: ``onboard/<id>/<topic>`` for every published topic
(``detections``, ``tracks``, ``status``), the liveliness token
``onboard/<id>/alive`` (ground stations see a vehicle appear and vanish, also
when it dies without saying so), the queryable ``onboard/<id>/info``, answered
from a callable, and the subscriber ``onboard/<id>/target``, whose payloads (a
ground station's target selection) go to a callable as they arrived. With
``[zenoh] image_hz``, processed frames go as JPEG on ``onboard/<id>/image``
(``onboard.image/1``), encoded on the publishing task at that rate at most.
Payloads are UTF-8 JSON. The session's configuration comes from ``[zenoh]``
(:func:`session_entries`); the default is a peer on loopback with multicast
scouting off.
"""

from __future__ import annotations

import json
import threading
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import cv2
import zenoh

from onboard.adapters.protocols import Closable, Undeclarable
from onboard.core.messages import encoded, image_message
from onboard.errors import OnboardError
from onboard.files import file_problem
from onboard.ports import ProcessedFrame, Sink
from onboard.sections import ZenohConfig

KEY_PREFIX = "onboard"


def security_entries(
    tls: Tuple[str, str, str, bool], user: Tuple[str, str], dictionary: str
) -> List[Tuple[str, str]]:
    """(key, JSON5 value) pairs for TLS (root CA, certificate, private key, mutual) and
    user/password authentication (this node's user and password; the file of those
    it lets in)."""
    root_ca, certificate, private_key, mutual = tls
    files = {
        "root_ca_certificate": root_ca,
        "listen_certificate": certificate,
        "listen_private_key": private_key,
        "connect_certificate": certificate,
        "connect_private_key": private_key,
    }
    entries = [(f"transport/link/tls/{k}", json.dumps(v)) for k, v in files.items() if v]
    if mutual:
        entries.append(("transport/link/tls/enable_mtls", "true"))
    if user[0]:
        entries += [
            ("transport/auth/usrpwd/user", json.dumps(user[0])),
            ("transport/auth/usrpwd/password", json.dumps(user[1])),
        ]
    if dictionary:
        entries.append(("transport/auth/usrpwd/dictionary_file", json.dumps(dictionary)))
    return entries


def session_entries(config: ZenohConfig) -> List[Tuple[str, str]]:
    """(key, JSON5 value) pairs for ``zenoh.Config.insert_json5``, from ``[zenoh]``."""
    retry = {
        "period_init_ms": min(100, int(config.reconnect_max_s * 1000)),
        "period_max_ms": int(config.reconnect_max_s * 1000),
        "period_increase_factor": 2,
    }
    entries = [
        ("mode", json.dumps(config.mode)),
        ("scouting/multicast/enabled", json.dumps(config.multicast_scouting)),
        # A client reaches its router and accepts no one: it listens nowhere.
        ("listen/endpoints", json.dumps(list(config.listen) if config.mode == "peer" else [])),
        ("connect/endpoints", json.dumps(list(config.connect))),
        ("connect/retry", json.dumps(retry)),
    ]
    tls = (config.tls_root_ca, config.tls_certificate, config.tls_private_key, config.tls_mutual)
    return entries + security_entries(
        tls, (config.username, config.password), config.usrpwd_dictionary
    )


#: The files Zenoh reads itself, by key, and their kind (onboard.files.LIMITS).
ZENOH_FILES = (
    ("tls_root_ca", "tls"),
    ("tls_certificate", "tls"),
    ("tls_private_key", "tls"),
    ("usrpwd_dictionary", "dictionary"),
)


def file_problems(config: Any, section: str) -> List[str]:
    """Each file of ``config`` (a [zenoh] or [router] section) that Zenoh would read and that
    is not a regular file within its kind's limit, one line each naming ``section.key``:
    what ``run`` refuses before Zenoh opens it, and what ``config check`` lists."""
    found = []
    for key, kind in ZENOH_FILES:
        path = getattr(config, key, "")
        problem = file_problem(path, kind, f"{section}.{key}") if path else None
        if problem is not None:
            found.append(problem)
    return found


def zenoh_config(entries: Sequence[Tuple[str, str]]) -> zenoh.Config:
    """A ``zenoh.Config`` of these entries; ZenohBusError names the one it refused."""
    config = zenoh.Config()
    for name, value in entries:
        try:
            config.insert_json5(name, value)
        except Exception as error:  # zenoh.ZError: an unknown key or a value of a wrong form
            raise ZenohBusError(f"zenoh: {name} = {value} refused: {first_line(error)}") from None
    return config


def first_line(error: BaseException) -> str:
    """The first line of zenoh's message (its errors carry a Rust source location)."""
    text = str(error).strip()
    return text.splitlines()[0].split(" at /")[0].strip() if text else type(error).__name__


class ZenohBusError(OnboardError):
    """The session could not be opened; the message says why, in one line."""


def key(vehicle_id: str, topic: str) -> str:
    return f"{KEY_PREFIX}/{vehicle_id}/{topic}"


class ZenohBus(Sink):
    """One Zenoh session for one vehicle, as a sink of the service: ``async with`` opens
    and closes it in order; every message it is given is published. A client whose
    router cannot be reached at start opens anyway: a thread tries again (0.1 s, then
    doubled up to ``reconnect_max_s``) and messages until the session opens are counted
    in ``dropped`` (the status's ``zenoh``)."""

    status_name = "zenoh"

    def __init__(
        self,
        config: ZenohConfig,
        info: Optional[Callable[[], Mapping[str, Any]]] = None,
        on_target: Optional[Callable[[bytes], None]] = None,
    ) -> None:
        self.config = config
        self.info = info
        self.on_target = on_target
        self.published: Dict[str, int] = {}
        self.dropped = 0
        self.last_error = ""
        self._session: Optional[zenoh.Session] = None
        self._publishers: Dict[str, zenoh.Publisher] = {}
        self._declared: List[
            Union[zenoh.LivelinessToken, zenoh.Queryable[None], zenoh.Subscriber[None]]
        ] = []
        self._lock = threading.Lock()
        self._closing = threading.Event()
        self._opener: Optional[threading.Thread] = None
        self._last_image_ns: Optional[int] = None

    async def __aenter__(self) -> ZenohBus:
        problems = file_problems(self.config, "zenoh")  # before Zenoh reads them, unbounded
        if problems:
            raise ZenohBusError(problems[0])
        zconfig = zenoh_config(session_entries(self.config))
        try:
            session = zenoh.open(zconfig)
        except Exception as error:  # zenoh.ZError: a port in use, a bad file, no router
            if self.config.mode == "client" and "Unable to connect" in str(error):
                # A vehicle that boots before its router (or out of its radio's range)
                # flies on: the session opens when the router answers.
                self.last_error = first_line(error)
                self._opener = threading.Thread(
                    target=self._keep_opening, name="zenoh-open", daemon=True
                )
                self._opener.start()
                return self
            where = f"listen {list(self.config.listen)}, connect {list(self.config.connect)}"
            raise ZenohBusError(
                f"zenoh: cannot open the session ({where}): {first_line(error)}"
            ) from None
        self._opened(session)
        return self

    def _keep_opening(self) -> None:
        wait_s = 0.1
        while not self._closing.wait(wait_s):
            try:
                session = zenoh.open(zenoh_config(session_entries(self.config)))
            except Exception as error:  # still no router: the next try, later
                self.last_error = first_line(error)
                wait_s = min(wait_s * 2, self.config.reconnect_max_s)
                continue
            with self._lock:
                if self._closing.is_set():
                    late: Closable = session
                    late.close()
                else:
                    self._opened(session)
            return

    def _opened(self, session: zenoh.Session) -> None:
        vehicle = self.config.vehicle_id
        declared: List[Any] = [session.liveliness().declare_token(key(vehicle, "alive"))]
        if self.info is not None:
            declared.append(session.declare_queryable(key(vehicle, "info"), self._answer_info))
        if self.on_target is not None:
            declared.append(session.declare_subscriber(key(vehicle, "target"), self._target))
        self._declared = declared
        self._session = session

    def status(self) -> Dict[str, Any]:
        session = self._session
        return {
            "mode": self.config.mode,
            "open": session is not None,
            "routers": len(list(session.info.routers_zid())) if session is not None else 0,
            "peers": len(list(session.info.peers_zid())) if session is not None else 0,
            "dropped": self.dropped,
            "last_error": self.last_error,
        }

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

    def put(self, topic: str, message: Mapping[str, Any], data: bytes) -> None:
        session = self._session
        if session is None:  # a client still waiting for its router
            self.dropped += 1
            return
        publisher = self._publishers.get(topic)
        if publisher is None:
            # Declared as JSON: generic Zenoh tools (zenoh-bridge, z_sub) show it as text.
            publisher = session.declare_publisher(
                key(self.config.vehicle_id, topic), encoding=zenoh.Encoding.APPLICATION_JSON
            )
            self._publishers[topic] = publisher
        publisher.put(data)
        self.published[topic] = self.published.get(topic, 0) + 1

    def frame(self, processed: ProcessedFrame) -> None:
        """The frame as JPEG on ``image``, where ``image_hz`` asks for it and it is due."""
        config = self.config
        frame = processed.frame
        if config.image_hz <= 0 or self._session is None:
            return
        period_ns = round(1e9 / config.image_hz)
        if self._last_image_ns is not None and frame.t_local_ns - self._last_image_ns < period_ns:
            return
        self._last_image_ns = frame.t_local_ns
        image = frame.image
        height, width = int(image.shape[0]), int(image.shape[1])
        scale = min(1.0, config.image_max_side_px / max(width, height))
        if scale < 1.0:
            size = (max(1, round(width * scale)), max(1, round(height * scale)))
            image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
        ok, jpeg = cv2.imencode(
            ".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, config.image_jpeg_quality]
        )
        if not ok:
            self.last_error = f"frame {frame.index}: JPEG encoding failed"
            return
        self.publish(
            "image",
            image_message(
                config.vehicle_id,
                frame.index,
                frame.t_local_ns,
                jpeg.tobytes(),
                scale,
                (int(image.shape[1]), int(image.shape[0])),
            ),
        )

    async def __aexit__(self, *exc: object) -> None:
        with self._lock:
            self._closing.set()
        # The token goes first: ground stations see the vehicle leave before its data stops.
        declared: List[Undeclarable] = [*self._declared, *self._publishers.values()]
        for each in declared:
            each.undeclare()
        self._declared, self._publishers = [], {}
        if self._session is not None:
            session: Closable = self._session
            session.close()
            self._session = None
