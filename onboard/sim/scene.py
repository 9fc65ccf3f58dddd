"""What lies on the simulated ground: land use, roads, trees, objects and distractors.

Everything has a real size and a known ground position (north, east metres
around home), deterministic by seed. Objects are footprints on the ground
(their shading and shadows suggest height): the geometry of their boxes is
then exact, which the tests of the camera rely on.

Objects move (:meth:`Scene.displacement_ne`, flight time in seconds): the
vehicles on the north-south roads drive their lanes, a lane at one speed
(25–50 km/h) so that none drives through another, half the lanes stopping and
starting as at a junction (2.5 m/s² either way), leaving one end of the road
and coming back at the other; the east-west roads are standing queues (the
traffic has no junction rules: two driving roads would drive their cars through
each other's), whose cars that stand in a junction drive out of it in the first
seconds; most people walk back and forth at 0.8–1.6 m/s with pauses; parked
cars stand. At ``t_s`` 0, or without a time, every object is where the
list says (the training sets are rendered so).
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Dict, List, Optional, Tuple

import cv2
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


#: Vehicles speed up and brake at this rate (m/s²), a town's traffic.
VEHICLE_ACCEL_M_S2 = 2.5


@dataclass(frozen=True)
class Motion:
    """How one object moves: along ``direction_ne`` (a unit vector), by
    :meth:`distance_m`, wrapping around ``wrap_m`` (a road's length) when set.

    A vehicle cruises ``cruise_s`` at ``speed_m_s``, brakes, stands ``pause_s``, and
    starts again (``pause_s`` 0: it never stops); a walker (``back_and_forth``) walks
    ``cruise_s``, stands ``pause_s``, and walks back. ``phase_s`` shifts the cycle."""

    direction_ne: Tuple[float, float]
    speed_m_s: float
    cruise_s: float
    pause_s: float
    phase_s: float
    back_and_forth: bool = False
    start_along_m: float = 0.0
    wrap_m: Optional[float] = None
    #: It goes this far, then stands (a queued car clearing a junction).
    until_m: Optional[float] = None

    def _cycle(self, tau_s: float) -> float:
        """Distance covered from the cycle's start to ``tau_s`` (the cycle's unwrapped
        progress, or a walker's distance out)."""
        v, cruise, pause = self.speed_m_s, self.cruise_s, self.pause_s
        if self.back_and_forth:
            period = 2.0 * (cruise + pause)
            tau = tau_s % period
            out = v * min(tau, cruise)
            back = max(0.0, tau - cruise - pause)
            return out - v * min(back, cruise)
        if pause <= 0.0:
            return v * tau_s
        ramp = v / VEHICLE_ACCEL_M_S2
        period = cruise + 2.0 * ramp + pause
        per_cycle = v * cruise + v * ramp  # half of each ramp's speed, both ramps
        cycles, tau = divmod(tau_s, period)
        done = cycles * per_cycle
        if tau <= cruise:
            return done + v * tau
        tau -= cruise
        if tau <= ramp:  # braking
            return done + v * cruise + v * tau - 0.5 * VEHICLE_ACCEL_M_S2 * tau**2
        tau -= ramp
        braked = v * cruise + 0.5 * v * ramp
        if tau <= pause:
            return done + braked
        tau = min(tau - pause, ramp)  # starting again
        return done + braked + 0.5 * VEHICLE_ACCEL_M_S2 * tau**2

    def distance_m(self, t_s: float) -> float:
        """How far along its direction the object is at ``t_s`` from where it was at 0."""
        moved = self._cycle(t_s + self.phase_s) - self._cycle(self.phase_s)
        if self.until_m is not None:
            return min(moved, self.until_m)
        if self.wrap_m is None:
            return moved
        along = (self.start_along_m + moved) % self.wrap_m
        return along - self.start_along_m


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
        self.motions = self._motions(random.Random(seed * 104729 + 31))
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

    def _motions(self, rng: random.Random) -> List[Optional[Motion]]:
        """Each object's motion (None: it stands), from its own generator so that the
        objects themselves are those of a scene without motion."""
        # (road, lane side) → (speed, cruise, pause, phase): a lane drives as one.
        lanes: Dict[Tuple[int, bool], Tuple[float, float, float, float]] = {}
        motions: List[Optional[Motion]] = []
        for thing in self.objects:
            motion: Optional[Motion] = None
            road_index = self._road_of(thing)
            # The east-west roads are standing queues: the traffic has no junction rules,
            # and two driving roads would drive their cars through each other's.
            if road_index is not None and self.roads[road_index].along_north:
                road = self.roads[road_index]
                forward = math.cos(thing.heading_rad) > 0.5 or math.sin(thing.heading_rad) > 0.5
                key = (road_index, forward)
                if key not in lanes:
                    stops = rng.random() < 0.5
                    lanes[key] = (
                        rng.uniform(7.0, 14.0),
                        rng.uniform(12.0, 30.0),
                        rng.uniform(4.0, 12.0) if stops else 0.0,
                        rng.uniform(0.0, 60.0),
                    )
                speed, cruise, pause, phase = lanes[key]
                position = thing.north_m if road.along_north else thing.east_m
                start = road.north_m if road.along_north else road.east_m
                sign = 1.0 if forward else -1.0
                along = (position - start) if forward else (start + road.length_m - position)
                unit = (sign, 0.0) if road.along_north else (0.0, sign)
                motion = Motion(unit, speed, cruise, pause, phase, False, along, road.length_m)
            elif road_index is not None:
                motion = self._clear_junction(thing)
            elif thing.category == "person" and rng.random() < 0.7:
                heading = rng.uniform(-math.pi, math.pi)
                motion = Motion(
                    (math.cos(heading), math.sin(heading)),
                    rng.uniform(0.8, 1.6),
                    rng.uniform(8.0, 25.0),
                    rng.uniform(1.0, 8.0),
                    rng.uniform(0.0, 60.0),
                    back_and_forth=True,
                )
            motions.append(motion)
        return motions

    def _clear_junction(self, thing: GroundObject) -> Optional[Motion]:
        """A queued car standing in a junction drives out of it at 2 m/s in the first
        seconds and stands there (the other way if the car ahead or behind is in the way;
        one boxed in both ways stays), so that no north-south car drives through it; None
        for one clear of junctions."""
        for road in (r for r in self.roads if r.along_north):
            half = road.width_m / 2 + thing.length_m / 2 + 0.5
            if abs(thing.east_m - road.east_m) >= half:
                continue
            options = sorted(
                [
                    (road.east_m + half - thing.east_m, 1.0),
                    (thing.east_m - road.east_m + half, -1.0),
                ]
            )
            queue = [
                o
                for o in self.objects
                if o is not thing
                and o.category in ("car", "van", "truck")
                and abs(o.north_m - thing.north_m) < 0.1
            ]
            for shift, sign in options:
                east = thing.east_m + sign * shift
                if all(
                    abs(east - o.east_m) >= (o.length_m + thing.length_m) / 2 + 0.5 for o in queue
                ):
                    return Motion((0.0, sign), 2.0, 1e9, 0.0, 0.0, until_m=shift)
        return None

    def _road_of(self, thing: GroundObject) -> Optional[int]:
        """The road a vehicle was placed on (in one of its lanes), or None."""
        if thing.category not in ("car", "van", "truck"):
            return None
        for index, road in enumerate(self.roads):
            across = (
                thing.east_m - road.east_m if road.along_north else thing.north_m - road.north_m
            )
            along = thing.north_m - road.north_m if road.along_north else thing.east_m - road.east_m
            if abs(abs(across) - 1.75) < 1e-6 and 0.0 <= along <= road.length_m:
                return index
        return None

    def displacement_ne(self, t_s: Optional[float]) -> NDArray[np.float64]:
        """Every object's (north, east) offset at flight time ``t_s`` from its listed
        position (N × 2; zeros without a time)."""
        offsets = np.zeros((len(self.objects), 2))
        if t_s is None:
            return offsets
        for index, motion in enumerate(self.motions):
            if motion is not None:
                offsets[index] = np.multiply(motion.direction_ne, motion.distance_m(t_s))
        return offsets

    def centres_at(self, t_s: Optional[float]) -> NDArray[np.float64]:
        """Every object's centre (north, east) at flight time ``t_s``."""
        moved: NDArray[np.float64] = self.centres + self.displacement_ne(t_s)
        return moved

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
