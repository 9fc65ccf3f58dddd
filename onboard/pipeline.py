"""The one path a frame takes: expert → plan → resize → infer → decode → georeference → track
→ messages.

:func:`process` is that path, whole: the service's detector thread calls it for
every frame, live, simulated or replayed from a log; only where the plan
inputs and the state at exposure come from differs (the sources decide).
``onboard detect`` and ``onboard bench`` run stills through its detection
half, :func:`detect_frame`.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from numpy.typing import NDArray

from onboard.adapters.detector import OnnxModel, read_labels
from onboard.config import Config
from onboard.core.boxes import Detections
from onboard.core.camera_model import Intrinsics
from onboard.core.decode import (
    Decoder,
    ModelSpec,
    model_policy,
    model_spec,
    thresholds_problem,
    warm_up_inputs,
)
from onboard.core.engines import Input, profile_for
from onboard.core.experts import EXPERTS, ExpertChoice, choose_expert
from onboard.core.georef import GroundPoints, box_pixels, georeference, of_boxes
from onboard.core.ground_plane import GroundView, plan_ground_view, raster_boxes_to_frame
from onboard.core.messages import (
    FrameTimes,
    box_records,
    detection_message,
    expert_record,
    frame_record,
    latency_record,
    tracks_message,
)
from onboard.core.photo_meta import PhotoPose
from onboard.core.resize import (
    bucket_shapes,
    centred,
    plan_for_altitude,
    plan_for_scale,
    plan_letterbox,
    plan_tiles_for_altitude,
    plan_tiles_for_scale,
    policy_target_gsd_m_per_px,
)
from onboard.core.tracker import (
    Assign,
    Measurements,
    TrackerState,
    confirmed_ids,
    cut_by_edge,
    step,
)
from onboard.errors import OnboardError
from onboard.models import model_path
from onboard.ports import FrameDetections, PlanInputs, ProcessedFrame
from onboard.preprocess import prepare_input, warp_to_ground
from onboard.sections import AdaptiveConfig, DetectorConfig
from onboard.types import Frame, Quaternion, ResizePlan, SizeWH, StageTimes, VehicleState

Clock = Callable[[], int]

LOG = logging.getLogger("onboard.detector")


class Detector:
    """One model a frame goes through, whole: its onnxruntime session
    (:class:`~onboard.adapters.detector.OnnxModel`: providers, warm-up, runs), what it is
    (:class:`~onboard.core.decode.ModelSpec`) and what its outputs mean
    (:class:`~onboard.core.decode.Decoder`). Made by :func:`open_detector`."""

    def __init__(self, model: OnnxModel, spec: ModelSpec, decoder: Decoder) -> None:
        self.model = model
        self.spec = spec
        self.decoder = decoder
        self._policies: Dict[AdaptiveConfig, AdaptiveConfig] = {}

    @property
    def path(self) -> str:
        """The model's file."""
        return self.model.path

    def policy(self, configured: AdaptiveConfig) -> AdaptiveConfig:
        """The resize policy for this model (:func:`~onboard.core.decode.model_policy`)."""
        # Asked for every frame, the same configured policy every time: worked out once.
        found = self._policies.get(configured)
        if found is None:
            found = self._policies[configured] = model_policy(configured, self.spec)
        return found

    def prepare(self, image_bgr: NDArray[np.uint8], plan: ResizePlan) -> NDArray[np.float32]:
        """Resize, pad and normalise a frame into the model's NCHW float input, in the
        model's input memory (valid until the next ``prepare``)."""
        spec = self.spec
        width, height = plan.input_wh
        size = max(1, len(plan.tiles)) * 3 * width * height
        return prepare_input(
            image_bgr,
            plan,
            spec.channels,
            spec.input_scale,
            spec.pad_value,
            spec.mean,
            spec.std,
            self.model.input_buffer(size),
        )

    def detect(self, image_bgr: NDArray[np.uint8], plan: ResizePlan) -> Detections:
        """A frame's detections in native pixels, as ``plan`` says."""
        return detect_with_plan(self, image_bgr, plan).detections

    def warm_up_inputs(self, shapes: Sequence[SizeWH], max_batch: int = 1) -> List[Input]:
        """(batch, width, height) of every input :meth:`warm_up` runs."""
        return warm_up_inputs(self.spec, shapes, max_batch)

    def warm_up(
        self,
        shapes: Sequence[SizeWH],
        max_batch: int = 1,
        on_input: Optional[Callable[[], None]] = None,
    ) -> List[SizeWH]:
        """Run every input shape once, so that no engine is built in flight; ``on_input``
        after each. Returns the shapes run (a fixed-size model has one, its own)."""
        inputs = self.warm_up_inputs(shapes, max_batch)
        self.model.warm_up(inputs, 255.0 * self.spec.input_scale, on_input)
        return [(w, h) for b, w, h in inputs if b == 1]


def open_detector(
    path: Union[str, Path],
    config: DetectorConfig,
    layout: Optional[str] = None,
    labels_file: str = "",
) -> Detector:
    """A model ready for frames: its session, its spec, its decoder. ``layout`` and
    ``labels_file`` (empty: ``[detector] labels_file``) override what the model's metadata
    says. A model that cannot be loaded or understood is a one-line DetectorError."""
    model = OnnxModel(path, config)
    labels_path = labels_file or config.labels_file
    labels = read_labels(labels_path)
    spec = model_spec(
        model.signature, model.path, Path(model.path).stem, layout, labels, labels_path
    )
    if spec.classes_warning is not None:
        LOG.warning("%s: %s", model.path, spec.classes_warning)
    return Detector(model, spec, Decoder(spec, config))


def frame_plan(
    detector: Detector,
    native_wh: SizeWH,
    altitude_agl_m: Optional[float],
    config: Config,
    gsd_tiles: bool = False,
) -> ResizePlan:
    """The one place that decides how a frame becomes the model input: a dynamic model gets
    the adaptive plan at the model's reference; a fixed-input model GSD tiles where
    ``gsd_tiles`` (the BEV expert's nadir frames, with an altitude) and ``[detector]
    fixed_input = "tiles"``, else the letterbox."""
    fixed = detector.spec.fixed_input_wh
    policy = detector.policy(config.adaptive)
    if fixed is not None:
        tiles = gsd_tiles and config.detector.fixed_input == "tiles"
        if tiles and altitude_agl_m is not None:
            return plan_tiles_for_altitude(
                native_wh, altitude_agl_m, config.camera, policy, fixed, config.detector.max_tiles
            )
        plan = plan_letterbox(native_wh, fixed)
    elif altitude_agl_m is None:
        raise ValueError(f"{detector.path}: an adaptive model needs the altitude")
    else:
        plan = plan_for_altitude(native_wh, altitude_agl_m, config.camera, policy)
    return centred(plan) if detector.spec.padding == "centre" else plan


def detect_frame(
    detector: Detector,
    image_bgr: NDArray[np.uint8],
    altitude_agl_m: Optional[float],
    config: Config,
    clock_ns: Clock = time.perf_counter_ns,
    gsd_tiles: bool = False,
) -> FrameDetections:
    """Plan for the altitude (GSD tiles or a letterbox for a fixed-size model, see
    :func:`frame_plan`), then detect, timed."""
    native_wh = (int(image_bgr.shape[1]), int(image_bgr.shape[0]))
    started = clock_ns()
    plan = frame_plan(detector, native_wh, altitude_agl_m, config, gsd_tiles)
    return detect_with_plan(detector, image_bgr, plan, clock_ns, started)


def detect_with_plan(
    detector: Detector,
    image_bgr: NDArray[np.uint8],
    plan: ResizePlan,
    clock_ns: Clock = time.perf_counter_ns,
    started_ns: Optional[int] = None,
) -> FrameDetections:
    """Resize, infer and decode a frame as ``plan`` says, timed (from ``started_ns``, when
    planning came first)."""
    started = clock_ns() if started_ns is None else started_ns
    tensor = detector.prepare(image_bgr, plan)
    resized = clock_ns()
    outputs = detector.model.run(tensor)
    inferred = clock_ns()
    found = detector.decoder.decode(outputs, plan)
    decoded = clock_ns()
    times = StageTimes(resized - started, inferred - resized, decoded - inferred)
    return FrameDetections(plan, found, times)


def ground_view(
    detector: Detector,
    intrinsics: Intrinsics,
    camera_to_ned: Quaternion,
    altitude_agl_m: float,
    config: Config,
) -> Tuple[Optional[GroundView], str]:
    """The ground plane of a frame for ``detector`` (at its target GSD, within [experts]
    ground_max_*, no larger than its largest input for the frame's size), or None and why
    not."""
    policy = detector.policy(config.adaptive)
    experts = config.experts
    frame_wh = (intrinsics.width_px, intrinsics.height_px)
    return plan_ground_view(
        intrinsics,
        camera_to_ned,
        altitude_agl_m,
        policy_target_gsd_m_per_px(policy),
        experts.ground_max_range_m,
        experts.ground_max_stretch,
        experts.ground_max_raster_px,
        ground_input_shapes(frame_wh, policy)[-1],
    )


def ground_input_shapes(frame_wh: SizeWH, policy: AdaptiveConfig) -> List[SizeWH]:
    """The model inputs a frame's ground plane may be given, smallest first: the frame's own
    size buckets (the shapes warmed up before flight, and TensorRT's profile), else the
    largest input of the frame's aspect."""
    shapes = bucket_shapes(frame_wh, policy)
    if shapes:
        return shapes
    width, height = frame_wh
    side = policy.max_input_side_px
    return [
        (side, max(1, side * height // width))
        if width >= height
        else (max(1, side * width // height), side)
    ]


def ground_plan(view: GroundView, frame_wh: SizeWH, policy: AdaptiveConfig) -> ResizePlan:
    """The raster as the adaptive model's input: at scale 1 (it is at the target GSD),
    padded into the smallest of the frame's input shapes that holds it, so that an oblique
    frame never meets the model in a shape it was not warmed up with."""
    plan = plan_for_scale(view.raster_wh, 1.0, policy)
    width, height = plan.resized_wh
    for shape in ground_input_shapes(frame_wh, policy):
        if shape[0] >= width and shape[1] >= height:
            return dataclasses.replace(plan, input_wh=shape, bucket_px=max(shape))
    return plan


def detect_on_ground(
    detector: Detector,
    image_bgr: NDArray[np.uint8],
    view: GroundView,
    config: Config,
    clock_ns: Clock = time.perf_counter_ns,
) -> FrameDetections:
    """An oblique frame through its ground plane: warped onto the raster (already at the
    target GSD: :func:`ground_plan`, or GSD tiles of it for a fixed-input model), detected,
    the boxes mapped back to frame pixels. Timed; the warp counts as the resize."""
    started = clock_ns()
    raster = warp_to_ground(image_bgr, view, detector.spec.pad_value)
    policy = detector.policy(config.adaptive)
    fixed = detector.spec.fixed_input_wh
    native_wh = (int(image_bgr.shape[1]), int(image_bgr.shape[0]))
    if fixed is None:
        plan = ground_plan(view, native_wh, policy)
    elif config.detector.fixed_input == "tiles":
        plan = plan_tiles_for_scale(view.raster_wh, 1.0, policy, fixed, config.detector.max_tiles)
    else:
        plan = plan_letterbox(view.raster_wh, fixed)
    if detector.spec.padding == "centre":
        plan = centred(plan)
    found = detect_with_plan(detector, raster, plan, clock_ns, started)
    boxes = raster_boxes_to_frame(view, found.detections.boxes_xyxy, native_wh)
    detections = Detections(boxes, found.detections.scores, found.detections.classes)
    return FrameDetections(plan, detections, found.times, view)


def detect_still(
    detector_for: Callable[[str], Detector],
    image_bgr: NDArray[np.uint8],
    pose: PhotoPose,
    choice: ExpertChoice,
    config: Config,
) -> Tuple[ExpertChoice, FrameDetections]:
    """A still (``onboard detect``, ``tools/evaluate``) the way the service takes a frame:
    ``choice``'s expert (``detector_for`` opens it) with the still's own camera; on the
    ground plane where chosen and the ground in view allows, else the baseline with the
    reason. Returns the choice as carried out and the detections in the still's pixels."""
    seen = dataclasses.replace(config, camera=pose.camera)
    if choice.view == "ground" and pose.altitude_agl_m is not None:
        wh_px = (int(image_bgr.shape[1]), int(image_bgr.shape[0]))
        intrinsics = Intrinsics.from_camera(pose.camera, wh_px)
        bev = detector_for("bev")
        view, why = ground_view(bev, intrinsics, pose.camera_to_ned, pose.altitude_agl_m, seen)
        if view is not None:
            return choice, detect_on_ground(bev, image_bgr, view, seen)
        choice = ExpertChoice("baseline", f"{choice.reason}, but {why}")
    on_bev = choice.expert == "bev"
    detector = detector_for(choice.expert)
    adaptive = detector.spec.fixed_input_wh is None
    altitude_m = pose.altitude_agl_m if on_bev or adaptive else None
    return choice, detect_frame(detector, image_bgr, altitude_m, seen, gsd_tiles=on_bev)


def open_expert(
    expert: str,
    config: Config,
    model: Optional[str] = None,
    layout: Optional[str] = None,
    labels_file: Optional[str] = None,
) -> Detector:
    """One expert's session: ``model`` (bring your own), else the configured or bundled file;
    ``layout`` and ``labels_file`` override the configured ones and the model's metadata."""
    experts = config.experts
    bev = expert == "bev"
    configured = experts.bev_model if bev else experts.baseline_model
    path = model or str(model_path(expert, configured, config.detector.precision))
    configured_layout = experts.bev_layout if bev else experts.baseline_layout
    labels = labels_file or (experts.bev_labels_file if bev else experts.baseline_labels_file)
    return open_detector(path, config.detector, layout or configured_layout or None, labels)


def check_thresholds(config: Config, detectors: Sequence[Detector]) -> None:
    """A one-line error when ``[detector] class_score_thresholds`` names a class that none of
    ``detectors`` has, under its own name or its mapped one."""
    problem = thresholds_problem(config.detector, [d.decoder for d in detectors])
    if problem is not None:
        raise OnboardError(f"[detector] {problem}")


def warm_up_shapes(detector: Detector, config: Config) -> Tuple[List[SizeWH], int]:
    """The input shapes the detector can meet (the plan's buckets), and the GSD tiles' batch."""
    native_wh = (config.camera.image_width_px, config.camera.image_height_px)
    shapes = bucket_shapes(native_wh, detector.policy(config.adaptive))
    tiles = config.detector.max_tiles if config.detector.fixed_input == "tiles" else 1
    return list(shapes), tiles


def warm_up(detector: Detector, config: Config) -> int:
    """Run every input shape the detector can meet, so none is first seen in flight."""
    return len(detector.warm_up(*warm_up_shapes(detector, config)))


#: Each expert's detector, the (batch, width, height) of every input it can meet, the
#: GSD tiles' batch.
Planned = Dict[str, Tuple[Detector, List[Tuple[int, int, int]], int]]


class Experts:
    """Both experts, and the choice between them frame by frame (with its hysteresis)."""

    def __init__(self, config: Config) -> None:
        self.config = config
        self.detectors: Dict[str, Detector] = {e: open_expert(e, config) for e in EXPERTS}
        self.previous: Optional[str] = None
        check_thresholds(config, list(self.detectors.values()))

    def choose(
        self, off_nadir_deg: Optional[float], altitude_agl_m: Optional[float]
    ) -> ExpertChoice:
        choice = choose_expert(off_nadir_deg, altitude_agl_m, self.previous, self.config.experts)
        self.previous = choice.route
        return choice

    def planned_inputs(self) -> Planned:
        """Each expert's detector, the (batch, width, height) of every input it can meet,
        and the GSD tiles' batch."""
        planned = {}
        for name, detector in self.detectors.items():
            shapes, tiles = warm_up_shapes(detector, self.config)
            planned[name] = (detector, detector.warm_up_inputs(shapes, tiles), tiles)
        return planned

    def profiles(self, planned: Optional[Planned] = None) -> Dict[str, Dict[str, str]]:
        """Each expert's TensorRT profile over its inputs (``planned``, or planned now;
        empty for a model whose input has no dynamic dimension)."""
        out = {}
        for name, (detector, inputs, _) in (planned or self.planned_inputs()).items():
            spec = detector.spec
            dynamic = spec.fixed_input_wh is None or spec.dynamic_batch
            out[name] = profile_for(spec.input_name, inputs).provider_options() if dynamic else {}
        return out

    def warm_up(
        self,
        progress: Optional[Callable[[int, int], None]] = None,
        timed: Optional[Callable[[str, Tuple[int, int, int], float], None]] = None,
    ) -> Dict[str, int]:
        """Every input shape of both experts, before the first frame; ``progress(done,
        total)`` after each input run, ``timed(expert, input, seconds)`` with its time
        (with TensorRT, an expert's first input includes its session's reopening with the
        expert's profile and the engine's build)."""
        planned = self.planned_inputs()
        profiles = self.profiles(planned)
        total = sum(len(inputs) for _, inputs, _ in planned.values())
        done = [0]
        runs = {}
        for name, (detector, inputs, tiles) in planned.items():
            started = [time.monotonic()]
            detector.model.use_profile(profiles[name])
            queue = list(inputs)

            def one_more(
                name: str = name,
                started: List[float] = started,
                queue: List[Tuple[int, int, int]] = queue,
            ) -> None:
                now = time.monotonic()
                done[0] += 1
                if timed is not None:
                    timed(name, queue.pop(0), now - started[0])
                started[0] = now
                if progress is not None:
                    progress(done[0], total)

            shapes = [(w, h) for b, w, h in inputs if b == 1]
            runs[name] = len(detector.warm_up(shapes, tiles, one_more))
        return runs


class Georeferencer:
    """Pixels of a frame to the ground, with the configured errors; intrinsics per frame size
    worked out once."""

    def __init__(self, config: Config) -> None:
        self.config = config
        self._intrinsics: Dict[SizeWH, Intrinsics] = {}

    def intrinsics(self, size_wh: SizeWH) -> Intrinsics:
        found = self._intrinsics.get(size_wh)
        if found is None:
            found = Intrinsics.from_camera(self.config.camera, size_wh)
            self._intrinsics[size_wh] = found
        return found

    def ground_of(
        self, state: VehicleState, boxes_xyxy: Any, size_wh: SizeWH
    ) -> Tuple[Optional[GroundPoints], str]:
        """The ground under each box centre (and each box's size there), or why there is
        none."""
        agl = state.altitude_agl
        if state.camera_to_ned is None:
            return None, "no camera attitude"
        if state.lat_deg is None or state.lon_deg is None:
            return None, "no position"
        if agl is None:
            return None, "no altitude above ground"
        if not agl.value > 0.0:
            # On the ground the camera sees the ground beside it: no point to place.
            return None, f"on the ground (altitude above ground {agl.value:.2f} m)"
        georef = self.config.georef
        ground = georeference(
            box_pixels(boxes_xyxy),
            state.camera_to_ned,
            self.intrinsics(size_wh),
            state.lat_deg,
            state.lon_deg,
            agl.value,
            georef.altitude_sigma_m(agl.source),
            georef.attitude_sigma_deg,
            georef.position_sigma_m,
            georef.max_ground_range_m,
            georef.max_sigma_m,
        )
        return of_boxes(ground), "ok"


class Tracking:
    """The tracks across frames (:mod:`onboard.core.tracker`), kept by the one thread that
    processes frames, in their order; ``assign`` is the linear-assignment solver the
    wiring passes in (SciPy's)."""

    def __init__(self, config: Config, assign: Assign) -> None:
        self.config = config.tracker
        self.assign = assign
        self.state = TrackerState()

    def update(
        self,
        t_ns: int,
        found: Detections,
        names: Sequence[str],
        ground: Optional[GroundPoints],
        size_wh: SizeWH,
    ) -> TrackerState:
        """The tracks after a frame (``size_wh``) exposed at ``t_ns``: its detections as
        measurements, on the ground where georeferenced, else as boxes."""
        boxes = np.asarray(found.boxes_xyxy, dtype=np.float64).reshape(-1, 4)
        nan = np.full(len(boxes), np.nan)
        measurements = Measurements(
            nan if ground is None else np.asarray(ground.lat_deg, dtype=np.float64),
            nan if ground is None else np.asarray(ground.lon_deg, dtype=np.float64),
            nan if ground is None else np.asarray(ground.sigma_m, dtype=np.float64),
            tuple(names),
            np.asarray(found.scores, dtype=np.float64),
            boxes,
            cut_by_edge(boxes, size_wh),
            None if ground is None else ground.extent_m,
        )
        self.state = step(self.state, t_ns, measurements, self.config, self.assign)
        return self.state


def process(
    frame: Frame,
    plan_inputs: PlanInputs,
    state_at_exposure: Callable[[], VehicleState],
    experts: Experts,
    georeferencer: Georeferencer,
    clock_ns: Clock = time.monotonic_ns,
    tracking: Optional[Tracking] = None,
) -> ProcessedFrame:
    """One frame, the whole way: the expert and plan from ``plan_inputs`` (off-nadir angle,
    altitude above ground), resize, infer, decode; then the boxes georeferenced with the
    state at the exposure — asked for only after inference, so that telemetry has had the
    time to reach the exposure and the state is interpolated, not extrapolated — the
    tracks updated (``tracking``, at the exposure's time), and the ``detections`` and
    ``tracks`` messages. Raises what a bad frame raises (the caller counts it)."""
    config = experts.config
    taken_ns = clock_ns()
    off_nadir_deg, altitude_agl_m, camera_q = plan_inputs
    choice = experts.choose(off_nadir_deg, altitude_agl_m)
    view = None
    if choice.view == "ground":
        view, why = None, "camera attitude unknown"
        if camera_q is not None and altitude_agl_m is not None:
            intrinsics = georeferencer.intrinsics(frame.size_wh)
            view, why = ground_view(
                experts.detectors["bev"], intrinsics, camera_q, altitude_agl_m, config
            )
        if view is None:
            choice = ExpertChoice("baseline", f"{choice.reason}, but {why}")
    detector = experts.detectors[choice.expert]
    if view is not None:
        result = detect_on_ground(detector, frame.image, view, config, clock_ns)
    else:
        bev = choice.expert == "bev"
        result = detect_frame(
            detector, frame.image, altitude_agl_m, config, clock_ns, gsd_tiles=bev
        )
    inferred_ns = clock_ns()
    state = state_at_exposure()
    ready_ns = clock_ns()
    found = result.detections
    ground, georef_reason = georeferencer.ground_of(state, found.boxes_xyxy, frame.size_wh)
    names = tuple(detector.decoder.mapped_name(int(c)) for c in found.classes)
    tracks = None
    if tracking is not None:
        tracks = tracking.update(frame.t_local_ns, found, names, ground, frame.size_wh)
    nan = [float("nan")] * len(found)
    boxes = box_records(
        found.boxes_xyxy.tolist(),
        found.scores.tolist(),
        names,
        [detector.decoder.class_name(int(c)) for c in found.classes],
        nan if ground is None else ground.lat_deg.tolist(),
        nan if ground is None else ground.lon_deg.tolist(),
        nan if ground is None else ground.sigma_m.tolist(),
        None if tracks is None else confirmed_ids(tracks),
    )
    done_ns = clock_ns()
    times = FrameTimes(frame.t_read_ns, taken_ns, inferred_ns, ready_ns, done_ns, result.times)
    message = detection_message(
        config.zenoh.vehicle_id,
        frame_record(frame, state.t_boot_ns),
        state,
        expert_record(
            choice, detector.spec.name, off_nadir_deg, altitude_agl_m, camera_q, result.ground_view
        ),
        result.plan,
        latency_record(times),
        georef_reason,
        boxes,
    )
    tracked = None
    if tracks is not None:
        tracked = tracks_message(
            config.zenoh.vehicle_id, frame.index, frame.t_local_ns, choice.expert, tracks
        )
    return ProcessedFrame(
        frame, state, choice, result, ground, names, message, plan_inputs, tracks, tracked
    )
