"""A photo's own camera and pose: EXIF and DJI's XMP, from bytes nobody vouches for."""

from __future__ import annotations

import struct

import pytest

from onboard.config import default_config
from onboard.core.gsd import ground_sample_distance
from onboard.core.photo_meta import photo_metadata, photo_pose
from tests.helpers import real_file


def test_a_real_dji_photo_says_its_camera_height_and_gimbal() -> None:
    # DJI_0012.JPG (jekhor/aerial-cars-dataset, CC-BY-SA): a Mavic Pro's nadir photo at 99 m.
    meta = photo_metadata(real_file("images/jekhor/DJI_0012.JPG").read_bytes())
    assert (meta.make, meta.model) == ("DJI", "FC220")
    assert meta.focal_length_mm == pytest.approx(4.73)
    assert meta.focal_length_35mm == 26.0
    assert meta.relative_altitude_m == pytest.approx(99.0)
    assert meta.gimbal_pitch_deg == pytest.approx(-90.0)
    assert meta.off_nadir_deg == pytest.approx(0.0, abs=1e-6)
    assert meta.sensor_width_mm() == (6.17, "the sensor table")
    assert meta.problems == ()
    # Its GSD as SOURCES.md computes it: 6.17 mm / 4.73 mm × 99 m / 4000 px = 3.2 cm/px.
    pose = photo_pose(meta, default_config().camera, (4000, 3000))
    assert pose.altitude_agl_m is not None
    gsd = ground_sample_distance(pose.camera, pose.altitude_agl_m, (4000, 3000))
    assert gsd.x_m_per_px == pytest.approx(0.0323, abs=1e-4)
    assert gsd.y_m_per_px == pytest.approx(gsd.x_m_per_px)  # square pixels


def test_an_oblique_dji_photo_is_off_nadir_by_its_gimbal() -> None:
    meta = photo_metadata(real_file("images/jekhor/DJI_0020.JPG").read_bytes())
    assert meta.gimbal_pitch_deg == pytest.approx(-49.0)
    assert meta.off_nadir_deg == pytest.approx(41.0)
    assert meta.relative_altitude_m == pytest.approx(119.7)


def _jpeg(*segments: bytes) -> bytes:
    body = b"".join(b"\xff\xe1" + struct.pack(">H", len(s) + 2) + s for s in segments)
    return b"\xff\xd8" + body + b"\xff\xda\x00\x02" + b"\x00" * 16


def _exif(focal: tuple, model: bytes = b"FC220\x00") -> bytes:
    """A little-endian EXIF: IFD0 with Make, Model and the EXIF IFD; FocalLength in it."""
    make = b"DJI\x00"
    ifd0_at, entries0 = 8, 3
    exif_at = ifd0_at + 2 + 12 * entries0 + 4
    data_at = exif_at + 2 + 12 * 1 + 4
    model_at, rational_at = data_at, data_at + len(model)
    tiff = b"II" + struct.pack("<HI", 42, ifd0_at) + struct.pack("<H", entries0)
    tiff += struct.pack("<HHI4s", 0x010F, 2, len(make), make)
    tiff += struct.pack("<HHII", 0x0110, 2, len(model), model_at)
    tiff += struct.pack("<HHII", 0x8769, 4, 1, exif_at) + struct.pack("<I", 0)
    tiff += struct.pack("<H", 1) + struct.pack("<HHII", 0x920A, 5, 1, rational_at)
    tiff += struct.pack("<I", 0) + model + struct.pack("<II", *focal)
    return b"Exif\x00\x00" + tiff


XMP = (
    b"http://ns.adobe.com/xap/1.0/\x00<x:xmpmeta>"
    b"<drone-dji:RelativeAltitude>+42.5</drone-dji:RelativeAltitude>"
    b' drone-dji:GimbalPitchDegree="-60.0"</x:xmpmeta>'
)


def test_exif_and_xmp_written_here_read_back() -> None:
    meta = photo_metadata(_jpeg(_exif((473, 100)), XMP))
    assert (meta.make, meta.model, meta.focal_length_mm) == ("DJI", "FC220", pytest.approx(4.73))
    assert meta.relative_altitude_m == 42.5  # the element form of XMP
    assert meta.off_nadir_deg == pytest.approx(30.0)


@pytest.mark.parametrize(
    ("data", "problem"),
    [
        (b"", None),
        (b"GIF89a...", None),
        (b"\xff\xd8\xff\xe1\xff\xff" + b"Exif\x00\x00II", None),  # a segment past the end
        (_jpeg(b"Exif\x00\x00II*\x00\xff\xff\xff\x7f"), "EXIF unreadable"),  # IFD outside
        (_jpeg(b"Exif\x00\x00XX"), "EXIF unreadable"),
        (_jpeg(_exif((473, 0))), None),  # a zero denominator: no focal length
        (_jpeg(_exif((10**9, 1))), "focal_length_mm"),  # out of physics
        (_jpeg(XMP.replace(b"+42.5", b"nan")), None),
        (_jpeg(XMP.replace(b"+42.5", b"99999")), "relative_altitude_m"),
    ],
)
def test_nothing_in_a_photo_is_trusted(data: bytes, problem: str) -> None:
    meta = photo_metadata(data)  # never raises
    assert meta.focal_length_mm is None or 0.5 <= meta.focal_length_mm <= 2000
    assert meta.relative_altitude_m is None or meta.relative_altitude_m < 10_000
    if problem is None:
        assert meta.problems == ()
    else:
        assert any(problem in p for p in meta.problems), meta.problems


def test_an_unknown_camera_falls_back_to_its_35mm_equivalent() -> None:
    meta = photo_metadata(_jpeg(_exif((473, 100), b"XYZ99\x00")))
    assert meta.sensor_width_mm() == (None, meta.sensor_width_mm()[1])
    with_35 = type(meta)(make="ACME", model="X1", focal_length_mm=4.73, focal_length_35mm=26.0)
    width, said = with_35.sensor_width_mm()
    assert width == pytest.approx(36.0 * 4.73 / 26.0)
    assert "35 mm equivalent" in said


def _exif_taken(taken: bytes, subsec: bytes, zone: bytes) -> bytes:
    """A little-endian EXIF whose EXIF IFD holds DateTimeOriginal, SubSecTimeOriginal and
    (where given) OffsetTimeOriginal."""
    entries = [(0x9003, taken), (0x9291, subsec)] + ([(0x9011, zone)] if zone else [])
    ifd0_at = 8
    exif_at = ifd0_at + 2 + 12 + 4
    data_at = exif_at + 2 + 12 * len(entries) + 4
    tiff = b"II" + struct.pack("<HI", 42, ifd0_at)
    tiff += struct.pack("<H", 1) + struct.pack("<HHII", 0x8769, 4, 1, exif_at)
    tiff += struct.pack("<I", 0) + struct.pack("<H", len(entries))
    data = b""
    for tag, text in entries:
        if len(text) <= 4:
            tiff += struct.pack("<HHI4s", tag, 2, len(text), text)
        else:
            tiff += struct.pack("<HHII", tag, 2, len(text), data_at + len(data))
            data += text
    return b"Exif\x00\x00" + tiff + struct.pack("<I", 0) + data


def test_the_capture_time_is_read_in_utc_where_the_zone_is_said() -> None:
    # 2016-11-12 23:46:51.20 UTC, written by a camera at UTC+11 (Canberra in summer).
    zoned = photo_metadata(_jpeg(_exif_taken(b"2016:11:13 10:46:51\x00", b"20\x00", b"+11:00\x00")))
    assert zoned.taken_utc_s == pytest.approx(1478994411.20)
    assert zoned.taken_zone_known
    # Without OffsetTimeOriginal the camera's clock is read as UTC, and said to be.
    bare = photo_metadata(_jpeg(_exif_taken(b"2016:11:12 23:46:51\x00", b"20\x00", b"")))
    assert bare.taken_utc_s == pytest.approx(1478994411.20)
    assert not bare.taken_zone_known
    broken = photo_metadata(_jpeg(_exif_taken(b"2016:13:45 99:00:00\x00", b"2\x00", b"")))
    assert broken.taken_utc_s is None
    assert any("DateTimeOriginal" in p for p in broken.problems)


def test_a_time_in_a_file_name_by_a_pattern() -> None:
    from onboard.core.photo_meta import time_from_name

    assert time_from_name("raw2016111223465120Z", "%Y%m%d%H%M%S%fZ") == pytest.approx(1478994411.20)
    assert time_from_name("IMG_20161112_234651+1100", "%Y%m%d_%H%M%S%z") == pytest.approx(
        1478994411.0 - 11 * 3600
    )
    assert time_from_name("DSC_0001", "%Y%m%d%H%M%S%fZ") is None
