"""H.264 over RTP (RFC 3550, RFC 6184), sans I/O: an encoded picture in, datagrams out.

The annotated video goes to a ground station as QGroundControl expects it on
``udp://0.0.0.0:5600``: RTP with a dynamic payload type (96), a 90 kHz clock,
and the encoder's NAL units each in one packet where it fits (single NAL unit
mode) or cut into FU-A fragments where it does not (RFC 6184 §5.8,
packetization-mode 1). The last packet of a picture carries the marker bit. The
SPS and PPS travel in band before every key frame (the encoder repeats them), so
a ground station that joins late plays from the next key frame with no SDP
exchange. :func:`sdp` writes the session description a player such as FFmpeg
needs to open the stream from a file.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import List, Optional, Sequence, Tuple

RTP_VERSION = 2
#: The RTP clock of video (RFC 6184 §8.2.1).
CLOCK_HZ = 90_000
FU_A = 28
#: The fixed RTP header (no CSRC, no extension).
HEADER_BYTES = 12
#: At least a FU indicator and header and one byte of the NAL unit.
MIN_PACKET_BYTES = HEADER_BYTES + 3


def split_annexb(data: bytes) -> List[bytes]:
    """The NAL units of an Annex B byte stream (start codes ``00 00 01`` or
    ``00 00 00 01``), start codes and trailing zero bytes removed; empty units dropped."""
    units: List[bytes] = []
    starts: List[Tuple[int, int]] = []  # (start code's position, the unit's first byte)
    at = data.find(b"\x00\x00\x01")
    while at >= 0:
        begin = at - 1 if at > 0 and data[at - 1] == 0 else at
        starts.append((begin, at + 3))
        at = data.find(b"\x00\x00\x01", at + 3)
    for number, (_, first) in enumerate(starts):
        end = starts[number + 1][0] if number + 1 < len(starts) else len(data)
        unit = data[first:end].rstrip(b"\x00")
        if unit:
            units.append(unit)
    return units


def timestamp_90k(t_ns: int) -> int:
    """A time in ns on RTP's 90 kHz video clock, wrapped to 32 bits."""
    return (int(t_ns) * CLOCK_HZ // 1_000_000_000) & 0xFFFFFFFF


@dataclass(frozen=True)
class RtpStream:
    """One RTP stream's identity and where it stands: the next sequence number."""

    ssrc: int
    payload_type: int = 96
    sequence: int = 0


def _header(stream: RtpStream, sequence: int, timestamp: int, marker: bool) -> bytes:
    first = RTP_VERSION << 6
    second = (0x80 if marker else 0) | (stream.payload_type & 0x7F)
    return struct.pack("!BBHII", first, second, sequence & 0xFFFF, timestamp, stream.ssrc)


def packetize(
    stream: RtpStream, units: Sequence[bytes], timestamp: int, max_packet_bytes: int
) -> Tuple[List[bytes], RtpStream]:
    """One picture's NAL units as RTP packets of at most ``max_packet_bytes`` each (the
    datagram's payload), all with ``timestamp``, the last with the marker bit; and the
    stream with its sequence moved on. Raises ValueError for a size too small to carry a
    fragment."""
    if max_packet_bytes < MIN_PACKET_BYTES:
        raise ValueError(f"an RTP packet needs at least {MIN_PACKET_BYTES} bytes")
    room = max_packet_bytes - HEADER_BYTES
    payloads: List[bytes] = []
    for unit in units:
        if len(unit) <= room:
            payloads.append(unit)
            continue
        # FU-A: the indicator keeps the unit's F and NRI bits; the header its type.
        indicator = (unit[0] & 0xE0) | FU_A
        kind = unit[0] & 0x1F
        body = unit[1:]
        step = room - 2
        for offset in range(0, len(body), step):
            start = offset == 0
            end = offset + step >= len(body)
            header = (0x80 if start else 0) | (0x40 if end else 0) | kind
            payloads.append(bytes((indicator, header)) + body[offset : offset + step])
    packets = []
    sequence = stream.sequence
    for number, payload in enumerate(payloads):
        last = number == len(payloads) - 1
        packets.append(_header(stream, sequence, timestamp, last) + payload)
        sequence = (sequence + 1) & 0xFFFF
    return packets, RtpStream(stream.ssrc, stream.payload_type, sequence)


def units_of(packets: Sequence[bytes]) -> List[bytes]:
    """The NAL units a picture's RTP packets carry, FU-A fragments joined (the receiver's
    side of :func:`packetize`); a fragment whose start was lost is dropped with it."""
    joined: List[bytes] = []
    building: Optional[bytearray] = None
    for packet in packets:
        payload = packet[HEADER_BYTES:]
        if not payload:
            continue
        if payload[0] & 0x1F != FU_A:
            joined.append(bytes(payload))
            continue
        if len(payload) < 2:
            continue
        indicator, header = payload[0], payload[1]
        if header & 0x80:
            building = bytearray([(indicator & 0xE0) | (header & 0x1F)])
        if building is None:
            continue
        building += payload[2:]
        if header & 0x40:
            joined.append(bytes(building))
            building = None
    return joined


def marker(packet: bytes) -> bool:
    """Whether an RTP packet is its picture's last (the marker bit)."""
    return len(packet) >= HEADER_BYTES and bool(packet[1] & 0x80)


def timestamp_of(packet: bytes) -> int:
    """An RTP packet's timestamp (90 kHz)."""
    return int(struct.unpack_from("!I", packet, 4)[0])


def sdp(host: str, port: int, payload_type: int = 96, name: str = "onboard") -> str:
    """The session description of an H.264 stream sent to ``host:port`` (what a player
    opens to receive it: FFmpeg's ``-protocol_whitelist file,udp,rtp -i stream.sdp``)."""
    family = "IP6" if ":" in host else "IP4"
    return (
        "v=0\r\n"
        f"o=- 0 0 IN {family} {host}\r\n"
        f"s={name}\r\n"
        f"c=IN {family} {host}\r\n"
        "t=0 0\r\n"
        f"m=video {port} RTP/AVP {payload_type}\r\n"
        f"a=rtpmap:{payload_type} H264/{CLOCK_HZ}\r\n"
        f"a=fmtp:{payload_type} packetization-mode=1\r\n"
    )
