"""onboard.core.signing: the signature before the timestamp, on frames pymavlink signs."""

from __future__ import annotations

from typing import Dict

from onboard.adapters.pymavlink_import import mavutil
from onboard.core import signing

KEY = bytes(range(32))


def signed_heartbeat(key: bytes, timestamp: int, link_id: int = 3) -> bytes:
    mav = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = timestamp
    return bytes(mav.heartbeat_encode(2, 3, 0, 0, 4).pack(mav))


def test_a_frame_signed_with_the_key_is_accepted_and_names_its_stream() -> None:
    now = 10**12
    verdict = signing.check(KEY, signed_heartbeat(KEY, now), 1, 1, {}, now)
    assert verdict.accepted
    assert verdict.stream == (3, 1, 1)
    assert verdict.timestamp == now


def test_a_forged_frame_is_refused_whatever_its_timestamp_and_the_book_is_unchanged() -> None:
    book: Dict[signing.StreamKey, int] = {(3, 1, 1): 10**12}
    forged = signed_heartbeat(bytes(32), 2**48 - 2)
    verdict = signing.check(KEY, forged, 1, 1, book, 10**12)
    assert verdict.refusal == "wrong signature"
    assert book == {(3, 1, 1): 10**12}  # check stores nothing; the caller stores on acceptance
    # The genuine autopilot's next frame is still newer than its stream's last.
    assert signing.check(KEY, signed_heartbeat(KEY, 10**12 + 1), 1, 1, book, 10**12).accepted


def test_replays_and_stale_new_streams_are_refused() -> None:
    now = 10**12
    frame = signed_heartbeat(KEY, now)
    book = {(3, 1, 1): now}
    assert signing.check(KEY, frame, 1, 1, book, now).refusal == "old timestamp (a replay)"
    stale = signed_heartbeat(KEY, now - signing.NEW_STREAM_SLACK - 1, link_id=4)
    refusal = signing.check(KEY, stale, 1, 1, book, now).refusal
    assert refusal == "a new stream's timestamp over a minute old"
    assert signing.check(KEY, frame[:20], 1, 1, book, now).refusal == "too short to be signed"


def test_the_signature_is_the_specs_sha256_of_key_and_frame() -> None:
    frame = signed_heartbeat(KEY, 123456)
    assert signing.signature(KEY, frame[:-6]) == frame[-6:]
