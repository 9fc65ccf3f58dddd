"""The interfaces the service, its sources and its sinks share.

Adapters import this module, never :mod:`onboard.service`: a sink (the Zenoh
bus, the flight recorder, the simulator's score) receives what
:func:`onboard.pipeline.process` made of a frame; a source (the live link and
camera, the simulated ones, a flight log) opens a telemetry link and a camera
into the latest-frame slot, and may say how each frame's plan inputs and
state at exposure are found (a log does: from what the flight recorded).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import (
    Any,
    AsyncContextManager,
    Callable,
    Dict,
    List,
    Mapping,
    NamedTuple,
    Optional,
    Protocol,
    Sequence,
    Tuple,
)

from onboard.core.boxes import Detections
from onboard.core.camera_protocol import CommandHandler
from onboard.core.experts import ExpertChoice
from onboard.core.georef import GroundPoints
from onboard.core.ground_plane import GroundView
from onboard.core.link_health import LinkHealth
from onboard.core.messages import CameraReport, DetectionsMessage, TracksMessage
from onboard.core.targets import MavlinkOut
from onboard.core.telemetry import Telemetry
from onboard.core.tracker import TrackerState
from onboard.runtime import LatestFrameSlot
from onboard.types import Frame, Quaternion, ResizePlan, StageTimes, VehicleState


class PlanInputs(NamedTuple):
    """What a frame's expert and plan come from: the camera axis's angle from straight
    down, the height above the ground and the camera's attitude (the ground plane's
    homography) at its exposure (None: not known)."""

    off_nadir_deg: Optional[float]
    altitude_agl_m: Optional[float]
    camera_to_ned: Optional[Quaternion] = None


#: Called with (local arrival ns, "in" or "out", the frame's bytes) for every MAVLink frame.
RawListener = Callable[[int, str, bytes], None]


@dataclass(frozen=True)
class FrameDetections:
    """A frame's plan, what was found in it, and what each stage cost."""

    plan: ResizePlan
    detections: Detections
    times: StageTimes
    #: The ground plane the plan is of (None: the plan is of the frame).
    ground_view: Optional[GroundView] = None


@dataclass(frozen=True)
class ProcessedFrame:
    """Everything known about one frame after the pipeline: for sinks that want more than
    its message (the image, the arrays, the state)."""

    frame: Frame
    state: VehicleState
    choice: ExpertChoice
    result: FrameDetections
    ground: Optional[GroundPoints]
    class_names: Tuple[str, ...]
    message: DetectionsMessage
    plan_inputs: PlanInputs
    #: The tracks after this frame, and their ``tracks`` message (None: not tracked).
    tracks: Optional[TrackerState] = None
    tracks_message: Optional[TracksMessage] = None


class Sink:
    """Where the service's output goes; every method runs on the publishing task (or, for
    ``raw_mavlink``, on the link's side) and must not block for long.

    A sink that sets ``status_name`` adds ``status()`` to every status message under that
    key; one that sets ``wants_raw_mavlink`` is given every MAVLink frame's bytes.
    """

    status_name: Optional[str] = None
    wants_raw_mavlink = False

    async def __aenter__(self) -> Sink:
        return self

    async def __aexit__(self, *exc: object) -> None:
        return None

    def put(self, topic: str, message: Mapping[str, Any], data: bytes) -> None:
        """One message: ``detections``, ``tracks``, ``telemetry`` or ``status``; ``data`` is
        its JSON (:func:`onboard.core.messages.encoded`), made once for every sink."""

    def frame(self, processed: ProcessedFrame) -> None:
        """The frame behind the last ``detections`` message, with its image and arrays."""

    def raw_mavlink(self, arrival_ns: int, direction: str, data: bytes) -> None:
        """One MAVLink frame as it crossed the link (only when ``wants_raw_mavlink``)."""

    def warm_up_progress(self, done: int, total: int, building: str = "") -> None:
        """``done`` of the experts' ``total`` input shapes have run (before the run starts);
        ``building``: the TensorRT engines being built on the way, and why (empty: none)."""

    def attach_link(self, link: Link) -> None:
        """The open telemetry link, before the first message (a sink that sends MAVLink
        keeps it)."""

    def status(self) -> Dict[str, Any]:
        """This sink's part of the status message (only with a ``status_name``)."""
        return {}


class Link(Protocol):
    """What the service asks of an open telemetry link."""

    def health(self) -> LinkHealth: ...

    def send(self, messages: Sequence[MavlinkOut], component: Optional[int] = None) -> int:
        """Send these messages from the onboard component, or from ``component`` (one
        :meth:`serve_component` serves); how many went out (a link that cannot send, or
        has no autopilot yet, sends none)."""
        ...

    def serve_component(
        self, component: int, heartbeat: MavlinkOut, on_command: CommandHandler
    ) -> None:
        """Speak for another component of ours too (the MAVLink camera): ``heartbeat``
        with the link's own, every COMMAND_LONG addressed to it that passes the link's
        checks to ``on_command``, and its answers sent from it."""
        ...


class CaptureState(CameraReport, Protocol):
    """What the service reads of a camera's status (``CaptureStatus``): what the status
    message says of it, its CPU time and its events."""

    cpu_ns: int
    history: List[str]


class Camera(Protocol):
    """An open camera: it fills the slot on its own thread, and reports its status."""

    @property
    def status(self) -> CaptureState: ...


class FrameTiming(Protocol):
    """How a source other than a live one gives each frame's inputs (a log: as recorded).

    Both are called on the detector's thread, in frame order.
    """

    def plan_inputs(self, frame: Frame, telemetry: Telemetry) -> PlanInputs:
        """The off-nadir angle and altitude the frame's expert and plan come from."""
        ...

    def state_at_exposure(self, frame: Frame, telemetry: Telemetry) -> VehicleState:
        """The vehicle state the frame's boxes are georeferenced with."""
        ...

    def frame_over(self, frame: Frame) -> None:
        """The detector is done with the frame (processed, or failed on the way)."""
        ...


class Pace(Protocol):
    """A source's own time, for the service's periodic messages: a log's, as far as it
    has been played (a replay publishes its telemetry and status on the log's time, at
    the log's rates, whatever the speed)."""

    @property
    def start_ns(self) -> int:
        """Where the source's time begins."""
        ...

    async def reach(self, t_ns: int) -> bool:
        """Return once the source has been played to ``t_ns`` — its telemetry fed up to
        there, at the replay's speed — True; False once ``t_ns`` is past its end (all of it
        played)."""
        ...

    @property
    def frameless(self) -> bool:
        """The source holds no frame (a log of telemetry alone): the service then says at
        each status that it tracks nothing, with a tracks message of no frame."""
        ...


@dataclass(frozen=True)
class Sources:
    """What the service reads: a telemetry link and a camera, and how frames are timed.

    ``open_link(telemetry, raw_listeners)`` and ``open_camera(slot)`` return async context
    managers (entered by the service, in order). ``timing`` None: live — the plan inputs
    at the exposure as known when the frame is taken, the state once telemetry has
    reached the exposure.
    ``lossless``: the camera waits for the detector instead of replacing frames (a log).
    ``stamp_ns``: the time the status and telemetry messages are stamped with, and the
    vehicle state they carry read at — a replay's is the log's, as far as it has been
    played (None: the service's clock, live).
    ``pace``: the source's own time, which the periodic telemetry and status messages
    follow (None: they follow the service's clock).
    """

    open_link: Callable[[Telemetry, Sequence[RawListener]], AsyncContextManager[Link]]
    open_camera: Callable[[LatestFrameSlot], AsyncContextManager[Camera]]
    describe: Dict[str, str] = field(default_factory=dict)
    timing: Optional[FrameTiming] = None
    lossless: bool = False
    stamp_ns: Optional[Callable[[], int]] = None
    pace: Optional[Pace] = None
    #: The wall clock less the source's clock (a log: its flight's), for the timestamps
    #: that want a date (Foxglove's); None: this machine's.
    wall_offset_ns: Optional[int] = None
    #: What the status calls the camera (None: ``[capture] source``; a replay: "replay").
    camera_name: Optional[str] = None
