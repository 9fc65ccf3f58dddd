"""DJI's subtitle telemetry in its firmware styles (the lines as DJI writes them, quoted
from public samples: JuanIrache/DJI_SRT_Parser's samples, DJI Mini 3/Mavic 3 files)."""

from __future__ import annotations

import pytest

from onboard.core.dji_srt import SrtError, is_srt, parse_srt

MINI3 = (
    "1\n00:00:00,000 --> 00:00:00,033\n"
    '<font size="28">FrameCnt: 1, DiffTime: 33ms\n'
    "2024-08-07 12:34:24.380\n"
    "[iso: 100] [shutter: 1/3200.0] [fnum: 1.7] [ev: 0] [color_md: default] "
    "[focal_len: 24.00] [latitude: 69.189116] [longitude: 35.259334] "
    "[rel_alt: 1.100 abs_alt: -2.927] [ct: 5310] </font>\n"
)
AIR2S = (
    "1\n00:00:00,000 --> 00:00:00,033\n"
    '<font size="36">SrtCnt : 1, DiffTime : 33ms\n'
    "2022-08-07 13:40:40,774,808\n"
    "[iso : 100] [shutter : 1/80.0] [fnum : 280] [ev : 0] [ct : 5744] [color_md : default] "
    "[focal_len : 240] [latitude: 41.424724] [longitude: 2.234156] "
    "[altitude: 117.000000] </font>\n"
)
PHANTOM4 = (
    "1\n00:00:01,000 --> 00:00:02,000\n"
    "HOME(131.1660,-25.2088) 2017.07.29 15:18:50\n"
    "GPS(131.1660,-25.2088,14) BAROMETER:1.9\n"
    "ISO:100 Shutter:60 EV: Fnum:2.2 \n"
)
MATRICE300 = (
    "5\n00:00:04,000 --> 00:00:05,000\n"
    "2022.06.21 16:06:21\n"
    "GPS(36.6146,-6.1120,0.0M) BAROMETER:4.1M\n"
)
GIMBAL = (
    "1\n00:00:00,000 --> 00:00:00,033\n"
    '<font size="28">FrameCnt: 1, DiffTime: 33ms\n'
    "2024-03-02 10:00:00.000\n"
    "[latitude: 48.52160] [longitude: 9.05760] [rel_alt: 80.000 abs_alt: 480.000] "
    "[gb_yaw: -95.4 gb_pitch: -90.0 gb_roll: 0.0] </font>\n"
)


def test_each_firmware_style_gives_what_it_holds_and_nothing_more() -> None:
    (mini3,) = parse_srt(MINI3)
    assert (mini3.start_ms, mini3.end_ms) == (0, 33)
    assert (mini3.lat_deg, mini3.lon_deg) == (69.189116, 35.259334)
    assert (mini3.relative_m, mini3.amsl_m) == (1.1, -2.927)
    assert mini3.clock_s == pytest.approx(1723034064.380)
    assert mini3.gimbal_deg is None
    (air,) = parse_srt(AIR2S)
    assert (air.lat_deg, air.lon_deg, air.amsl_m) == (41.424724, 2.234156, 117.0)
    assert air.relative_m is None  # one altitude, above sea level
    assert air.clock_s == pytest.approx(1659879640.774808)
    (phantom,) = parse_srt(PHANTOM4)
    # Longitude first in this style (131 E, 25 S: Uluru), the third number satellites.
    assert (phantom.lat_deg, phantom.lon_deg) == (-25.2088, 131.166)
    assert (phantom.relative_m, phantom.amsl_m) == (1.9, None)
    assert phantom.start_ms == 1000
    (matrice,) = parse_srt(MATRICE300)
    # Latitude first here (36 N, 6 W: Cadiz), an altitude with its M: 0.0 is none.
    assert (matrice.lat_deg, matrice.lon_deg) == (36.6146, -6.112)
    assert (matrice.relative_m, matrice.amsl_m) == (4.1, None)
    (gimbal,) = parse_srt(GIMBAL)
    assert gimbal.gimbal_deg == (0.0, -90.0, -95.4)


def test_a_file_of_another_kind_is_no_srt() -> None:
    assert is_srt(MINI3.encode())
    assert is_srt(b"\xef\xbb\xbf" + PHANTOM4.encode())
    assert not is_srt(b"\xfe\x09...")
    with pytest.raises(SrtError, match="no subtitle cue"):
        parse_srt("just some text\nand more")
    # Nothing out of physics is taken: a latitude of 200 is no position.
    (bad,) = parse_srt(MINI3.replace("69.189116", "200.0"))
    assert (bad.lat_deg, bad.lon_deg) == (None, None)
