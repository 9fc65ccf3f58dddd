"""Bounded fuzzing of the MAVLink parser path: whatever bytes arrive, nothing raises."""

from __future__ import annotations

from typing import List

from hypothesis import given, settings
from hypothesis import strategies as st

from onboard.adapters.pymavlink_import import mavutil
from onboard.config import default_config
from onboard.core.telemetry import Telemetry

DEFAULTS = default_config()


def valid_frames() -> List[bytes]:
    sender = mavutil.mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    messages = [
        sender.heartbeat_encode(2, 3, 0, 0, 4),
        sender.attitude_encode(1000, 0.1, -0.2, 1.0, 0, 0, 0),
        sender.global_position_int_encode(1000, 485216000, 90576000, 400000, 30000, 0, 0, 0, 0),
        sender.distance_sensor_encode(1000, 20, 5000, 2500, 0, 0, 25, 255),
        sender.gimbal_device_attitude_status_encode(0, 0, 1000, 32, [0.7, 0, -0.7, 0], 0, 0, 0, 0),
    ]
    frames = []
    for message in messages:
        frames.append(bytes(message.pack(sender)))
        frames.append(bytes(message.pack(sender, force_mavlink1=True)) if message.id < 256 else b"")
    return [f for f in frames if f]


FRAMES = valid_frames()


def parse_all(data: bytes) -> List[object]:
    parser = mavutil.mavlink.MAVLink(None)
    parser.robust_parsing = True
    out: List[object] = []
    for i in range(0, len(data), 37):  # bytes arrive in odd-sized pieces
        out.extend(parser.parse_buffer(data[i : i + 37]) or [])
    return out


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.one_of(st.binary(min_size=1, max_size=80), st.sampled_from(FRAMES)), max_size=30)
)
def test_any_bytes_parse_without_raising_and_feed_the_state(chunks: List[bytes]) -> None:
    telemetry = Telemetry(DEFAULTS.telemetry, DEFAULTS.camera)
    for t, message in enumerate(parse_all(b"".join(chunks))):
        kind = message.get_type()  # type: ignore[attr-defined]
        telemetry.handle(kind, message, (t + 1) * 1_000_000)
    telemetry.state_at(10_000_000)


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=40), st.integers(0, len(FRAMES) - 1), st.binary(max_size=40))
def test_a_valid_frame_between_garbage_is_still_read(
    before: bytes, index: int, after: bytes
) -> None:
    frame = FRAMES[index]
    # Twenty heartbeats (420 bytes) outlast any frame a stray start byte opens.
    found = parse_all(before + frame + after + FRAMES[0] * 20)
    good = [m for m in found if m.get_type() != "BAD_DATA"]  # type: ignore[attr-defined]
    # A stray start byte can open a bogus frame that swallows what follows; on
    # its bad CRC the parser resynchronises, so the heartbeats come through.
    assert any(m.get_type() == "HEARTBEAT" for m in good)  # type: ignore[attr-defined]
