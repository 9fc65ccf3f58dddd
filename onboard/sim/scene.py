"""What lies on the simulated ground: land use, roads, trees, objects and distractors.

Everything has a real size and a known ground position (north, east metres
around home), deterministic by seed. Objects are footprints on the ground
(their shading and shadows suggest height): the geometry of their boxes is
then exact, which the tests of the camera rely on.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import List, Tuple

import numpy as np
from numpy.typing import NDArray

from onboard.sim.world import Terrain

#: Classes the detectors learn, with their COCO ids.
CLASSES = ("car", "van", "truck", "person")
#: Area covered, around the survey (north, east) in metres.
AREA_MIN = (-150.0, -150.0)
AREA_MAX = (450.0, 400.0)
LANDUSE_M_PER_PX = 0.25

Color = Tuple[int, int, int]  # BGR, as OpenCV draws

GRASS: Color = (60, 120, 70)
DIRT: Color = (80, 110, 140)
ASPHALT: Color = (70, 70, 72)
PARKING: Color = (95, 95, 98)
CAR_COLOURS: Tuple[Color, ...] = (
    (230, 230, 230),
    (20, 20, 20),
    (40, 40, 170),
    (160, 60, 30),
    (140, 140, 145),
    (30, 110, 200),
    (60, 140, 60),
    (200, 200, 60),
    (90, 90, 100),
    (40, 180, 230),
)

TREE_COLOURS: Tuple[Color, ...] = (
    (30, 80, 30),
    (40, 100, 35),
    (35, 120, 45),
    (25, 90, 50),
    (45, 110, 30),
)

SIZES_M = {  # class: (length range, width range)
    "car": ((3.9, 4.9), (1.7, 1.9)),
    "van": ((4.9, 5.9), (1.9, 2.1)),
    "truck": ((7.5, 12.0), (2.4, 2.55)),
    "person": ((0.45, 0.6), (0.35, 0.5)),
}


@dataclass(frozen=True)
class GroundObject:
    """One object, flat on the ground."""

    object_id: int
    category: str  # one of CLASSES, or "distractor"
    north_m: float
    east_m: float
    heading_rad: float  # of its length axis, from north towards east
    length_m: float
    width_m: float
    colour: Color

    def corners_ne(self) -> NDArray[np.float64]:
        """The footprint's four corners (north, east), in order around it."""
        c, s = math.cos(self.heading_rad), math.sin(self.heading_rad)
        half_l, half_w = self.length_m / 2, self.width_m / 2
        local = [(half_l, half_w), (half_l, -half_w), (-half_l, -half_w), (-half_l, half_w)]
        return np.array(
            [(self.north_m + a * c - b * s, self.east_m + a * s + b * c) for a, b in local]
        )


@dataclass(frozen=True)
class Road:
    north_m: float  # a straight road from (north, east_start) to (north, east_end) or along north
    east_m: float
    along_north: bool
    length_m: float
    width_m: float = 7.0


@dataclass(frozen=True)
class Tree:
    north_m: float
    east_m: float
    radius_m: float
    colour: Color


class Scene:
    """The ground and what is on it, for one seed."""

    def __init__(self, terrain: Terrain, seed: int = 0) -> None:
        rng = random.Random(seed * 7919 + 17)
        self.terrain = terrain
        self.seed = seed
        self.roads = [
            Road(-100.0, 20.0, True, 520.0),
            Road(-100.0, 200.0, True, 520.0),
            Road(60.0, -120.0, False, 500.0),
            Road(280.0, -120.0, False, 500.0),
        ]
        # Parking lots: (north, east, extent north, extent east), inside the survey.
        self.parking_lots = [
            (100.0, 60.0, 60.0, 40.0),
            (200.0, 120.0, 36.0, 60.0),
            (20.0, 150.0, 30.0, 40.0),
            (320.0, 230.0, 50.0, 70.0),
        ]
        self.dirt_patches = [(200.0, 300.0, 40.0), (-50.0, 120.0, 30.0)]  # n, e, radius
        objects: List[GroundObject] = []

        def add(category: str, north: float, east: float, heading: float) -> None:
            (l0, l1), (w0, w1) = SIZES_M[category]
            colour = (
                rng.choice(CAR_COLOURS)
                if category != "person"
                else (rng.choice([(40, 40, 160), (150, 50, 40), (30, 30, 30), (200, 200, 200)]))
            )
            objects.append(
                GroundObject(
                    len(objects),
                    category,
                    north,
                    east,
                    heading,
                    rng.uniform(l0, l1),
                    rng.uniform(w0, w1),
                    colour,
                )
            )

        for road in self.roads:
            # Slots 14 m apart per lane, so that no two vehicles overlap.
            slots = [
                (lane, s * 14.0 + rng.uniform(0.0, 1.5))
                for lane in (-1.75, 1.75)
                for s in range(int(road.length_m // 14.0))
            ]
            for lane, along in rng.sample(slots, min(45, len(slots))):
                category = rng.choices(("car", "van", "truck"), (0.75, 0.15, 0.10))[0]
                if road.along_north:
                    add(
                        category,
                        road.north_m + along,
                        road.east_m + lane,
                        0.0 if lane > 0 else math.pi,
                    )
                else:
                    add(
                        category,
                        road.north_m + lane,
                        road.east_m + along,
                        math.pi / 2 if lane < 0 else -math.pi / 2,
                    )
        for north, east, dn, de in self.parking_lots:
            rows = int(dn // 6)
            for row in range(rows):
                for slot in range(int(de // 2.6)):
                    if rng.random() < 0.6:
                        add(
                            rng.choices(("car", "van"), (0.85, 0.15))[0],
                            north + 3.0 + row * 6.0,
                            east + 1.3 + slot * 2.6,
                            rng.gauss(0.0, 0.05),
                        )
        for _ in range(90):  # people on grass, paths and by the cars
            add(
                "person",
                rng.uniform(AREA_MIN[0] + 50, AREA_MAX[0] - 50),
                rng.uniform(AREA_MIN[1] + 50, AREA_MAX[1] - 50),
                rng.uniform(-math.pi, math.pi),
            )
        for _ in range(40):  # things that are none of the classes
            objects.append(
                GroundObject(
                    len(objects),
                    "distractor",
                    rng.uniform(AREA_MIN[0], AREA_MAX[0]),
                    rng.uniform(AREA_MIN[1], AREA_MAX[1]),
                    rng.uniform(-math.pi, math.pi),
                    rng.uniform(1.0, 6.0),
                    rng.uniform(0.6, 3.0),
                    rng.choice([(30, 80, 200), (200, 160, 40), (220, 220, 220), (20, 60, 20)]),
                )
            )
        self.objects = objects
        self.trees = [
            Tree(
                rng.uniform(AREA_MIN[0], AREA_MAX[0]),
                rng.uniform(AREA_MIN[1], AREA_MAX[1]),
                rng.uniform(1.5, 4.0),
                rng.choice(TREE_COLOURS),
            )
            for _ in range(260)
        ]
        # Trees do not stand on roads or cars.
        self.trees = [
            t
            for t in self.trees
            if not self._on_road(t.north_m, t.east_m, t.radius_m)
            and not self._in_parking(t.north_m, t.east_m, t.radius_m)
        ]
        self.landuse = self._landuse()
        self.centres = np.array([(o.north_m, o.east_m) for o in objects])
        self.corners = np.stack([o.corners_ne() for o in objects])

    def _on_road(self, north: float, east: float, margin: float) -> bool:
        for road in self.roads:
            if road.along_north:
                if abs(east - road.east_m) < road.width_m / 2 + margin:
                    return True
            elif abs(north - road.north_m) < road.width_m / 2 + margin:
                return True
        return False

    def _in_parking(self, north: float, east: float, margin: float) -> bool:
        return any(
            n - margin <= north <= n + dn + margin and e - margin <= east <= e + de + margin
            for n, e, dn, de in self.parking_lots
        )

    def _landuse(self) -> NDArray[np.uint8]:
        """The base colours of the ground, one pixel per LANDUSE_M_PER_PX, row = north."""
        import cv2

        rows = int((AREA_MAX[0] - AREA_MIN[0]) / LANDUSE_M_PER_PX)
        cols = int((AREA_MAX[1] - AREA_MIN[1]) / LANDUSE_M_PER_PX)
        rng = np.random.default_rng(self.seed)
        # Grass with slow variation in hue and brightness.
        low = cv2.resize(
            rng.normal(0.0, 1.0, (rows // 64, cols // 64, 3)).astype(np.float32),
            (cols, rows),
            interpolation=cv2.INTER_CUBIC,
        )
        image = np.clip(np.array(GRASS, np.float32) + 14.0 * low, 0, 255)

        def px(north: float, east: float) -> Tuple[int, int]:
            return (
                int((east - AREA_MIN[1]) / LANDUSE_M_PER_PX),
                int((north - AREA_MIN[0]) / LANDUSE_M_PER_PX),
            )

        for north, east, radius in self.dirt_patches:
            cv2.circle(image, px(north, east), int(radius / LANDUSE_M_PER_PX), DIRT, -1)
        for north, east, dn, de in self.parking_lots:
            cv2.rectangle(image, px(north, east), px(north + dn, east + de), PARKING, -1)
        for road in self.roads:
            half = road.width_m / 2
            if road.along_north:
                a, b = (
                    px(road.north_m, road.east_m - half),
                    px(road.north_m + road.length_m, road.east_m + half),
                )
            else:
                a, b = (
                    px(road.north_m - half, road.east_m),
                    px(road.north_m + half, road.east_m + road.length_m),
                )
            cv2.rectangle(image, a, b, ASPHALT, -1)
        noise = rng.normal(0.0, 6.0, image.shape).astype(np.float32)
        return np.clip(image + noise, 0, 255).astype(np.uint8)

    def markings(self) -> List[NDArray[np.float64]]:
        """Painted lines as thin ground polygons (north, east): lane dashes, parking bays."""
        polygons: List[NDArray[np.float64]] = []
        for road in self.roads:
            for start in np.arange(0.0, road.length_m, 9.0):  # 3 m dash, 6 m gap
                if road.along_north:
                    n0, e0 = road.north_m + start, road.east_m
                    polygons.append(
                        np.array(
                            [
                                (n0, e0 - 0.06),
                                (n0 + 3, e0 - 0.06),
                                (n0 + 3, e0 + 0.06),
                                (n0, e0 + 0.06),
                            ]
                        )
                    )
                else:
                    n0, e0 = road.north_m, road.east_m + start
                    polygons.append(
                        np.array(
                            [
                                (n0 - 0.06, e0),
                                (n0 - 0.06, e0 + 3),
                                (n0 + 0.06, e0 + 3),
                                (n0 + 0.06, e0),
                            ]
                        )
                    )
        for north, east, dn, de in self.parking_lots:
            for slot in np.arange(0.0, de + 0.1, 2.6):
                for row in range(int(dn // 6)):
                    n0 = north + row * 6.0 + 0.5
                    polygons.append(
                        np.array(
                            [
                                (n0, east + slot - 0.05),
                                (n0 + 5, east + slot - 0.05),
                                (n0 + 5, east + slot + 0.05),
                                (n0, east + slot + 0.05),
                            ]
                        )
                    )
        return polygons
