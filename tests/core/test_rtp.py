"""H.264 over RTP, sans I/O: NAL units out of Annex B, packets of a bounded size, FU-A
fragments that join back into the unit, the marker on a picture's last packet, the
sequence's wrap, and the session description a player opens."""

from __future__ import annotations

import struct
from typing import List

import pytest
from hypothesis import given
from hypothesis import strategies as st

from onboard.core import rtp

units = st.lists(
    st.binary(min_size=1, max_size=5000).filter(lambda u: u[0] & 0x1F not in (0, rtp.FU_A)),
    min_size=1,
    max_size=6,
)


def test_annexb_units_come_out_without_start_codes_or_trailing_zeros() -> None:
    stream = b"\x00\x00\x00\x01\x67\x42\x00\x00\x00\x01\x68\xce\x00\x00\x01\x65\x88\x80\x00"
    assert rtp.split_annexb(stream) == [b"\x67\x42", b"\x68\xce", b"\x65\x88\x80"]
    assert rtp.split_annexb(b"") == []
    assert rtp.split_annexb(b"\x00\x00\x01") == []


@given(units, st.integers(rtp.MIN_PACKET_BYTES, 2000), st.integers(0, 0xFFFF))
def test_a_pictures_units_fit_the_packets_and_join_back(
    nals: List[bytes], size: int, first: int
) -> None:
    stream = rtp.RtpStream(0x1234ABCD, 96, first)
    packets, after = rtp.packetize(stream, nals, 90_000, size)
    assert all(len(p) <= size for p in packets)
    assert rtp.units_of(packets) == nals
    assert rtp.marker(packets[-1])
    assert rtp.timestamp_of(packets[0]) == 90_000
    headers = [struct.unpack("!BBHII", p[: rtp.HEADER_BYTES]) for p in packets]
    assert all(h[0] == 0x80 and h[3] == 90_000 and h[4] == 0x1234ABCD for h in headers)
    # The marker bit on the last packet only; sequence numbers consecutive, wrapping.
    assert [h[1] >> 7 for h in headers] == [0] * (len(packets) - 1) + [1]
    assert all(h[1] & 0x7F == 96 for h in headers)
    assert [h[2] for h in headers] == [(first + i) & 0xFFFF for i in range(len(packets))]
    assert after.sequence == (first + len(packets)) & 0xFFFF


def test_a_unit_that_fits_goes_whole_and_one_that_does_not_in_fu_a_fragments() -> None:
    small, large = b"\x67" + b"s" * 50, b"\x65" + b"L" * 2999
    packets, _ = rtp.packetize(rtp.RtpStream(1), [small, large], 0, 1200)
    assert packets[0][rtp.HEADER_BYTES :] == small
    fragments = [p[rtp.HEADER_BYTES :] for p in packets[1:]]
    assert len(fragments) == 3  # 2999 bytes after the header, 1186 a fragment
    assert all(f[0] == (0x65 & 0xE0) | rtp.FU_A for f in fragments)
    assert [f[1] & 0xC0 for f in fragments] == [0x80, 0x00, 0x40]
    assert all(f[1] & 0x1F == 0x05 for f in fragments)


def test_timestamps_run_on_the_90_khz_clock_and_wrap_at_32_bits() -> None:
    assert rtp.timestamp_90k(1_000_000_000) == 90_000
    assert rtp.timestamp_90k(0) == 0
    # 100,000 s is 9e9 ticks: twice round the 32-bit clock and 410,065,408 on.
    assert rtp.timestamp_90k(100_000 * 1_000_000_000) == 9_000_000_000 - 2 * (1 << 32)


def test_a_packet_too_small_for_a_fragment_is_refused() -> None:
    with pytest.raises(ValueError, match="at least"):
        rtp.packetize(rtp.RtpStream(1), [b"\x65" * 100], 0, rtp.MIN_PACKET_BYTES - 1)


def test_the_session_description_names_the_port_payload_and_clock() -> None:
    text = rtp.sdp("127.0.0.1", 5600, 97)
    assert "m=video 5600 RTP/AVP 97\r\n" in text
    assert "a=rtpmap:97 H264/90000\r\n" in text
    assert "c=IN IP4 127.0.0.1\r\n" in text
    assert "c=IN IP6 ::1\r\n" in rtp.sdp("::1", 5600)


def test_a_picture_whose_first_fragment_was_lost_loses_that_unit_only() -> None:
    small, large = b"\x67" + b"s" * 50, b"\x65" + b"L" * 2999
    packets, _ = rtp.packetize(rtp.RtpStream(1), [large, small], 0, 1200)
    assert rtp.units_of(packets[1:]) == [small]  # the FU-A start is gone
    assert rtp.units_of([b"\x80" * 12]) == []
