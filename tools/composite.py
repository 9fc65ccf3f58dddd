"""Training frames on real ground: a real orthophoto at the frame's GSD, with vehicles laid on it.

The synthetic world (``onboard/sim``) gives exact geometry but not the look
of the ground: a detector trained on it alone finds cars in real tree
canopy. :func:`compose` makes a nadir frame from a real photograph
(:mod:`tools.real_imagery`) resampled to the frame's ground sample distance,
rotated and recoloured (season, light, haze, sensor), and — unless the frame
is a hard negative — lays car parks, roads and scattered objects on it:
vehicles with real dimensions and real variety (body colours, windscreens,
sunroofs, roof racks, vans, 12 m buses, trucks with trailers, their shadows),
people, and the things a detector confuses with vehicles (shipping
containers, parked trailers, benches, roofs with their plant, road
markings). Every box is the exact footprint of an object at the frame's GSD.
Half the frames on real ground are **town**: building blocks seen from above
(pitched and flat roofs with rows of roof windows, dormers, chimneys, solar
panels, air-conditioning units, the façade leaning out beside the roof with
its rows of windows, the building's shadow), paved squares with round planters,
benches, bollards and kiosks, and zebra crossings on the roads — what real
nadir photographs of towns are made of and the countryside photographs under
them are not. Long vehicles have their real lengths: 12 m buses, 18 m
articulated buses, 24–32 m trams, 15–16.5 m semitrailers.
Deterministic for a given ``random.Random``.
"""

from __future__ import annotations

import dataclasses
import math
import random
from typing import List, Optional, Sequence, Tuple

import cv2
import numpy as np
from numpy.typing import NDArray

Colour = Tuple[int, int, int]  # BGR

#: Real body colours by share (white, black, grey and silver are most cars).
BODY_COLOURS: Tuple[Tuple[Colour, float], ...] = (
    ((235, 235, 235), 0.24),
    ((25, 25, 28), 0.19),
    ((128, 128, 130), 0.16),
    ((185, 185, 190), 0.12),
    ((40, 40, 170), 0.08),
    ((150, 70, 30), 0.08),
    ((60, 100, 60), 0.03),
    ((30, 120, 210), 0.03),
    ((40, 40, 90), 0.03),
    ((60, 170, 220), 0.02),
    ((200, 190, 160), 0.02),
)
GLASS: Colour = (38, 34, 30)
ASPHALT: Colour = (88, 88, 90)
#: class: ((length min, max), (width min, max)) in metres.
SIZES_M = {
    "car": ((3.8, 4.9), (1.7, 1.9)),
    "van": ((4.9, 6.0), (1.9, 2.1)),
    "bus": ((10.5, 13.5), (2.45, 2.55)),
    "truck": ((7.0, 9.5), (2.4, 2.55)),
    "semitrailer": ((15.0, 16.5), (2.45, 2.55)),
    "articulated": ((17.5, 18.75), (2.5, 2.55)),
    "tram": ((24.0, 32.0), (2.3, 2.65)),
    "person": ((0.45, 0.6), (0.35, 0.5)),
}
#: What each kind is labelled as (buses, trams and trucks with trailers are trucks).
LABEL = {
    "car": "car",
    "van": "van",
    "bus": "truck",
    "truck": "truck",
    "semitrailer": "truck",
    "articulated": "truck",
    "tram": "truck",
    "person": "person",
}


@dataclasses.dataclass(frozen=True)
class Placed:
    """One labelled object in the frame: its class and footprint box [x0, y0, x1, y1] (px)."""

    label: str
    box_xyxy: Tuple[float, float, float, float]


@dataclasses.dataclass(frozen=True)
class Light:
    """The sun's direction in the image (unit x, y) and shadow length per metre of height."""

    direction: Tuple[float, float]
    shadow_per_m: float


def _pick_colour(rng: random.Random) -> Colour:
    colours, weights = zip(*BODY_COLOURS)
    base = rng.choices(colours, weights)[0]
    return tuple(int(np.clip(c + rng.gauss(0, 8), 0, 255)) for c in base)  # type: ignore[return-value]


def _shade(colour: Colour, factor: float) -> Colour:
    return tuple(int(np.clip(c * factor, 0, 255)) for c in colour)  # type: ignore[return-value]


def _rect(
    centre: Tuple[float, float], heading: float, along: Tuple[float, float], half_w: float
) -> NDArray[np.float64]:
    """A rectangle in pixels, from ``along`` = (start, end) on the length axis, ±half_w across."""
    c, s = math.cos(heading), math.sin(heading)
    (a0, a1), cx, cy = along, centre[0], centre[1]
    local = [(a0, -half_w), (a1, -half_w), (a1, half_w), (a0, half_w)]
    return np.array([(cx + a * c - b * s, cy + a * s + b * c) for a, b in local])


class Canvas:
    """The frame being composed, with anti-aliased sub-pixel polygon filling."""

    SHIFT = 4  # fractional bits of the polygon coordinates

    def __init__(self, image: NDArray[np.uint8]) -> None:
        self.image = image
        self.height, self.width = image.shape[:2]

    def fill(self, polygon: NDArray[np.float64], colour: Colour) -> None:
        points = np.round(polygon * (1 << self.SHIFT)).astype(np.int32)
        cv2.fillPoly(self.image, [points], colour, cv2.LINE_AA, self.SHIFT)

    def darken(self, polygon: NDArray[np.float64], factor: float) -> None:
        """Multiply what is under the polygon: a shadow keeps the texture it falls on."""
        x0, y0 = np.floor(polygon.min(axis=0)).astype(int) - 1
        x1, y1 = np.ceil(polygon.max(axis=0)).astype(int) + 2
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, self.width), min(y1, self.height)
        if x1 <= x0 or y1 <= y0:
            return
        mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
        points = np.round((polygon - (x0, y0)) * (1 << self.SHIFT)).astype(np.int32)
        cv2.fillPoly(mask, [points], (255,), cv2.LINE_AA, self.SHIFT)
        weight = 1.0 - (1.0 - factor) * (mask.astype(np.float32) / 255.0)[..., None]
        patch = self.image[y0:y1, x0:x1].astype(np.float32) * weight
        self.image[y0:y1, x0:x1] = patch.astype(np.uint8)


def _shadow(
    canvas: Canvas, footprint: NDArray[np.float64], height_m: float, gsd: float, light: Light
) -> None:
    dx, dy = light.direction
    offset = np.array([dx, dy]) * light.shadow_per_m * height_m / gsd
    hull = cv2.convexHull(np.vstack([footprint, footprint + offset]).astype(np.float32))
    canvas.darken(hull.reshape(-1, 2).astype(np.float64), 0.5)


def draw_vehicle(
    canvas: Canvas,
    kind: str,
    centre: Tuple[float, float],
    heading: float,
    gsd: float,
    light: Light,
    rng: random.Random,
) -> Placed:
    """One vehicle of ``kind`` seen from above; returns its label and footprint box."""
    (l0, l1), (w0, w1) = SIZES_M[kind]
    length, width = rng.uniform(l0, l1) / gsd, rng.uniform(w0, w1) / gsd
    half_l, half_w = length / 2, width / 2
    footprint = _rect(centre, heading, (-half_l, half_l), half_w)
    height_m = {"car": 1.5, "van": 2.0, "person": 1.7}.get(kind, 3.2)
    _shadow(canvas, footprint, height_m, gsd, light)
    body = _pick_colour(rng)
    if kind == "person":
        canvas.fill(footprint, _shade(body, 0.9))
        head = _rect(centre, heading, (-half_l * 0.35, half_l * 0.35), half_w * 0.45)
        canvas.fill(head, rng.choice([(40, 50, 70), (30, 30, 30), (120, 150, 190)]))
    elif kind in ("car", "van"):
        # Bonnet at +length; windscreen, roof, rear window; a van's roof is long.
        canvas.fill(footprint, _shade(body, 0.85))
        inner = half_w * 0.86
        front_glass = (0.18, 0.32) if kind == "car" else (0.36, 0.46)
        rear_glass = (-0.40, -0.30) if kind == "car" else (-0.49, -0.45)
        canvas.fill(
            _rect(centre, heading, (front_glass[0] * length, front_glass[1] * length), inner),
            GLASS,
        )
        canvas.fill(
            _rect(centre, heading, (rear_glass[0] * length, rear_glass[1] * length), inner), GLASS
        )
        roof = (rear_glass[1] * length, front_glass[0] * length)
        canvas.fill(_rect(centre, heading, roof, half_w * 0.8), _shade(body, 1.08))
        extra = rng.random()
        if extra < 0.2:  # sunroof or panoramic roof
            mid = (roof[0] + roof[1]) / 2
            canvas.fill(
                _rect(centre, heading, (mid - 0.15 * length, mid + 0.12 * length), half_w * 0.5),
                GLASS,
            )
        elif extra < 0.3:  # roof rack: two bars
            for at in (0.3, 0.7):
                a = roof[0] + at * (roof[1] - roof[0])
                canvas.fill(
                    _rect(centre, heading, (a - 0.02 * length, a + 0.02 * length), half_w * 0.9),
                    (30, 30, 30),
                )
    elif kind in ("bus", "articulated", "tram"):
        canvas.fill(footprint, body)
        for _ in range(rng.randint(1, 3 if kind == "bus" else 5)):  # air-conditioning units
            a = rng.uniform(-0.4, 0.4) * length
            canvas.fill(
                _rect(centre, heading, (a - 1.0 / gsd, a + 1.0 / gsd), half_w * 0.7),
                (200, 200, 205),
            )
        # The joints' bellows: one at 60 % of an articulated bus, every 6–9 m of a tram.
        section = length * 0.4 if kind == "articulated" else rng.uniform(6.0, 9.0) / gsd
        for k in range(1, int(length / section) + 1):
            a = half_l - k * section
            if a - 0.3 / gsd > -half_l:
                canvas.fill(
                    _rect(centre, heading, (a - 0.3 / gsd, a + 0.3 / gsd), half_w * 0.97),
                    (35, 35, 38),
                )
        if kind == "tram":  # the pantograph on the roof
            canvas.fill(_rect(centre, heading, (-1.0 / gsd, 1.0 / gsd), 0.05 / gsd), (20, 20, 20))
    else:  # a truck: cab at the front, box body or trailer behind a gap
        cab = 2.3 / gsd
        canvas.fill(_rect(centre, heading, (half_l - cab, half_l), half_w * 0.95), body)
        canvas.fill(
            _rect(centre, heading, (half_l - cab * 0.55, half_l - cab * 0.25), half_w * 0.8),
            GLASS,
        )
        cargo = rng.choice([(235, 235, 235), (190, 190, 190), (40, 40, 160), (40, 110, 200)])
        canvas.fill(_rect(centre, heading, (-half_l, half_l - cab - 0.5 / gsd), half_w), cargo)
    x0, y0 = footprint.min(axis=0)
    x1, y1 = footprint.max(axis=0)
    return Placed(LABEL[kind], (float(x0), float(y0), float(x1), float(y1)))


def draw_distractor(
    canvas: Canvas,
    centre: Tuple[float, float],
    gsd: float,
    light: Light,
    rng: random.Random,
    kind: str = "",
) -> NDArray[np.float64]:
    """Something that is none of the classes but looks like one to a detector (``kind``, or
    one drawn at random). Returns its footprint (px)."""
    heading = rng.uniform(-math.pi, math.pi)
    kind = kind or rng.choice(("container", "container", "trailer", "bench", "roof", "marking"))
    if kind == "container":  # 20 or 40 ft, 2.44 m wide: the size of a truck
        length = rng.choice((6.06, 12.19)) / gsd
        footprint = _rect(centre, heading, (-length / 2, length / 2), 1.22 / gsd)
        _shadow(canvas, footprint, 2.6, gsd, light)
        colour = rng.choice([(40, 60, 170), (60, 120, 40), (160, 90, 30), (30, 130, 200)])
        canvas.fill(footprint, colour)
        for k in range(1, int(length * gsd / 0.6)):  # corrugation
            a = -length / 2 + k * 0.6 / gsd
            canvas.fill(_rect(centre, heading, (a, a + 0.1 / gsd), 1.2 / gsd), _shade(colour, 0.8))
    elif kind == "trailer":  # a small unhitched trailer: a car's width, no glass
        length = rng.uniform(2.5, 4.0) / gsd
        footprint = _rect(centre, heading, (-length / 2, length / 2), 0.8 / gsd)
        _shadow(canvas, footprint, 0.9, gsd, light)
        canvas.fill(footprint, rng.choice([(150, 150, 150), (60, 60, 60), (200, 200, 200)]))
    elif kind == "bench":
        footprint = _rect(centre, heading, (-0.9 / gsd, 0.9 / gsd), 0.28 / gsd)
        _shadow(canvas, footprint, 0.5, gsd, light)
        canvas.fill(footprint, (40, 70, 110))
    elif kind == "roof":  # a building's roof with its plant (fans, ducts, skylights)
        half = rng.uniform(4.0, 12.0) / gsd
        footprint = _rect(centre, heading, (-half, half), half * rng.uniform(0.5, 1.0))
        _shadow(canvas, footprint, rng.uniform(3.0, 8.0), gsd, light)
        canvas.fill(footprint, rng.choice([(60, 60, 150), (120, 120, 125), (170, 170, 170)]))
        for _ in range(rng.randint(1, 5)):
            a, b = rng.uniform(-0.6, 0.6) * half, rng.uniform(-0.3, 0.3) * half
            unit = (centre[0] + a, centre[1] + b)
            canvas.fill(_rect(unit, heading, (-0.9 / gsd, 0.9 / gsd), 0.7 / gsd), (210, 210, 215))
    else:  # a painted arrow or stop line
        footprint = _rect(centre, heading, (-2.5 / gsd, 2.5 / gsd), 0.12 / gsd)
        canvas.fill(footprint, (225, 225, 225))
        canvas.fill(_rect(centre, heading, (1.5 / gsd, 2.5 / gsd), 0.5 / gsd), (225, 225, 225))
    return footprint


#: Roofs by material (BGR): terracotta, slate, sheet metal, tar, gravel, white membrane.
ROOFS: Tuple[Colour, ...] = (
    (60, 85, 175),
    (50, 70, 140),
    (85, 85, 90),
    (150, 150, 155),
    (55, 55, 58),
    (160, 170, 175),
    (215, 215, 215),
)
#: Walls: render white, cream, ochre, grey, brick.
WALLS: Tuple[Colour, ...] = (
    (225, 228, 230),
    (170, 210, 225),
    (90, 160, 205),
    (160, 160, 160),
    (60, 80, 150),
)
#: Paving of squares and pavements: light stone, concrete, beige, red brick.
PAVING: Tuple[Colour, ...] = ((185, 195, 200), (150, 150, 150), (150, 180, 200), (90, 100, 150))


def _grid(
    canvas: Canvas,
    centre: Tuple[float, float],
    heading: float,
    extent: Tuple[Tuple[float, float], Tuple[float, float]],
    cell: Tuple[float, float],
    size: Tuple[float, float],
    colour: Colour,
) -> None:
    """Rows of ``size`` rectangles every ``cell`` (px) over ``extent`` (along, across), the
    way windows sit on a façade and panels on a roof."""
    (a0, a1), (b0, b1) = extent
    c, s = math.cos(heading), math.sin(heading)
    a = a0 + (cell[0] - size[0]) / 2
    while a + size[0] <= a1:
        b = b0 + (cell[1] - size[1]) / 2
        while b + size[1] <= b1:
            mid = b + size[1] / 2
            at = (centre[0] - mid * s, centre[1] + mid * c)
            canvas.fill(_rect(at, heading, (a, a + size[0]), size[1] / 2), colour)
            b += cell[1]
        a += cell[0]


def draw_building(
    canvas: Canvas, centre: Tuple[float, float], gsd: float, light: Light, rng: random.Random
) -> List[NDArray[np.float64]]:
    """A building block from above: its shadow, the façade that leans out beside the roof
    (a nadir camera sees the walls of what is off its axis), the roof and its fixtures.
    Returns the polygons it covers (px: roof, façade), where no vehicle can stand."""
    heading = rng.uniform(-math.pi, math.pi)
    half_l = rng.uniform(6.0, 25.0) / gsd
    half_d = rng.uniform(4.0, 9.0) / gsd
    height_m = rng.uniform(6.0, 25.0)
    roof = _rect(centre, heading, (-half_l, half_l), half_d)
    _shadow(canvas, roof, height_m, gsd, light)
    # The façade: a strip beside one long side, as wide as the lean (0.5–6 m), windows in rows.
    lean = rng.uniform(0.5, 6.0) / gsd
    side = rng.choice((-1.0, 1.0))
    c, s = math.cos(heading), math.sin(heading)
    shift = side * (half_d + lean / 2)
    wall_at = (centre[0] - shift * s, centre[1] + shift * c)
    wall = rng.choice(WALLS)
    facade = _rect(wall_at, heading, (-half_l, half_l), lean / 2)
    canvas.fill(facade, wall)
    window = rng.choice([(40, 40, 45), (90, 80, 70), (200, 200, 190)])
    # A storey of 2.8–3.4 m, seen foreshortened: the lean is the whole height's projection.
    storey = rng.uniform(2.8, 3.4) / height_m * lean
    _grid(
        canvas,
        wall_at,
        heading,
        ((-half_l, half_l), (-lean / 2, lean / 2)),
        (rng.uniform(2.5, 4.0) / gsd, storey),
        (rng.uniform(1.0, 1.5) / gsd, storey * 0.5),
        window,
    )
    material = rng.choice(ROOFS)
    pitched = rng.random() < 0.6
    canvas.fill(roof, material)
    if pitched:  # the half turned from the sun is darker; the ridge a line
        lit = 1.0 if (light.direction[0] * -s + light.direction[1] * c) < 0 else -1.0
        far = _rect(
            (centre[0] + lit * half_d / 2 * s, centre[1] - lit * half_d / 2 * c),
            heading,
            (-half_l, half_l),
            half_d / 2,
        )
        canvas.fill(far, _shade(material, rng.uniform(0.65, 0.85)))
        canvas.fill(_rect(centre, heading, (-half_l, half_l), 0.12 / gsd), _shade(material, 0.6))
    else:  # a flat roof's parapet
        for b in (-1.0, 1.0):
            at = (
                centre[0] - b * (half_d - 0.2 / gsd) * s,
                centre[1] + b * (half_d - 0.2 / gsd) * c,
            )
            canvas.fill(_rect(at, heading, (-half_l, half_l), 0.2 / gsd), _shade(material, 1.2))
    for _ in range(rng.randint(2, 6)):
        fixture = rng.choice(("windows", "dormers", "chimneys", "solar", "units", "hatch"))
        along = rng.uniform(-0.8, 0.3) * half_l
        span = (along, min(half_l * 0.9, along + rng.uniform(0.3, 1.0) * half_l))
        across = rng.uniform(-0.8, 0.2) * half_d
        band = (across, min(half_d * 0.85, across + rng.uniform(0.2, 0.7) * half_d))
        if fixture == "windows":  # roof windows in a row, glass dark or lit by the sky
            glass = rng.choice([(45, 40, 35), (80, 70, 60), (215, 215, 220)])
            size = (rng.uniform(0.8, 1.4) / gsd, rng.uniform(1.0, 1.6) / gsd)
            cell = (size[0] + rng.uniform(0.5, 2.5) / gsd, size[1] + rng.uniform(1.0, 3.0) / gsd)
            _grid(canvas, centre, heading, (span, band), cell, size, glass)
        elif fixture == "dormers":  # a dormer: a little roof of its own, its face a window
            for k in range(rng.randint(1, 5)):
                a = span[0] + k * rng.uniform(3.0, 5.0) / gsd
                if a > half_l * 0.85:
                    break
                mid = (band[0] + band[1]) / 2
                at = (centre[0] - mid * s, centre[1] + mid * c)
                box = _rect(at, heading, (a, a + rng.uniform(1.5, 3.0) / gsd), 1.0 / gsd)
                _shadow(canvas, box, 1.2, gsd, light)
                canvas.fill(box, _shade(material, rng.uniform(0.9, 1.25)))
                canvas.fill(_rect(at, heading, (a, a + 0.4 / gsd), 0.7 / gsd), (45, 40, 35))
        elif fixture == "chimneys":
            for _ in range(rng.randint(1, 4)):
                at = (
                    centre[0] + rng.uniform(-0.8, 0.8) * half_l * c,
                    centre[1] + rng.uniform(-0.8, 0.8) * half_l * s,
                )
                box = _rect(at, heading, (-0.4 / gsd, 0.4 / gsd), rng.uniform(0.3, 0.6) / gsd)
                _shadow(canvas, box, rng.uniform(1.0, 2.0), gsd, light)
                canvas.fill(box, rng.choice([(60, 70, 140), (120, 120, 120), (40, 40, 40)]))
        elif fixture == "solar":  # 1.0 × 1.7 m panels in rows, dark blue with light seams
            _grid(
                canvas,
                centre,
                heading,
                (span, band),
                (1.05 / gsd, 1.75 / gsd),
                (1.0 / gsd, 1.7 / gsd),
                rng.choice([(70, 35, 20), (40, 30, 25), (90, 60, 40)]),
            )
        elif fixture == "units":  # air conditioning, fans, lift housings
            for _ in range(rng.randint(1, 6)):
                at = (
                    centre[0]
                    + rng.uniform(-0.8, 0.8) * half_l * c
                    - rng.uniform(-0.6, 0.6) * half_d * s,
                    centre[1]
                    + rng.uniform(-0.8, 0.8) * half_l * s
                    + rng.uniform(-0.6, 0.6) * half_d * c,
                )
                unit = rng.uniform(0.6, 2.5) / gsd
                box = _rect(at, heading, (-unit, unit), unit * rng.uniform(0.4, 1.0))
                _shadow(canvas, box, rng.uniform(0.5, 2.0), gsd, light)
                canvas.fill(box, rng.choice([(200, 200, 205), (150, 150, 155), (230, 230, 230)]))
                cv2.circle(
                    canvas.image,
                    (int(at[0]), int(at[1])),
                    max(1, int(unit * 0.35)),
                    (50, 50, 50),
                    -1,
                    cv2.LINE_AA,
                )
        else:  # a hatch or a light well
            box = _rect(
                (centre[0] - band[0] * s, centre[1] + band[0] * c),
                heading,
                (span[0], span[0] + rng.uniform(1.0, 4.0) / gsd),
                rng.uniform(0.5, 1.5) / gsd,
            )
            canvas.fill(box, rng.choice([(30, 30, 30), (190, 200, 210)]))
    return [roof, facade]


def _plaza(canvas: Canvas, gsd: float, light: Light, rng: random.Random, slots: List[Slot]) -> None:
    """A paved square: paving with its joints, round planters, benches, bollards, a kiosk,
    lamp posts' shadows, and people crossing it (added to ``slots``)."""
    heading = rng.uniform(-math.pi, math.pi)
    centre = (rng.uniform(0, canvas.width), rng.uniform(0, canvas.height))
    half = rng.uniform(12.0, 40.0) / gsd, rng.uniform(10.0, 30.0) / gsd
    paving = rng.choice(PAVING)
    canvas.fill(_rect(centre, heading, (-half[0], half[0]), half[1]), paving)
    joint = rng.uniform(2.0, 6.0) / gsd
    _grid(
        canvas,
        centre,
        heading,
        ((-half[0], half[0]), (-half[1], half[1])),
        (joint, joint),
        (joint - 0.08 / gsd, joint - 0.08 / gsd),
        _shade(paving, rng.uniform(0.9, 1.08)),
    )
    c, s = math.cos(heading), math.sin(heading)

    def spot() -> Tuple[float, float]:
        a, b = rng.uniform(-1, 1) * half[0], rng.uniform(-1, 1) * half[1]
        return centre[0] + a * c - b * s, centre[1] + a * s + b * c

    row = rng.uniform(-0.8, 0.8) * half[1]
    step = rng.uniform(4.0, 10.0) / gsd
    radius = rng.uniform(0.6, 1.4) / gsd
    a = -half[0] + step / 2
    while a < half[0]:  # planters in a row: a concrete rim, soil or a shrub inside
        ring = (int(centre[0] + a * c - row * s), int(centre[1] + a * s + row * c))
        cv2.circle(canvas.image, ring, int(radius), (170, 175, 180), -1, cv2.LINE_AA)
        inside = rng.choice([(40, 50, 60), (40, 90, 50), (60, 120, 70)])
        cv2.circle(canvas.image, ring, max(1, int(radius * 0.8)), inside, -1, cv2.LINE_AA)
        a += step
    for _ in range(rng.randint(0, 6)):
        draw_distractor(canvas, spot(), gsd, light, rng, kind="bench")
    for _ in range(rng.randint(0, 12)):  # bollards
        at = spot()
        cv2.circle(
            canvas.image,
            (int(at[0]), int(at[1])),
            max(1, int(0.12 / gsd)),
            (50, 50, 50),
            -1,
            cv2.LINE_AA,
        )
    if rng.random() < 0.4:  # a kiosk
        at = spot()
        box = _rect(at, heading, (-1.5 / gsd, 1.5 / gsd), rng.uniform(1.0, 1.5) / gsd)
        _shadow(canvas, box, 2.5, gsd, light)
        canvas.fill(box, rng.choice(ROOFS + WALLS))
    for _ in range(rng.randint(0, 4)):  # a lamp post's long thin shadow
        at = spot()
        end = np.array(at) + np.array(light.direction) * light.shadow_per_m * 6.0 / gsd
        cv2.line(
            canvas.image,
            (int(at[0]), int(at[1])),
            (int(end[0]), int(end[1])),
            _shade(paving, 0.5),
            max(1, int(0.15 / gsd)),
            cv2.LINE_AA,
        )
    for _ in range(rng.randint(0, 10)):
        slots.append(("person", spot(), rng.uniform(-math.pi, math.pi)))


def _town(
    canvas: Canvas, gsd: float, light: Light, rng: random.Random, slots: List[Slot]
) -> List[NDArray[np.float64]]:
    """Squares and building blocks laid over the ground; returns the buildings' polygons."""
    for _ in range(rng.choice((0, 1, 1, 2))):
        _plaza(canvas, gsd, light, rng, slots)
    covered: List[NDArray[np.float64]] = []
    for _ in range(rng.randint(1, 5)):
        at = (rng.uniform(0, canvas.width), rng.uniform(0, canvas.height))
        covered += draw_building(canvas, at, gsd, light, rng)
    return covered


def _on(polygons: Sequence[NDArray[np.float64]], spot: Tuple[float, float], reach: float) -> bool:
    """Whether something within ``reach`` px of ``spot`` would stand on one of ``polygons``."""
    return any(
        cv2.pointPolygonTest(p.astype(np.float32).reshape(-1, 1, 2), spot, True) > -reach
        for p in polygons
    )


def _reach(kind: str, gsd: float) -> float:
    """Half the longest of ``kind`` (px): how far from its centre a vehicle can reach."""
    (_, longest), _ = SIZES_M[kind]
    return longest / gsd / 2


Slot = Tuple[str, Tuple[float, float], float]  # kind, centre (px), heading
#: The share of frames on real ground that are town (buildings, squares, crossings).
TOWN_SHARE = 0.5


def _car_park(canvas: Canvas, gsd: float, rng: random.Random, slots: List[Slot]) -> None:
    """Paints a car park (asphalt, bay lines) and adds its occupied bays to ``slots``."""
    rows, bays = rng.randint(1, 4), rng.randint(4, 14)
    bay_w, row_h = 2.6 / gsd, 5.5 / gsd
    heading = rng.choice((0.0, math.pi / 2)) + rng.gauss(0.0, 0.3)
    c, s = math.cos(heading), math.sin(heading)
    extent = (bays * bay_w, rows * row_h * 1.6)
    cx = (
        rng.uniform(extent[0] / 2, canvas.width - extent[0] / 2)
        if canvas.width > extent[0]
        else canvas.width / 2
    )
    cy = rng.uniform(0, canvas.height)
    lot = _rect(
        (cx, cy),
        heading,
        (-extent[0] / 2 - 1 / gsd, extent[0] / 2 + 1 / gsd),
        extent[1] / 2 + 1 / gsd,
    )
    canvas.fill(lot, _shade(ASPHALT, rng.uniform(0.8, 1.3)))
    for row in range(rows):
        across = (row - (rows - 1) / 2) * row_h * 1.6
        for bay in range(bays + 1):
            along = -extent[0] / 2 + bay * bay_w
            mid = (cx + along * c - across * s, cy + along * s + across * c)
            canvas.fill(
                _rect(mid, heading + math.pi / 2, (-row_h / 2, row_h / 2), 0.06 / gsd),
                (215, 215, 215),
            )
            if bay < bays and rng.random() < 0.7:
                at = along + bay_w / 2
                spot = (cx + at * c - across * s, cy + at * s + across * c)
                kind = rng.choices(("car", "van"), (0.85, 0.15))[0]
                facing = heading + math.pi / 2 + rng.choice((0.0, math.pi)) + rng.gauss(0, 0.05)
                slots.append((kind, spot, facing))


def _road(canvas: Canvas, gsd: float, rng: random.Random, slots: List[Slot]) -> None:
    """Paints a road through the frame (asphalt, lane dashes) and adds its traffic to ``slots``."""
    heading = rng.uniform(-math.pi, math.pi)
    centre = (rng.uniform(0, canvas.width), rng.uniform(0, canvas.height))
    span = 2.0 * math.hypot(canvas.width, canvas.height)
    half_w = rng.uniform(3.0, 4.5) / gsd
    canvas.fill(
        _rect(centre, heading, (-span, span), half_w), _shade(ASPHALT, rng.uniform(0.7, 1.2))
    )
    dash = 9.0 / gsd
    for k in range(int(-span / dash), int(span / dash)):
        a = k * dash
        canvas.fill(_rect(centre, heading, (a, a + 3.0 / gsd), 0.07 / gsd), (220, 220, 220))
    c, s = math.cos(heading), math.sin(heading)
    for _ in range(rng.choice((0, 0, 1, 2))):  # a zebra crossing: 0.5 m stripes, 0.5 m apart
        a = rng.uniform(-0.5, 0.5) * math.hypot(canvas.width, canvas.height)
        for k in range(int(2 * half_w / (1.0 / gsd))):
            b = -half_w + (k + 0.25) / gsd
            at = (centre[0] + a * c - b * s, centre[1] + a * s + b * c)
            canvas.fill(_rect(at, heading, (-1.5 / gsd, 1.5 / gsd), 0.25 / gsd), (225, 225, 225))
    along = -span
    while along < span:
        along += rng.uniform(8.0, 40.0) / gsd
        lane = rng.choice((-1.0, 1.0)) * half_w / 2
        spot = (centre[0] + along * c - lane * s, centre[1] + along * s + lane * c)
        if not (0 <= spot[0] < canvas.width and 0 <= spot[1] < canvas.height):
            continue
        kind = rng.choices(
            ("car", "van", "truck", "bus", "semitrailer", "articulated", "tram"),
            (0.68, 0.12, 0.07, 0.05, 0.04, 0.025, 0.015),
        )[0]
        slots.append((kind, spot, heading + (0.0 if lane > 0 else math.pi)))


def recolour(image: NDArray[np.uint8], rng: random.Random) -> NDArray[np.uint8]:
    """Season, light, haze and sensor: hue and saturation, gain, haze veil, blur, noise."""
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV).astype(np.float32)
    season = rng.random()
    hue_shift = rng.gauss(0.0, 3.0) + (8.0 if season < 0.25 else 0.0)  # dry or autumn: yellower
    hsv[..., 0] = (hsv[..., 0] + hue_shift) % 180
    hsv[..., 1] *= rng.uniform(0.55, 1.25) * (0.7 if season < 0.25 else 1.0)
    hsv[..., 2] *= rng.uniform(0.7, 1.3)
    out = cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2BGR)
    out = out.astype(np.float32)
    haze = rng.uniform(0.0, 0.35) if rng.random() < 0.4 else 0.0
    if haze:
        out = out * (1 - haze) + np.array([215, 205, 195], np.float32) * haze
    sigma = rng.choice((0.0, 0.0, 0.6, 1.0))
    if sigma:
        out = cv2.GaussianBlur(out, (0, 0), sigma)
    out += np.random.default_rng(rng.getrandbits(32)).normal(0, rng.uniform(0, 4), out.shape)
    return np.clip(out, 0, 255).astype(np.uint8)


def background(
    photo: NDArray[np.uint8],
    photo_gsd: float,
    frame_wh: Tuple[int, int],
    gsd: float,
    rng: random.Random,
) -> NDArray[np.uint8]:
    """A frame of ``photo`` at ``gsd``: random place and rotation, mirrored past its edges."""
    scale = photo_gsd / gsd  # photo pixels → frame pixels
    height, width = photo.shape[:2]
    angle = rng.uniform(0.0, 360.0)
    source = (rng.uniform(0, width), rng.uniform(0, height))
    matrix = cv2.getRotationMatrix2D(source, angle, scale)
    matrix[:, 2] += np.array(frame_wh, np.float64) / 2 - source
    return cv2.warpAffine(
        photo,
        matrix,
        frame_wh,
        flags=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REFLECT_101,
    )


def compose(
    photos: Sequence[Tuple[NDArray[np.uint8], float]],
    frame_wh: Tuple[int, int],
    gsd: float,
    rng: random.Random,
    negative: bool,
    town: Optional[bool] = None,
) -> Tuple[NDArray[np.uint8], List[Placed]]:
    """One nadir frame at ``gsd`` (m/px): real ground, and, unless ``negative``, objects on it.

    A negative still gets distractors (containers, roofs, benches, markings)
    half of the time: they are what a detector must learn not to call vehicles.
    ``town`` lays buildings and squares over the ground (None: in ``TOWN_SHARE``
    of the frames); no vehicle stands on a building.
    """
    weights = [p.shape[0] * p.shape[1] for p, _ in photos]
    photo, photo_gsd = rng.choices(list(photos), weights)[0]
    canvas = Canvas(background(photo, photo_gsd, frame_wh, gsd, rng))
    sun = rng.uniform(-math.pi, math.pi)
    light = Light((math.cos(sun), math.sin(sun)), rng.uniform(0.3, 1.2))
    placed: List[Placed] = []
    width, height = frame_wh
    slots: List[Slot] = []
    town = rng.random() < TOWN_SHARE if town is None else town
    if not negative:
        if rng.random() < 0.6:
            _road(canvas, gsd, rng, slots)
        for _ in range(rng.choice((0, 1, 1, 2))):
            _car_park(canvas, gsd, rng, slots)
    elif town and rng.random() < 0.5:  # an empty street: its markings and crossings
        _road(canvas, gsd, rng, [])
    # Buildings stand over the ground, and nothing stands on them; a negative's
    # squares are empty (its people are objects too).
    buildings = _town(canvas, gsd, light, rng, [] if negative else slots) if town else []
    slots = [slot for slot in slots if not _on(buildings, slot[1], _reach(slot[0], gsd))]
    if not negative or rng.random() < 0.5:
        for _ in range(rng.randint(0, 6)):
            spot = (rng.uniform(0, width), rng.uniform(0, height))
            footprint = draw_distractor(canvas, spot, gsd, light, rng)
            if cv2.contourArea(footprint.astype(np.float32)) > (2.0 / gsd) ** 2:
                buildings.append(footprint)  # roofs and containers: nothing parks on them
        slots = [slot for slot in slots if not _on(buildings, slot[1], _reach(slot[0], gsd))]
    if not negative:
        for _ in range(rng.randint(1, 12)):  # scattered: on grass, by trees, in the open
            kind = rng.choices(
                ("car", "van", "truck", "bus", "person"), (0.45, 0.1, 0.07, 0.03, 0.35)
            )[0]
            spot = (rng.uniform(0, width), rng.uniform(0, height))
            if not _on(buildings, spot, _reach(kind, gsd)):
                slots.append((kind, spot, rng.uniform(-math.pi, math.pi)))
    for kind, spot, heading in slots:
        # Nothing is parked on top of something else: a vehicle whose footprint
        # would cover one already there is not drawn.
        reach = _reach(kind, gsd)
        if any(
            p.box_xyxy[0] - reach < spot[0] < p.box_xyxy[2] + reach
            and p.box_xyxy[1] - reach < spot[1] < p.box_xyxy[3] + reach
            for p in placed
        ):
            continue
        placed.append(draw_vehicle(canvas, kind, spot, heading, gsd, light, rng))
    image = recolour(canvas.image, rng)
    inside = [
        p
        for p in placed
        if p.box_xyxy[0] >= 0
        and p.box_xyxy[1] >= 0
        and p.box_xyxy[2] <= width
        and p.box_xyxy[3] <= height
    ]
    # An object cut by the frame edge keeps the box of its visible part when
    # most of it is inside; a sliver is left out, as the synthetic camera does.
    for p in placed:
        if p in inside:
            continue
        x0, y0, x1, y1 = p.box_xyxy
        cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
        if cx1 > cx0 and cy1 > cy0 and (cx1 - cx0) * (cy1 - cy0) >= 0.5 * (x1 - x0) * (y1 - y0):
            inside.append(Placed(p.label, (cx0, cy0, cx1, cy1)))
    return image, inside
