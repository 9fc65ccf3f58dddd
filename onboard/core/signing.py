"""MAVLink 2 message signing, checked in the order that cannot be poisoned.

A signed MAVLink 2 frame ends in 13 bytes: the link id (1), a timestamp in
10 µs units since 2015-01-01 (6, little-endian) and the first 6 bytes of
SHA-256(secret key + the frame up to the signature). The signing spec keeps,
for each stream — (link id, system id, component id) — the last timestamp
accepted, and refuses a frame whose timestamp is not newer: that stops a
replay.

pymavlink 2.4.50's ``MAVLink.check_signature`` stores the frame's timestamp
as the stream's **before** it checks the signature. A forger who knows no key
sends one frame with the autopilot's ids, a garbage signature and a
timestamp near 2⁴⁸: it is refused, but the stream's timestamp is now beyond
anything the real autopilot will send for years, and every genuine frame
after it is refused as old (docs/trust.md has the reproduction). Here the
signature is verified first, and the stream's timestamp moves only for a
frame that carried the key's signature.

Pure: the key, the frame, the streams' book and our own timestamp are
arguments; the caller keeps the book and stores what :func:`check` returns.
"""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass
from typing import Mapping, Optional, Tuple

#: The signature block: link id, timestamp, signature.
SIGNATURE_BLOCK_LEN = 13
#: A stream not seen before is accepted when its timestamp is at most this much older
#: than ours (the spec's one minute, in 10 µs units).
NEW_STREAM_SLACK = 60 * 100_000

#: (link id, system id, component id)
StreamKey = Tuple[int, int, int]


@dataclass(frozen=True)
class Verdict:
    """What one signed frame is: accepted (``refusal`` None) or why not; its stream and
    timestamp, to be stored only when accepted."""

    refusal: Optional[str]
    stream: StreamKey
    timestamp: int

    @property
    def accepted(self) -> bool:
        return self.refusal is None


def signature(secret_key: bytes, signed_part: bytes) -> bytes:
    """The 6 signature bytes of a frame whose bytes up to the signature are ``signed_part``
    (header, payload, CRC, link id, timestamp)."""
    return hashlib.sha256(bytes(secret_key) + bytes(signed_part)).digest()[:6]


def check(
    secret_key: bytes,
    frame: bytes,
    system_id: int,
    component_id: int,
    streams: Mapping[StreamKey, int],
    our_timestamp: int,
) -> Verdict:
    """The verdict on a whole signed MAVLink 2 ``frame`` from ``system_id``/``component_id``:
    the signature first (a frame without the key's signature changes nothing, whatever its
    timestamp), then the timestamp against its stream's last accepted one in ``streams``
    (a new stream: at most one minute older than ``our_timestamp``)."""
    if len(frame) < SIGNATURE_BLOCK_LEN + 12:
        return Verdict("too short to be signed", (0, system_id, component_id), 0)
    link_id = frame[-SIGNATURE_BLOCK_LEN]
    timestamp = int.from_bytes(frame[-12:-6], "little")
    stream = (link_id, system_id, component_id)
    if not hmac.compare_digest(signature(secret_key, frame[:-6]), bytes(frame[-6:])):
        return Verdict("wrong signature", stream, timestamp)
    last = streams.get(stream)
    if last is not None and timestamp <= last:
        return Verdict("old timestamp (a replay)", stream, timestamp)
    if last is None and timestamp + NEW_STREAM_SLACK < our_timestamp:
        return Verdict("a new stream's timestamp over a minute old", stream, timestamp)
    return Verdict(None, stream, timestamp)
