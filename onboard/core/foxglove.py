"""Foxglove's well-known messages (JSON encoding), for the flight log.

A flight log opened in Foxglove shows the video (``foxglove.CompressedImage``)
with its boxes (``foxglove.ImageAnnotations`` on the image's timestamp and
frame id), the vehicle on the map (``foxglove.LocationFix``) with each frame's
detections (``foxglove.LocationFixes``), and the confirmed tracks as labelled points on
the map (``foxglove.GeoJSON``). These are the JSON forms; their schemas are
``onboard/schemas/foxglove/*.json``, Foxglove's published ones. Times are integer
nanoseconds in, Foxglove's ``{sec, nsec}`` out. Pure: the JPEG bytes are passed in.
"""

from __future__ import annotations

import base64
import json
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from onboard.core.messages import SCHEMAS

#: Outline colours per class index (RGBA, 0–1), cycling.
PALETTE = (
    (0.12, 0.75, 0.35, 1.0),
    (0.95, 0.65, 0.10, 1.0),
    (0.20, 0.55, 0.95, 1.0),
    (0.90, 0.20, 0.30, 1.0),
    (0.70, 0.35, 0.90, 1.0),
)
POINTS_LINE_LOOP = 2
COVARIANCE_DIAGONAL_KNOWN = 2


def stamp(t_ns: int) -> Dict[str, int]:
    """Foxglove's time: whole seconds and nanoseconds."""
    seconds, nanoseconds = divmod(int(t_ns), 1_000_000_000)
    return {"sec": seconds, "nsec": nanoseconds}


def compressed_image(
    t_ns: int, frame_id: str, data: bytes, image_format: str = "jpeg"
) -> Dict[str, Any]:
    """A frame as Foxglove shows it; ``image_format`` "jpeg" or "png"."""
    return {
        "timestamp": stamp(t_ns),
        "frame_id": frame_id,
        "data": base64.b64encode(data).decode("ascii"),
        "format": image_format,
    }


def _colour(rgba: Tuple[float, float, float, float]) -> Dict[str, float]:
    return {"r": rgba[0], "g": rgba[1], "b": rgba[2], "a": rgba[3]}


def image_annotations(
    t_ns: int,
    boxes_xyxy: Sequence[Sequence[float]],
    labels: Sequence[str],
    class_indices: Sequence[int],
    scale: float = 1.0,
) -> Dict[str, Any]:
    """A box outline and a label per detection; ``scale`` maps native pixels to the logged
    image's (a decimated log may store smaller images)."""
    points: List[Dict[str, Any]] = []
    texts: List[Dict[str, Any]] = []
    for box, label, index in zip(boxes_xyxy, labels, class_indices):
        x0, y0, x1, y1 = (float(v) * scale for v in box)
        colour = _colour(PALETTE[int(index) % len(PALETTE)])
        points.append(
            {
                "timestamp": stamp(t_ns),
                "type": POINTS_LINE_LOOP,
                "points": [
                    {"x": x0, "y": y0},
                    {"x": x1, "y": y0},
                    {"x": x1, "y": y1},
                    {"x": x0, "y": y1},
                ],
                "outline_color": colour,
                "outline_colors": [],
                "fill_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0},
                "thickness": 2.0,
            }
        )
        texts.append(
            {
                "timestamp": stamp(t_ns),
                "position": {"x": x0, "y": max(0.0, y0 - 2.0)},
                "text": label,
                "font_size": 12.0,
                "text_color": colour,
                "background_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.5},
            }
        )
    return {"circles": [], "points": points, "texts": texts}


def location_fix(
    t_ns: int,
    frame_id: str,
    lat_deg: float,
    lon_deg: float,
    altitude_m: Optional[float],
    sigma_m: Optional[float],
) -> Dict[str, Any]:
    """A position on the map; ``sigma_m`` (horizontal 1-σ) becomes a diagonal covariance."""
    variance = 0.0 if sigma_m is None else float(sigma_m) ** 2
    return {
        "timestamp": stamp(t_ns),
        "frame_id": frame_id,
        "latitude": float(lat_deg),
        "longitude": float(lon_deg),
        "altitude": 0.0 if altitude_m is None else float(altitude_m),
        "position_covariance": [variance, 0.0, 0.0, 0.0, variance, 0.0, 0.0, 0.0, 0.0],
        "position_covariance_type": COVARIANCE_DIAGONAL_KNOWN if sigma_m is not None else 0,
    }


def location_fixes(
    t_ns: int,
    frame_id: str,
    lat_deg: Sequence[float],
    lon_deg: Sequence[float],
    sigma_m: Sequence[float],
) -> Dict[str, Any]:
    """A frame's georeferenced points as one ``foxglove.LocationFixes`` (NaN positions, the
    detections georeferencing withheld, are left out)."""
    return {
        "fixes": [
            location_fix(t_ns, frame_id, lat, lon, None, sigma)
            for lat, lon, sigma in zip(lat_deg, lon_deg, sigma_m)
            if lat == lat and lon == lon  # not NaN
        ]
    }


def tracks_geojson(tracks: Sequence[Mapping[str, Any]]) -> Dict[str, Any]:
    """The confirmed tracks (records of a ``tracks`` message) as a GeoJSON
    FeatureCollection of points, each named "class #id" (Foxglove's Map panel shows the
    name and the properties on hover); tracks without a ground position are left out."""
    features = [
        {
            "type": "Feature",
            # GeoJSON's order is longitude, latitude.
            "geometry": {"type": "Point", "coordinates": [t["lon_deg"], t["lat_deg"]]},
            "properties": {
                "name": f"{t['class']} #{t['track_id']}",
                "track_id": t["track_id"],
                "class": t["class"],
                "speed_mps": t["speed_mps"],
                "course_deg": t["course_deg"],
                "sigma_m": t["sigma_m"],
                "seen": t["seen"],
                "style": {"color": "#1fbf5a" if t["seen"] else "#b0b0b0"},
            },
        }
        for t in tracks
        if t["lat_deg"] is not None and t["lon_deg"] is not None
    ]
    collection = {"type": "FeatureCollection", "features": features}
    return {"geojson": json.dumps(collection, separators=(",", ":"))}


def vehicle_location(t_ns: int, vehicle: Mapping[str, Any]) -> Optional[Dict[str, Any]]:
    """The vehicle on the map from a message's ``vehicle`` part (its position and AMSL
    altitude); None where it has no position."""
    if vehicle.get("lat_deg") is None or vehicle.get("lon_deg") is None:
        return None
    return location_fix(
        t_ns, "vehicle", vehicle["lat_deg"], vehicle["lon_deg"], vehicle["altitude_amsl_m"], None
    )


#: A live ground station's Foxglove record: the flight log's topic, schema name, record.
Record = Tuple[str, str, Dict[str, Any]]


def live_records(topic: str, message: Mapping[str, Any], t_ns: int) -> List[Record]:
    """What the flight log holds of one Zenoh message, as a ground station can make it
    from the message alone, stamped ``t_ns`` (UTC): the message on ``/onboard/<topic>``;
    from a detections message the vehicle at the frame (``/vehicle/fix``) and the frame's
    georeferenced detections (``/detections/fixes``); from a tracks message the confirmed
    tracks on the map (``/tracks/geojson``); from a telemetry message the vehicle's ground
    track (``/vehicle/track``). An unknown topic gives nothing."""
    if topic not in SCHEMAS:
        return []
    records: List[Record] = [(f"/onboard/{topic}", SCHEMAS[topic], dict(message))]
    if topic == "detections":
        fix = vehicle_location(t_ns, message["vehicle"])
        if fix is not None:
            records.append(("/vehicle/fix", "foxglove.LocationFix", fix))
        boxes = message["detections"]
        located = [b for b in boxes if b.get("lat_deg") is not None]
        fixes = location_fixes(
            t_ns,
            "detection",
            [b["lat_deg"] for b in located],
            [b["lon_deg"] for b in located],
            [b["sigma_m"] for b in located],
        )
        records.append(("/detections/fixes", "foxglove.LocationFixes", fixes))
    elif topic == "tracks":
        records.append(("/tracks/geojson", "foxglove.GeoJSON", tracks_geojson(message["tracks"])))
    elif topic == "telemetry":
        fix = vehicle_location(t_ns, message["vehicle"])
        if fix is not None:
            records.append(("/vehicle/track", "foxglove.LocationFix", fix))
    return records


def _class_colour_index(name: str) -> int:
    """A class's colour from its name alone (a ground station has no model's indices)."""
    return sum(name.encode()) % len(PALETTE)


def live_image_records(
    image: Mapping[str, Any], detections: Optional[Mapping[str, Any]], t_ns: int
) -> List[Record]:
    """A frame's JPEG (an ``onboard.image/1`` message) as the log's ``/camera/image`` and,
    with the detections message of the same frame, its boxes as ``/camera/annotations``
    on the image's timestamp, scaled to it."""
    picture = compressed_image(t_ns, "camera", base64.b64decode(image["data"]), image["format"])
    records: List[Record] = [("/camera/image", "foxglove.CompressedImage", picture)]
    if detections is not None:
        boxes = detections["detections"]
        annotations = image_annotations(
            t_ns,
            [b["box_xyxy"] for b in boxes],
            [f"{b['class']} {b['score']:.2f}" for b in boxes],
            [_class_colour_index(b["class"]) for b in boxes],
            float(image["scale"]),
        )
        records.append(("/camera/annotations", "foxglove.ImageAnnotations", annotations))
    return records
