"""What the operator's video shows over each frame: the boxes and a heads-up line.

The annotated video ([video_out], onboard/adapters/video_out.py) draws, on every
frame it sends, each detection's box with its class, score and confirmed track,
and one line saying which expert saw the frame, from what height above the
ground and at what angle from straight down — what the operator needs to judge
the boxes. This module lays that out in the output picture's pixels (the frame
shrunk to fit the stream's size, centred, bars around it); the adapter only
draws what it is given. Pure: numbers and strings in, a frozen layout out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence, Tuple

from onboard.core.foxglove import PALETTE

#: A colour as OpenCV draws it: blue, green, red, 0-255.
BGR = Tuple[int, int, int]


@dataclass(frozen=True)
class Fit:
    """How a frame sits in the output picture: shrunk (or grown) by ``scale`` to
    ``size_wh``, its top-left corner at ``offset_xy``; the rest is black bars."""

    scale: float
    size_wh: Tuple[int, int]
    offset_xy: Tuple[int, int]

    def point(self, x: float, y: float) -> Tuple[int, int]:
        """A frame pixel's place in the output picture, rounded."""
        return (
            round(x * self.scale) + self.offset_xy[0],
            round(y * self.scale) + self.offset_xy[1],
        )


def fit(frame_wh: Tuple[int, int], output_wh: Tuple[int, int]) -> Fit:
    """The largest picture of the frame that fits ``output_wh`` with its aspect kept,
    centred. Raises ValueError for an empty size."""
    (fw, fh), (ow, oh) = frame_wh, output_wh
    if min(fw, fh, ow, oh) <= 0:
        raise ValueError(f"cannot fit a {fw} x {fh} frame into {ow} x {oh}")
    scale = min(ow / fw, oh / fh)
    w = min(ow, max(1, round(fw * scale)))
    h = min(oh, max(1, round(fh * scale)))
    return Fit(scale, (w, h), ((ow - w) // 2, (oh - h) // 2))


@dataclass(frozen=True)
class OverlayBox:
    """One detection as drawn: corners in output pixels, its colour and its label."""

    top_left: Tuple[int, int]
    bottom_right: Tuple[int, int]
    colour_bgr: BGR
    label: str


@dataclass(frozen=True)
class Overlay:
    """Everything drawn over one frame, in the output picture's pixels."""

    boxes: Tuple[OverlayBox, ...]
    hud: str


def class_colour(class_index: int) -> BGR:
    """The colour of a class, the one the flight log's annotations use (Foxglove's)."""
    r, g, b, _ = PALETTE[int(class_index) % len(PALETTE)]
    return (round(b * 255), round(g * 255), round(r * 255))


def box_label(name: str, score: float, track_id: Optional[int]) -> str:
    """``car 0.87 #12``: class, score and the confirmed track (none: no ``#``)."""
    label = f"{name} {score:.2f}"
    return label if track_id is None else f"{label} #{track_id}"


def hud_line(
    frame_index: int,
    expert: str,
    altitude_agl_m: Optional[float],
    off_nadir_deg: Optional[float],
    detections: int,
) -> str:
    """The heads-up line: frame, expert, height above ground, angle from nadir, count
    (an unknown value is ``?``, never a guess)."""

    def known(value: Optional[float], unit: str, digits: int) -> str:
        if value is None or not math.isfinite(value):
            return "?"
        return f"{value:.{digits}f} {unit}"

    return (
        f"#{frame_index}  {expert}  AGL {known(altitude_agl_m, 'm', 1)}  "
        f"off-nadir {known(off_nadir_deg, 'deg', 0)}  {detections} found"
    )


def overlay(
    placement: Fit,
    boxes_xyxy: Sequence[Sequence[float]],
    labels: Sequence[str],
    class_indices: Sequence[int],
    hud: str,
) -> Overlay:
    """The boxes (frame pixels, x1 y1 x2 y2) placed in the output picture, each kept
    inside the frame's part of it; a box with a coordinate that is not finite is left
    out (it has no place to be drawn)."""
    (w, h), (ox, oy) = placement.size_wh, placement.offset_xy
    placed = []
    for box, label, index in zip(boxes_xyxy, labels, class_indices):
        if not all(math.isfinite(float(v)) for v in box):
            continue
        x0, y0 = placement.point(float(box[0]), float(box[1]))
        x1, y1 = placement.point(float(box[2]), float(box[3]))
        x0, x1 = (min(max(v, ox), ox + w - 1) for v in (min(x0, x1), max(x0, x1)))
        y0, y1 = (min(max(v, oy), oy + h - 1) for v in (min(y0, y1), max(y0, y1)))
        placed.append(OverlayBox((x0, y0), (x1, y1), class_colour(index), label))
    return Overlay(tuple(placed), hud)
