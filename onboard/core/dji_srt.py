"""DJI's flight telemetry in the ``.SRT`` subtitle file its drones write beside each video.

A DJI drone speaks no MAVLink to the user; what it records of a flight is one subtitle
cue per video frame (or per second), each with the drone's time, position, heights and,
on some firmware, the gimbal's angles. The firmware styles differ (quoted from public
samples):

- Mini 3 / Mini 4 / Mavic 3: ``<font size="28">FrameCnt: 1, DiffTime: 33ms`` then
  ``2024-08-07 12:34:24.380`` then ``[latitude: 69.189116] [longitude: 35.259334]
  [rel_alt: 1.100 abs_alt: -2.927]`` among the camera's settings;
- Air 2S: ``SrtCnt : 1, DiffTime : 33ms``, ``2022-08-07 13:40:40,774,808`` (comma
  decimals), ``[latitude: 41.424724] [longitude: 2.234156] [altitude: 117.000000]``
  (one altitude: above sea level, no height above the take-off);
- Phantom 4 (2017): ``HOME(131.1660,-25.2088) 2017.07.29 15:18:50`` and
  ``GPS(131.1660,-25.2088,14) BAROMETER:1.9``: longitude first, then satellites;
- Matrice 300: ``2022.06.21 16:06:17`` and ``GPS(36.6146,-6.1120,0.0M) BAROMETER:0.3M``:
  latitude first, an altitude with its ``M``;
- enterprise firmware with the gimbal: ``[gb_yaw: -95.4 gb_pitch: -90.0 gb_roll: 0.0]``
  (relative to north and the horizon).

:func:`parse_srt` reads them all into :class:`Cue` values; a field a style lacks is
None, never a guess. Pure: text in, frozen values out; nothing raises on bad text but
:class:`SrtError` for a file with no cue at all.
"""

from __future__ import annotations

import datetime
import math
import re
from dataclasses import dataclass
from typing import List, Optional, Pattern, Tuple

#: The most cues read (a 2-hour video at 60 fps): a crafted file must not take memory.
MAX_CUES = 500_000
#: The first bytes of an SRT: a cue number, then its times.
SRT_HEAD = re.compile(rb"\A(?:\xef\xbb\xbf)?\s*\d+\s*\r?\n\d\d:\d\d:\d\d[,.]\d{3} --> ")

_TIMES = re.compile(r"(\d\d):(\d\d):(\d\d)[,.](\d{3})\s*-->\s*(\d\d):(\d\d):(\d\d)[,.](\d{3})")
_NUMBER = r"([-+]?\d+(?:\.\d+)?)"
_FIELDS = {
    "latitude": re.compile(rf"\[latitude\s*:\s*{_NUMBER}"),
    "longitude": re.compile(rf"\[longitude\s*:\s*{_NUMBER}"),
    "rel_alt": re.compile(rf"rel_alt\s*:\s*{_NUMBER}"),
    "abs_alt": re.compile(rf"abs_alt\s*:\s*{_NUMBER}"),
    "altitude": re.compile(rf"\[altitude\s*:\s*{_NUMBER}"),
    "gb_yaw": re.compile(rf"gb_yaw\s*:\s*{_NUMBER}"),
    "gb_pitch": re.compile(rf"gb_pitch\s*:\s*{_NUMBER}"),
    "gb_roll": re.compile(rf"gb_roll\s*:\s*{_NUMBER}"),
    "barometer": re.compile(rf"BAROMETER\s*:\s*{_NUMBER}"),
}
_GPS = re.compile(rf"GPS\(\s*{_NUMBER}\s*,\s*{_NUMBER}\s*,\s*{_NUMBER}(M?)\s*\)")
_CLOCK = re.compile(
    r"(\d{4})[-.](\d\d)[-.](\d\d)[ T](\d\d):(\d\d):(\d\d)(?:[.,](\d{1,6}))?(?:,(\d{3}))?"
)


class SrtError(ValueError):
    """A file that is no DJI telemetry subtitle."""


@dataclass(frozen=True)
class Cue:
    """One subtitle cue: its span in the video and what the drone said then (None: this
    firmware's style does not say it)."""

    start_ms: int
    end_ms: int
    #: The drone's clock, as UNIX seconds read as UTC (DJI writes local time, no zone).
    clock_s: Optional[float] = None
    lat_deg: Optional[float] = None
    lon_deg: Optional[float] = None
    #: Above the take-off point (rel_alt, BAROMETER).
    relative_m: Optional[float] = None
    #: Above sea level (abs_alt, Air 2S's altitude, Matrice's GPS altitude).
    amsl_m: Optional[float] = None
    #: (roll, pitch, yaw) in degrees: horizon and north.
    gimbal_deg: Optional[Tuple[float, float, float]] = None


def is_srt(head: bytes) -> bool:
    """Whether a file's first bytes are a subtitle file's."""
    return SRT_HEAD.match(head) is not None


def _ms(hours: str, minutes: str, seconds: str, millis: str) -> int:
    return ((int(hours) * 60 + int(minutes)) * 60 + int(seconds)) * 1000 + int(millis)


def _clock(text: str) -> Optional[float]:
    match = _CLOCK.search(text)
    if match is None:
        return None
    year, month, day, hour, minute, second, fraction, micro = match.groups()
    try:
        moment = datetime.datetime(
            int(year), int(month), int(day), int(hour), int(minute), int(second),
            tzinfo=datetime.timezone.utc,
        )  # fmt: skip
    except ValueError:
        return None
    # "13:40:40,774,808" (Air 2S): milliseconds, then microseconds' last three digits.
    sub = float(f"0.{fraction}") if fraction else 0.0
    if micro:
        sub += int(micro) / 1e6
    return moment.timestamp() + sub


def _number(pattern: Pattern[str], text: str) -> Optional[float]:
    match = pattern.search(text)
    if match is None:
        return None
    value = float(match.group(1))
    return value if math.isfinite(value) else None


def _cue(start_ms: int, end_ms: int, text: str) -> Cue:
    lat = _number(_FIELDS["latitude"], text)
    lon = _number(_FIELDS["longitude"], text)
    relative = _number(_FIELDS["rel_alt"], text)
    amsl = _number(_FIELDS["abs_alt"], text)
    if amsl is None:
        amsl = _number(_FIELDS["altitude"], text)
    gps = _GPS.search(text)
    if gps is not None and lat is None:
        first, second, third, metres = gps.groups()
        if metres:  # Matrice: GPS(lat, lon, altitude M)
            lat, lon = float(first), float(second)
            amsl = float(third) if float(third) != 0.0 else None  # 0.0M: none measured
        else:  # Phantom 4: GPS(lon, lat, satellites)
            lon, lat = float(first), float(second)
    if relative is None:
        relative = _number(_FIELDS["barometer"], text)
    if lat is not None and not (-90.0 <= lat <= 90.0 and lon is not None and -180 <= lon <= 180):
        lat = lon = None
    angles = [_number(_FIELDS[k], text) for k in ("gb_roll", "gb_pitch", "gb_yaw")]
    gimbal = None
    if angles[1] is not None:
        gimbal = (angles[0] or 0.0, angles[1], angles[2] or 0.0)
    return Cue(start_ms, end_ms, _clock(text), lat, lon, relative, amsl, gimbal)


def parse_srt(text: str) -> List[Cue]:
    """Every cue of a DJI subtitle file, in order of its start (see the module); a
    :class:`SrtError` for text with no cue."""
    cues: List[Cue] = []
    for block in re.split(r"\r?\n\s*\r?\n", text):
        times = _TIMES.search(block)
        if times is None:
            continue
        start = _ms(*times.groups()[:4])
        end = _ms(*times.groups()[4:])
        cues.append(_cue(start, end, block[times.end() :]))
        if len(cues) >= MAX_CUES:
            break
    if not cues:
        raise SrtError("no subtitle cue (a number, then 00:00:00,000 --> 00:00:00,033)")
    return sorted(cues, key=lambda cue: cue.start_ms)
