"""What a drone photograph says of its own camera and pose: EXIF and DJI's XMP, read from bytes.

A DJI photo carries its height above the take-off point (XMP
``drone-dji:RelativeAltitude``), the gimbal's attitude relative to the horizon
(``GimbalPitchDegree``, ``GimbalRollDegree``, ``GimbalYawDegree``), and in
EXIF the camera's make and model, the real focal length (``FocalLength``,
tag 0x920A) and its 35 mm equivalent (0xA405). The sensor's width, which the
GSD needs, is in no tag: :data:`SENSOR_WIDTH_MM` keeps it by camera model, and
the 35 mm equivalent stands in for a model not in the table (36 mm across at
that focal length: a few per cent off for a 4:3 sensor, which the result says).

Nothing here trusts the bytes: a truncated or malformed segment, an offset
outside the data, a value out of physics — each leaves its field unknown and
names the problem in :attr:`PhotoMeta.problems`; nothing raises.

Pure: bytes in, a frozen value out.
"""

from __future__ import annotations

import datetime
import math
import re
import struct
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

from onboard.core.geometry import Quaternion, quat_from_euler_deg
from onboard.core.geometry import off_nadir_deg as off_nadir
from onboard.core.gsd import altitude_agl_m_for_gsd, camera_for_image
from onboard.sections import CameraConfig
from onboard.types import SizeWH

#: Sensor width (mm) by EXIF "Make Model", from the makers' published specifications.
SENSOR_WIDTH_MM: Dict[str, float] = {
    "DJI FC220": 6.17,  # Mavic Pro, 1/2.3"
    "DJI FC330": 6.17,  # Phantom 4, 1/2.3"
    "DJI FC300X": 6.17,  # Phantom 3 Professional, 1/2.3"
    "DJI FC300S": 6.17,  # Phantom 3 Advanced, 1/2.3"
    "DJI FC2103": 6.17,  # Mavic Air, 1/2.3"
    "DJI FC6310": 13.2,  # Phantom 4 Pro, 1"
    "DJI FC6310S": 13.2,  # Phantom 4 Pro V2.0, 1"
    "Hasselblad L1D-20c": 13.2,  # Mavic 2 Pro, 1"
}

#: The most segments of a JPEG looked at, and the most IFD entries read: bounds on work.
MAX_SEGMENTS = 64
MAX_ENTRIES = 512

_XMP_HEADER = b"http://ns.adobe.com/xap/1.0/\x00"
_EXIF_HEADER = b"Exif\x00\x00"
_DJI_FIELDS = {
    "RelativeAltitude": "relative_altitude_m",
    "GimbalPitchDegree": "gimbal_pitch_deg",
    "GimbalRollDegree": "gimbal_roll_deg",
    "GimbalYawDegree": "gimbal_yaw_deg",
}
#: What each pose value may be and still be physics (a photo's values are not trusted).
_LIMITS = {
    "relative_altitude_m": (-500.0, 10_000.0),
    "gimbal_pitch_deg": (-180.0, 180.0),
    "gimbal_roll_deg": (-180.0, 180.0),
    "gimbal_yaw_deg": (-360.0, 360.0),
    "focal_length_mm": (0.5, 2_000.0),
    "focal_length_35mm": (1.0, 5_000.0),
}


@dataclass(frozen=True)
class PhotoMeta:
    """A photo's camera and pose as its metadata says (None: not said, or not believable)."""

    make: Optional[str] = None
    model: Optional[str] = None
    focal_length_mm: Optional[float] = None
    focal_length_35mm: Optional[float] = None
    relative_altitude_m: Optional[float] = None
    gimbal_pitch_deg: Optional[float] = None
    gimbal_roll_deg: Optional[float] = None
    gimbal_yaw_deg: Optional[float] = None
    #: When it was taken (EXIF DateTimeOriginal with SubSecTimeOriginal), as UNIX seconds:
    #: UTC where OffsetTimeOriginal says the camera's zone, else the camera's clock read
    #: as UTC (``taken_zone_known`` False: the caller gives the camera's offset).
    taken_utc_s: Optional[float] = None
    taken_zone_known: bool = False
    #: What could not be read, one short phrase each.
    problems: Tuple[str, ...] = ()

    @property
    def camera_name(self) -> Optional[str]:
        """ "Make Model" as :data:`SENSOR_WIDTH_MM` keys it."""
        if self.model is None:
            return None
        return f"{self.make} {self.model}" if self.make else self.model

    def sensor_width_mm(self) -> Tuple[Optional[float], str]:
        """The sensor's width and where it came from: the table, else the 35 mm
        equivalent, else unknown."""
        name = self.camera_name
        if name is not None and name in SENSOR_WIDTH_MM:
            return SENSOR_WIDTH_MM[name], "the sensor table"
        if self.focal_length_mm is not None and self.focal_length_35mm is not None:
            width = 36.0 * self.focal_length_mm / self.focal_length_35mm
            return width, f"the 35 mm equivalent {self.focal_length_35mm:g} mm (±5 %)"
        return None, "unknown (no camera model in the table, no 35 mm equivalent)"

    def camera_to_ned(self) -> Optional[Quaternion]:
        """The camera's attitude from the gimbal's angles (relative to the horizon; yaw 0
        where not said: the ground plane does not depend on it); None without a pitch."""
        if self.gimbal_pitch_deg is None:
            return None
        return quat_from_euler_deg(
            self.gimbal_roll_deg or 0.0, self.gimbal_pitch_deg, self.gimbal_yaw_deg or 0.0
        )

    @property
    def off_nadir_deg(self) -> Optional[float]:
        """The camera axis from straight down (the gimbal's pitch −90: nadir)."""
        camera = self.camera_to_ned()
        return None if camera is None else off_nadir(camera)


def _segments(data: bytes) -> List[bytes]:
    """The APP1 payloads of a JPEG (EXIF, XMP), in order; [] for anything else."""
    if data[:2] != b"\xff\xd8":
        return []
    out = []
    at = 2
    for _ in range(MAX_SEGMENTS):
        if at + 4 > len(data) or data[at] != 0xFF:
            break
        marker = data[at + 1]
        if marker in (0xD9, 0xDA):  # end of image, start of scan: no metadata after
            break
        (length,) = struct.unpack(">H", data[at + 2 : at + 4])
        if length < 2 or at + 2 + length > len(data):
            break
        if marker == 0xE1:
            out.append(data[at + 4 : at + 2 + length])
        at += 2 + length
    return out


def _number(text: str) -> Optional[float]:
    try:
        value = float(text)
    except ValueError:
        return None
    return value if math.isfinite(value) else None


def _xmp_fields(xml: str) -> Dict[str, float]:
    found: Dict[str, float] = {}
    for tag, field in _DJI_FIELDS.items():
        match = re.search(
            rf'drone-dji:{tag}\s*=\s*"([^"]*)"|<drone-dji:{tag}>([^<]*)</drone-dji:{tag}>', xml
        )
        if match:
            value = _number((match.group(1) or match.group(2) or "").strip())
            if value is not None:
                found[field] = value
    return found


class _Tiff:
    """Bounded reads of one TIFF structure (EXIF's)."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.order = "<" if data[:2] == b"II" else ">"

    def unpack(self, fmt: str, at: int) -> Tuple[int, ...]:
        size = struct.calcsize(self.order + fmt)
        if at < 0 or at + size > len(self.data):
            raise ValueError(f"offset {at} outside the EXIF data")
        return struct.unpack(self.order + fmt, self.data[at : at + size])

    def entries(self, at: int) -> Dict[int, Tuple[int, int, int, int]]:
        """tag → (type, count, value field's offset, the value or offset it holds)."""
        (count,) = self.unpack("H", at)
        out = {}
        for index in range(min(count, MAX_ENTRIES)):
            base = at + 2 + 12 * index
            tag, kind, n = self.unpack("HHI", base)
            (value,) = self.unpack("I", base + 8)
            out[tag] = (kind, n, base + 8, value)
        return out

    def text(self, entry: Tuple[int, int, int, int]) -> Optional[str]:
        kind, n, field, value = entry
        if kind != 2 or n > 256:
            return None
        at = field if n <= 4 else value
        raw = bytes(self.unpack(f"{n}s", at)[0])
        return raw.split(b"\x00")[0].decode("ascii", "replace").strip() or None

    def rational(self, entry: Tuple[int, int, int, int]) -> Optional[float]:
        kind, _, _, value = entry
        if kind != 5:
            return None
        numerator, denominator = self.unpack("II", value)
        return numerator / denominator if denominator else None

    def short(self, entry: Tuple[int, int, int, int]) -> Optional[float]:
        kind, _, field, _ = entry
        if kind == 3:
            return float(self.unpack("H", field)[0])
        if kind == 4:
            return float(self.unpack("I", field)[0])
        return None


def _exif_fields(payload: bytes) -> Dict[str, object]:
    tiff = _Tiff(payload)
    if payload[:2] not in (b"II", b"MM") or tiff.unpack("H", 2)[0] != 42:
        raise ValueError("not a TIFF header")
    ifd0 = tiff.entries(tiff.unpack("I", 4)[0])
    found: Dict[str, object] = {}
    for tag, field in ((0x010F, "make"), (0x0110, "model")):
        if tag in ifd0:
            found[field] = tiff.text(ifd0[tag])
    if 0x8769 in ifd0:
        exif = tiff.entries(ifd0[0x8769][3])
        for tag, field in ((0x9003, "taken"), (0x9291, "taken_subsec"), (0x9011, "taken_zone")):
            if tag in exif:
                found[field] = tiff.text(exif[tag])
        if 0x920A in exif:
            found["focal_length_mm"] = tiff.rational(exif[0x920A])
        if 0xA405 in exif:
            found["focal_length_35mm"] = tiff.short(exif[0xA405])
    return found


def photo_metadata(data: bytes) -> PhotoMeta:
    """The camera and pose a JPEG's EXIF and XMP give (an empty value for any other file)."""
    fields: Dict[str, object] = {}
    problems: List[str] = []
    for payload in _segments(data):
        if payload.startswith(_EXIF_HEADER):
            try:
                fields.update(_exif_fields(payload[len(_EXIF_HEADER) :]))
            except (ValueError, struct.error) as error:
                problems.append(f"EXIF unreadable ({error})")
        elif payload.startswith(_XMP_HEADER):
            xml = payload[len(_XMP_HEADER) :].decode("utf-8", "replace")
            fields.update(_xmp_fields(xml))
    for name, (low, high) in _LIMITS.items():
        value = fields.get(name)
        if value is None:
            continue
        if not (isinstance(value, float) and low <= value <= high):
            problems.append(f"{name} {value} outside [{low:g}, {high:g}]")
            fields[name] = None
    taken_s, zone_known, problem = _taken(fields)
    if problem is not None:
        problems.append(problem)
    return PhotoMeta(
        taken_utc_s=taken_s,
        taken_zone_known=zone_known,
        make=_as_text(fields.get("make")),
        model=_as_text(fields.get("model")),
        focal_length_mm=_as_float(fields.get("focal_length_mm")),
        focal_length_35mm=_as_float(fields.get("focal_length_35mm")),
        relative_altitude_m=_as_float(fields.get("relative_altitude_m")),
        gimbal_pitch_deg=_as_float(fields.get("gimbal_pitch_deg")),
        gimbal_roll_deg=_as_float(fields.get("gimbal_roll_deg")),
        gimbal_yaw_deg=_as_float(fields.get("gimbal_yaw_deg")),
        problems=tuple(problems),
    )


def _taken(fields: Dict[str, object]) -> Tuple[Optional[float], bool, Optional[str]]:
    """(UNIX seconds, whether the zone was said, a problem) of EXIF's capture time."""
    text = _as_text(fields.get("taken"))
    if text is None:
        return None, False, None
    try:
        moment = datetime.datetime.strptime(text, "%Y:%m:%d %H:%M:%S")
    except ValueError:
        return None, False, f"DateTimeOriginal {text[:32]!r} is no time"
    subsec = _as_text(fields.get("taken_subsec")) or ""
    fraction = float(f"0.{subsec}") if subsec.isdigit() and len(subsec) <= 9 else 0.0
    zone = _as_text(fields.get("taken_zone"))
    offset_s = _zone_offset_s(zone) if zone else None
    utc = moment.replace(tzinfo=datetime.timezone.utc).timestamp() + fraction
    return utc - (offset_s or 0.0), offset_s is not None, None


def _zone_offset_s(zone: str) -> Optional[float]:
    """``+HH:MM`` or ``-HH:MM`` (EXIF's OffsetTime) in seconds; None for anything else."""
    match = re.fullmatch(r"([+-])(\d\d):(\d\d)", zone.strip())
    if match is None or int(match.group(2)) > 14 or int(match.group(3)) > 59:
        return None
    sign = 1.0 if match.group(1) == "+" else -1.0
    return sign * (int(match.group(2)) * 3600 + int(match.group(3)) * 60)


def time_from_name(name: str, pattern: str) -> Optional[float]:
    """The UTC time (UNIX seconds) a file name says by ``pattern`` (``strptime``'s codes;
    ``%f`` takes 1-6 digits: hundredths are ``%f`` too), matched at the first place in the
    name where it matches (a prefix such as ``raw`` is passed over); None where it
    nowhere does. A pattern with ``%z`` gives the zone; else the time is UTC."""
    for start in range(len(name)):
        try:
            moment = datetime.datetime.strptime(name[start:], pattern)
        except ValueError:
            continue
        if moment.tzinfo is None:
            moment = moment.replace(tzinfo=datetime.timezone.utc)
        return moment.timestamp()
    return None


def _as_text(value: object) -> Optional[str]:
    return value if isinstance(value, str) else None


def _as_float(value: object) -> Optional[float]:
    return float(value) if isinstance(value, float) else None


@dataclass(frozen=True)
class PhotoPose:
    """What one still is seen with: its camera (square pixels, its own size), its height
    above the ground (None: unknown), the camera's axis from straight down and its
    attitude, and in words where each came from."""

    camera: CameraConfig
    altitude_agl_m: Optional[float]
    off_nadir_deg: float
    camera_to_ned: Quaternion
    said: str


def photo_pose(
    meta: PhotoMeta,
    camera: CameraConfig,
    image_wh: SizeWH,
    altitude_agl_m: Optional[float] = None,
    gsd_m_per_px: Optional[float] = None,
    off_nadir_deg: Optional[float] = None,
) -> PhotoPose:
    """A still's pose: what the caller gives (a flag, a sidecar) first, then the photo's own
    metadata, then ``camera`` (made square-pixel for the image's size) and nadir. A GSD
    gives the altitude at which the camera sees it."""
    sensor_mm, sensor_from = meta.sensor_width_mm()
    said: List[str] = []
    if meta.focal_length_mm is not None and sensor_mm is not None:
        seen_by = camera_for_image(camera, image_wh, sensor_mm, meta.focal_length_mm)
        said.append(
            f"{meta.camera_name}, f {meta.focal_length_mm:g} mm, sensor {sensor_mm:.2f} mm "
            f"wide from {sensor_from}"
        )
    else:
        seen_by = camera_for_image(camera, image_wh)
    altitude_m = altitude_agl_m
    if gsd_m_per_px is not None:
        altitude_m = altitude_agl_m_for_gsd(seen_by, gsd_m_per_px, image_wh)
        said.append(f"GSD {gsd_m_per_px:g} m/px")
    elif altitude_m is None and meta.relative_altitude_m is not None:
        altitude_m = meta.relative_altitude_m
        said.append(f"{altitude_m:g} m above take-off (the photo's XMP)")
    camera_q = None
    if off_nadir_deg is None and meta.gimbal_pitch_deg is not None:
        camera_q = meta.camera_to_ned()
        said.append(f"gimbal pitch {meta.gimbal_pitch_deg:g}° (the photo's XMP)")
    if camera_q is None:
        axis = 0.0 if off_nadir_deg is None else off_nadir_deg
        camera_q = quat_from_euler_deg(0.0, axis - 90.0, 0.0)
    return PhotoPose(seen_by, altitude_m, off_nadir(camera_q), camera_q, "; ".join(said))
