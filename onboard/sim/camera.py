"""The synthetic camera: renders the simulated ground at a pose, with the true boxes.

The ground is found per pixel by intersecting rays with the terrain on a
coarse grid (exact over flat ground, and smooth over the hill), interpolated
to every pixel and sampled from the scene's land-use map and a tileable
detail texture with ``cv2.remap``. Painted lines, trees and objects are
ground polygons projected through the same pinhole model, so the true box of
every object is the box of its projected footprint — exact, at any altitude
and angle. Pixels whose rays miss the ground (an oblique view's horizon)
are sky.

Deterministic: the same scene, pose and seed give the same image.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any, Dict, List, Optional, Sequence, Tuple

import cv2
import numpy as np
from numpy.typing import NDArray

from onboard.core.boxes import match_boxes
from onboard.core.camera_model import Intrinsics, intersect_ground, pixel_rays, project
from onboard.core.geometry import Quaternion
from onboard.ports import FrameDetections
from onboard.sections import CameraConfig
from onboard.sim.scene import AREA_MIN, CLASSES, GRASS, LANDUSE_M_PER_PX, Scene
from onboard.sim.world import TrueState
from onboard.types import SizeWH

SKY = np.array([215, 180, 150], dtype=np.float32)  # BGR, a pale blue
DETAIL_M_PER_PX = 0.02
DETAIL_SIZE_PX = 512
#: An object counts as visible when this much of its box is inside the frame.
MIN_VISIBLE_FRACTION = 0.5
#: Where shadows fall: metres of ground per metre of height (sun in the south-west).
SHADOW_NE_PER_M = np.array([0.45, 0.35])
HEIGHTS_M = {"car": 1.5, "van": 2.0, "truck": 3.2, "person": 1.7, "distractor": 0.0}


@dataclass(frozen=True)
class RenderedFrame:
    """One synthetic frame and its truth."""

    image: NDArray[np.uint8]  # H × W × 3, BGR
    boxes_xyxy: NDArray[np.float64]  # N × 4 in native pixels, clipped to the frame
    categories: Tuple[str, ...]
    object_ids: Tuple[int, ...]
    #: Objects of the classes the frame shows less than MIN_VISIBLE_FRACTION of: not in
    #: the truth's boxes, and no error to detect (a scorer leaves them out either way).
    partial_ids: Tuple[int, ...] = ()


def _bgr(colour: Tuple[int, int, int]) -> Tuple[float, float, float]:
    return (float(colour[0]), float(colour[1]), float(colour[2]))


def _detail_texture(seed: int) -> List[NDArray[np.float32]]:
    """Tileable brightness detail (mean 1), and its pyramid for coarser views."""
    rng = np.random.default_rng(seed + 101)
    detail = np.zeros((DETAIL_SIZE_PX, DETAIL_SIZE_PX), np.float32)
    for cells, weight in ((8, 0.5), (32, 0.3), (128, 0.2), (512, 0.15)):
        coarse = rng.normal(0.0, 1.0, (cells, cells)).astype(np.float32)
        # Wrap before resizing so that the texture tiles without a seam.
        tiled = np.tile(coarse, (3, 3))
        big = cv2.resize(
            tiled, (3 * DETAIL_SIZE_PX, 3 * DETAIL_SIZE_PX), interpolation=cv2.INTER_CUBIC
        )
        detail += (
            weight * big[DETAIL_SIZE_PX : 2 * DETAIL_SIZE_PX, DETAIL_SIZE_PX : 2 * DETAIL_SIZE_PX]
        )
    detail = 1.0 + 0.18 * detail / (np.abs(detail).max() + 1e-6)
    levels = [detail]
    while levels[-1].shape[0] > 16:
        levels.append(cv2.pyrDown(levels[-1]))
    return levels


class SyntheticCamera:
    """Renders :class:`Scene` through a pinhole :class:`~onboard.sections.CameraConfig`."""

    def __init__(
        self,
        camera: CameraConfig,
        scene: Scene,
        frame_wh: Optional[SizeWH] = None,
        grid: Tuple[int, int] = (40, 24),
        seed: int = 0,
        solid: bool = False,
    ) -> None:
        """``solid``: vehicles as bodies with their height (roof, sides, the windscreen on
        the roof) in true perspective, their true box the bounds of the whole body as a
        person labels it; without it, flat footprints (the world the bundled experts were
        trained on)."""
        self.camera = camera
        self.solid = solid
        self.scene = scene
        self.intrinsics = Intrinsics.from_camera(camera, frame_wh)
        self.seed = seed
        self._detail = _detail_texture(seed)
        width, height = self.intrinsics.width_px, self.intrinsics.height_px
        gu = np.linspace(0.0, width - 1.0, grid[0] + 1)
        gv = np.linspace(0.0, height - 1.0, grid[1] + 1)
        self._grid_shape = (grid[1] + 1, grid[0] + 1)
        uu, vv = np.meshgrid(gu, gv)
        self._grid_uv = np.stack([uu.ravel(), vv.ravel()], axis=1)
        # Where each pixel falls in the coarse grid, corners aligned (cv2.resize
        # aligns pixel centres instead, which smears the frame's edges).
        px_u, px_v = np.meshgrid(
            np.arange(width, dtype=np.float32), np.arange(height, dtype=np.float32)
        )
        self._grid_map_x = px_u * np.float32(grid[0] / (width - 1.0))
        self._grid_map_y = px_v * np.float32(grid[1] / (height - 1.0))
        self._tree_rings, self._tree_shadows = self._tree_polygons(scene)
        self._shadows, self._glass = self._object_polygons(scene)
        self._noise: Optional[NDArray[np.float32]] = None
        self._markings = scene.markings()
        self._marking_points = np.concatenate(self._markings)
        # Every frame-sized array of a render, made once and written into: a render
        # needs about 70 MB of them at 1280 × 720, which, made anew per frame, the C
        # library mapped and unmapped each time (the process's memory swinging by that
        # much with every frame, and page faults on every render). One render at a time
        # per camera (a lock): they are the camera's.
        self._buffers: Dict[str, NDArray[Any]] = {}
        self._render_lock = threading.Lock()

    def _buffer(self, name: str, channels: int = 1, dtype: type = np.float32) -> NDArray[Any]:
        """The frame-sized array ``name`` (``channels`` planes), made at its first use."""
        buffer = self._buffers.get(name)
        if buffer is None:
            width, height = self.frame_wh
            shape = (height, width) if channels == 1 else (height, width, channels)
            buffer = self._buffers[name] = np.empty(shape, dtype=dtype)
        return buffer

    def _noise_field(self) -> NDArray[np.float32]:
        if self._noise is None:
            width, height = self.frame_wh
            rng = np.random.default_rng(self.seed + 7)
            self._noise = rng.standard_normal((height + 97, width + 131, 3), dtype=np.float32)
        return self._noise

    @property
    def frame_wh(self) -> SizeWH:
        return (self.intrinsics.width_px, self.intrinsics.height_px)

    def _heights(
        self, north: NDArray[np.float64], east: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        return self.scene.terrain.heights_m(north, east)

    def _to_ned(self, ne: NDArray[np.float64]) -> NDArray[np.float64]:
        flat = ne.reshape(-1, 2)
        down = -self._heights(flat[:, 0], flat[:, 1])
        return np.column_stack([flat, down])

    # -- the ground ------------------------------------------------------------------

    def _ground(
        self, position: NDArray[np.float64], attitude: Quaternion, gsd_m: float
    ) -> NDArray[np.float32]:
        rays = pixel_rays(self._grid_uv, attitude, self.intrinsics)
        points, hits = intersect_ground(position, rays, self._heights)
        rows, cols = self._grid_shape
        north = points[:, 0].reshape(rows, cols).astype(np.float32)
        east = points[:, 1].reshape(rows, cols).astype(np.float32)
        hit = hits.reshape(rows, cols).astype(np.float32)
        # Each cv2 call writes into the buffer it is given (dst= of the right size and type).
        north_px, east_px, hit_px = (self._buffer(name) for name in ("north", "east", "hit"))
        for coarse, fine in ((north, north_px), (east, east_px), (hit, hit_px)):
            cv2.remap(
                coarse,
                self._grid_map_x,
                self._grid_map_y,
                cv2.INTER_LINEAR,
                dst=fine,
                borderMode=cv2.BORDER_REPLICATE,
            )
        # In place: at 1280 × 720 each temporary array costs a millisecond.
        map_x = np.subtract(east_px, np.float32(AREA_MIN[1]), out=self._buffer("map_x"))
        map_x *= np.float32(1.0 / LANDUSE_M_PER_PX)
        map_y = np.subtract(north_px, np.float32(AREA_MIN[0]), out=self._buffer("map_y"))
        map_y *= np.float32(1.0 / LANDUSE_M_PER_PX)
        base = self._buffer("base", 3, np.uint8)
        cv2.remap(
            self.scene.landuse,
            map_x,
            map_y,
            cv2.INTER_LINEAR,
            dst=base,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=GRASS,
        )
        # Detail at the pyramid level nearest the ground's resolution in view.
        level = int(
            np.clip(
                math.floor(math.log2(max(gsd_m, DETAIL_M_PER_PX) / DETAIL_M_PER_PX)),
                0,
                len(self._detail) - 1,
            )
        )
        detail = self._detail[level]
        inverse_scale = np.float32(1.0 / (DETAIL_M_PER_PX * (2**level)))
        east_px *= inverse_scale
        north_px *= inverse_scale
        # BORDER_WRAP tiles the texture: no modulo needed.
        detail_px = self._buffer("detail")
        cv2.remap(
            detail, east_px, north_px, cv2.INTER_LINEAR, dst=detail_px, borderMode=cv2.BORDER_WRAP
        )
        base_f = self._buffer("base_f", 3)
        np.copyto(base_f, base)
        merged = self._buffer("merged", 3)
        cv2.merge((detail_px, detail_px, detail_px), dst=merged)
        image: NDArray[np.float32] = self._buffer("image", 3)
        cv2.multiply(base_f, merged, dst=image)
        sky = np.less(hit_px, np.float32(0.5), out=self._buffer("sky", 1, np.bool_))
        if np.any(sky):
            # copyto with where=, not image[sky] = SKY: a mask index makes two int64
            # index arrays of the sky's pixel count (7 MB each when the sky fills the frame).
            np.copyto(image, SKY, where=sky[:, :, np.newaxis])
        return image

    # -- polygons on the ground ------------------------------------------------------------

    @staticmethod
    def _tree_polygons(scene: Scene) -> Tuple[NDArray[np.float64], NDArray[np.float64]]:
        angles = np.linspace(0.0, 2 * math.pi, 12, endpoint=False)
        rings = np.stack(
            [
                np.column_stack(
                    [
                        t.north_m + t.radius_m * np.cos(angles),
                        t.east_m + t.radius_m * np.sin(angles),
                    ]
                )
                for t in scene.trees
            ]
        )
        return rings, rings + SHADOW_NE_PER_M * 2.5

    @staticmethod
    def _object_polygons(scene: Scene) -> Tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Every object's shadow and windscreen, on the ground (N × 4 × 2 each)."""
        corners = scene.corners
        lift = np.array(
            [
                HEIGHTS_M[o.category] * (1.0 if o.category == "person" else 0.5)
                for o in scene.objects
            ]
        )
        shadows = corners + SHADOW_NE_PER_M[None, None, :] * lift[:, None, None]
        front_mid = (corners[:, 0] + corners[:, 1]) / 2
        axis = (corners[:, 2] + corners[:, 3]) / 2 - front_mid
        centre = corners.mean(axis=1)
        glass = np.stack(
            [
                corners[:, 0] + 0.18 * axis,
                corners[:, 1] + 0.18 * axis,
                corners[:, 1] + 0.34 * axis,
                corners[:, 0] + 0.34 * axis,
            ],
            axis=1,
        )
        glass = glass * 0.88 + centre[:, None, :] * 0.12
        return shadows, glass

    def _bodies(
        self,
        visible_ids: NDArray[np.int64],
        moved: NDArray[np.float64],
        position: NDArray[np.float64],
        attitude: Quaternion,
    ) -> Dict[int, Tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]:
        """With ``solid``: each visible vehicle's silhouette (the hull of its footprint and
        its roof, projected), roof and windscreen (on the roof), in pixels; {} without."""
        scene = self.scene
        chosen = [
            int(i) for i in visible_ids if scene.objects[i].category in ("car", "van", "truck")
        ]
        if not self.solid or not chosen:
            return {}
        lift = np.array([HEIGHTS_M[scene.objects[i].category] for i in chosen])
        feet = scene.corners[chosen] + moved[chosen]
        glass = self._glass[chosen] + moved[chosen]
        points = np.concatenate([feet, glass]).reshape(-1, 2)
        ned = self._to_ned(points).reshape(2 * len(chosen), 4, 3)
        lifted = ned.copy()
        lifted[:, :, 2] -= np.concatenate([lift, lift])[:, None]
        both = np.concatenate([ned[: len(chosen)], lifted]).reshape(-1, 3)
        uv, _ = project(both, position, attitude, self.intrinsics)
        uv = uv.reshape(3 * len(chosen), 4, 2)
        foot_uv, roof_uv, glass_uv = np.split(uv, 3)
        out = {}
        for k, index in enumerate(chosen):
            hull = cv2.convexHull(np.concatenate([foot_uv[k], roof_uv[k]]).astype(np.float32))
            out[index] = (hull.reshape(-1, 2).astype(np.float64), roof_uv[k], glass_uv[k])
        return out

    def _project_ne(
        self, ne: NDArray[np.float64], position: NDArray[np.float64], attitude: Quaternion
    ) -> Tuple[NDArray[np.float64], NDArray[np.bool_]]:
        uv, front = project(self._to_ned(ne), position, attitude, self.intrinsics)
        return uv, front

    def _visible(self, uv: NDArray[np.float64], front: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """Per polygon (uv: P × K × 2): in front of the camera and overlapping the frame."""
        width, height = self.frame_wh
        u, v = uv[:, :, 0], uv[:, :, 1]
        inside_u = (u.max(axis=1) > 0) & (u.min(axis=1) < width)
        inside_v = (v.max(axis=1) > 0) & (v.min(axis=1) < height)
        visible: NDArray[np.bool_] = front.all(axis=1) & inside_u & inside_v
        return visible

    def _fill(
        self,
        image: NDArray[np.float32],
        polygons: List[NDArray[np.float64]],
        colour: Tuple[float, float, float],
    ) -> None:
        if polygons:
            cv2.fillPoly(
                image,
                [np.round(p * 16).astype(np.int32) for p in polygons],
                colour,
                lineType=cv2.LINE_AA,
                shift=4,
            )

    def render(
        self,
        position_ned: Tuple[float, float, float],
        camera_to_ned: Quaternion,
        noise_sigma: float = 0.0,
        motion_blur_px: int = 0,
        exposure: float = 1.0,
        jpeg_quality: Optional[int] = None,
        optics_sigma_px: float = 0.0,
        t_s: Optional[float] = None,
    ) -> RenderedFrame:
        """The frame a camera at ``position_ned`` with attitude ``camera_to_ned`` takes, the
        objects where they are at flight time ``t_s`` (without one: where the scene lists
        them).

        ``optics_sigma_px`` is the lens's blur, a Gaussian of that many pixels, before the
        sensor's ``noise_sigma`` and the encoder's ``jpeg_quality``: without it edges are
        as sharp as the polygons' antialiasing makes them."""
        with self._render_lock:
            position = np.asarray(position_ned, dtype=np.float64)
            agl = -position[2] - float(self._heights(position[:1], position[1:2])[0])
            gsd = (
                self.camera.sensor_width_mm
                / self.camera.focal_length_mm
                * max(agl, 0.1)
                / self.frame_wh[0]
            )
            image = self._ground(position, camera_to_ned, gsd)
            scene = self.scene

            # Painted lines.
            count = len(self._markings)
            uv, front = self._project_ne(self._marking_points, position, camera_to_ned)
            uv, front = uv.reshape(count, 4, 2), front.reshape(count, 4)
            visible = self._visible(uv, front)
            self._fill(image, [uv[i] for i in np.flatnonzero(visible)], (215.0, 215.0, 215.0))

            # Objects: shadow, body, glass; all projected at once.
            count = len(scene.objects)
            moved = scene.displacement_ne(t_s)[:, None, :]
            stacked = np.concatenate(
                [scene.corners + moved, self._shadows + moved, self._glass + moved]
            )
            uv_all, front_all = self._project_ne(stacked, position, camera_to_ned)
            uv_all, front_all = uv_all.reshape(3 * count, 4, 2), front_all.reshape(3 * count, 4)
            uv, shadow_uv, glass_uv = uv_all[:count], uv_all[count : 2 * count], uv_all[2 * count :]
            visible = self._visible(uv, front_all[:count])
            visible_ids = np.flatnonzero(visible)
            self._fill(
                image,
                [shadow_uv[i] for i in visible_ids if HEIGHTS_M[scene.objects[i].category] > 0],
                (25.0, 30.0, 30.0),
            )
            boxes: List[Tuple[float, float, float, float]] = []
            categories: List[str] = []
            ids: List[int] = []
            partial: List[int] = []
            width, height = self.frame_wh
            # One fillPoly per colour: an oblique frame shows hundreds of objects.
            by_colour: Dict[Tuple[int, int, int], List[NDArray[np.float64]]] = {}
            glass: List[NDArray[np.float64]] = []
            sides: List[NDArray[np.float64]] = []
            bodies = self._bodies(visible_ids, moved, position, camera_to_ned)
            for index in visible_ids:
                thing = scene.objects[index]
                outline = uv[index]
                if index in bodies:
                    # A body: its silhouette in the sides' shade, its roof in its colour
                    # and its windscreen on the roof; its box is the whole body's.
                    silhouette, roof, windscreen = bodies[index]
                    sides.append(silhouette)
                    by_colour.setdefault(thing.colour, []).append(roof)
                    glass.append(windscreen)
                    outline = silhouette
                else:
                    by_colour.setdefault(thing.colour, []).append(uv[index])
                    if thing.category in ("car", "van", "truck"):
                        glass.append(glass_uv[index])
                if thing.category in CLASSES:
                    x0, y0 = outline.min(axis=0)
                    x1, y1 = outline.max(axis=0)
                    full = (x1 - x0) * (y1 - y0)
                    cx0, cy0 = max(0.0, x0), max(0.0, y0)
                    cx1, cy1 = min(float(width), x1), min(float(height), y1)
                    clipped = max(0.0, cx1 - cx0) * max(0.0, cy1 - cy0)
                    if full > 0 and clipped >= MIN_VISIBLE_FRACTION * full:
                        boxes.append((cx0, cy0, cx1, cy1))
                        categories.append(thing.category)
                        ids.append(thing.object_id)
                    elif clipped > 0:
                        partial.append(thing.object_id)
            self._fill(image, sides, (60.0, 62.0, 64.0))
            for colour, polygons in by_colour.items():
                self._fill(image, polygons, _bgr(colour))
            self._fill(image, glass, (45.0, 40.0, 35.0))

            # Trees last: they stand above the ground (and may hide a little of a car).
            trees = len(scene.trees)
            rings = np.concatenate([self._tree_rings, self._tree_shadows])
            ring_uv, ring_front = self._project_ne(rings, position, camera_to_ned)
            ring_uv, ring_front = (
                ring_uv.reshape(2 * trees, 12, 2),
                ring_front.reshape(2 * trees, 12),
            )
            shown = np.flatnonzero(self._visible(ring_uv[:trees], ring_front[:trees]))
            self._fill(image, [ring_uv[trees + i] for i in shown], (20.0, 40.0, 25.0))
            crowns: Dict[Tuple[int, int, int], List[NDArray[np.float64]]] = {}
            for i in shown:
                crowns.setdefault(scene.trees[i].colour, []).append(ring_uv[i])
            for colour, polygons in crowns.items():
                self._fill(image, polygons, _bgr(colour))

            # The filters write into the one of two buffers the image is not in.
            spare = self._buffer("spare", 3)
            if optics_sigma_px > 0:
                cv2.GaussianBlur(image, (0, 0), optics_sigma_px, dst=spare)
                image, spare = spare, image
            if exposure != 1.0:
                image *= np.float32(exposure)
            if motion_blur_px > 1:
                # Along the image rows: a box filter is the blur of a straight pan.
                cv2.blur(image, (int(motion_blur_px), 1), dst=spare)
                image, spare = spare, image
            if noise_sigma > 0:
                # A window of a unit-noise field made once, at an offset drawn from
                # the pose: fresh noise each frame, deterministic, and a tenth of
                # the cost of drawing 2.8 million normals per frame.
                field = self._noise_field()
                pick = np.random.default_rng(
                    (self.seed * 1_000_003 + hash(tuple(np.round(position, 3)))) % 2**32
                )
                dy = int(pick.integers(0, field.shape[0] - height + 1))
                dx = int(pick.integers(0, field.shape[1] - width + 1))
                image += np.multiply(
                    np.float32(noise_sigma), field[dy : dy + height, dx : dx + width], out=spare
                )
            np.clip(image, 0, 255, out=image)
            out = image.astype(np.uint8)
            if jpeg_quality is not None:
                ok, encoded = cv2.imencode(
                    ".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]
                )
                if ok:
                    out = cv2.imdecode(encoded, cv2.IMREAD_COLOR)
            return RenderedFrame(
                image=out,
                boxes_xyxy=np.array(boxes, dtype=np.float64).reshape(-1, 4),
                categories=tuple(categories),
                object_ids=tuple(ids),
                partial_ids=tuple(partial),
            )

    def render_state(
        self, state: TrueState, fixed_mount: bool = False, **effects: float
    ) -> RenderedFrame:
        """The frame of the simulated flight at one true state (the objects moved to its
        time)."""
        position = (state.north_m, state.east_m, -state.altitude_rel_m)
        return self.render(position, state.camera_to_ned(fixed_mount), t_s=state.t_s, **effects)  # type: ignore[arg-type]


#: A detection matches a true object of its class at this IoU or more.
MATCH_IOU = 0.5


def match_pairs(
    found: FrameDetections, truth: RenderedFrame, class_names: Sequence[str]
) -> List[Tuple[int, int]]:
    """(detection, true object) index pairs of :func:`~onboard.core.boxes.match_boxes`."""
    detections = found.detections
    names = [
        class_names[int(c)] if 0 <= int(c) < len(class_names) else "" for c in detections.classes
    ]
    true_boxes = np.asarray(truth.boxes_xyxy, dtype=np.float64).reshape(-1, 4)
    return match_boxes(
        detections.boxes_xyxy, detections.scores, names, true_boxes, truth.categories, MATCH_IOU
    )


def match_counts(
    found: FrameDetections, truth: RenderedFrame, class_names: Sequence[str]
) -> Tuple[int, int, int]:
    """(true positives, detections, true objects) of :func:`match_pairs`."""
    hits = len(match_pairs(found, truth, class_names))
    return hits, len(found.detections), len(np.asarray(truth.boxes_xyxy).reshape(-1, 4))
