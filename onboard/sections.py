"""The configuration's sections: every key of the TOML file, declared once.

Each section is a frozen dataclass; each key one field of it, with its type
(the annotation), default, unit, documentation and checks
(:func:`onboard.settings.setting`). :mod:`onboard.config` loads a file into
them (and re-exports them), ``onboard config example`` and
``onboard config reference`` print them, and docs/configuration.md is
generated from them. The value types the sections' properties return are
:mod:`onboard.types`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

from onboard.settings import (
    at_least,
    bytes_at_most,
    each,
    each_value,
    greater_than,
    hex_key,
    length_at_most,
    length_in,
    mavlink_connection,
    name_chunk,
    not_empty,
    one_of,
    optional_udp_address,
    setting,
    stays_inside,
    strictly_increasing,
    udp_address,
    unique_and_some,
    video_url,
    within,
    zenoh_endpoint,
    zero_or_within,
)
from onboard.types import SizeWH

MOUNT_KINDS = ("gimbal", "fixed")
#: OpenCV accepts these numbers of distortion coefficients.
DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)


# The configuration's sections: each key declared once, with its type (the
# annotation), default, unit, documentation and checks (onboard.settings). A table
# reads best as a table: the formatter leaves these alone.
# fmt: off
@dataclass(frozen=True)
class CameraConfig:
    """The camera: a pinhole model and its mount. The defaults describe the simulated camera
    (a 1/2.3-inch sensor cropped to 16:9 behind a 4.5 mm lens); a real vehicle must set its
    own."""

    sensor_width_mm: float = setting(
        6.17, "mm", "Width of the sensor area that the image covers.", greater_than(0))
    sensor_height_mm: float = setting(
        3.47, "mm", "Height of the sensor area that the image covers (cropped, for a 16:9 "
        "mode of a 4:3 sensor).", greater_than(0))
    focal_length_mm: float = setting(
        4.5, "mm", "Focal length of the lens (the real one, not the 35 mm equivalent).",
        greater_than(0))
    image_width_px: int = setting(
        1280, "px", "Width of the frames as captured.", within(16, 16384))
    image_height_px: int = setting(
        720, "px", "Height of the frames as captured.", within(16, 16384))
    principal_point_px: Optional[Tuple[float, float]] = setting(
        None, "px", "Principal point [cx, cy] in native pixels. Unset: the image centre.",
        length_in((2,)), example=[640.0, 360.0])
    distortion: Tuple[float, ...] = setting(
        (), "", "OpenCV distortion coefficients [k1, k2, p1, p2(, k3, ...)]; empty: none. "
        "Each within ±100 (a fisheye's are a few units).",
        length_in(DISTORTION_LENGTHS), each(within(-100, 100)))
    mount: str = setting(
        "gimbal", "", '"gimbal": the camera attitude comes from the autopilot\'s gimbal '
        'messages; "fixed": the camera is fixed to the airframe at the angles below.',
        one_of(MOUNT_KINDS))
    fixed_pitch_deg: float = setting(
        -90.0, "deg", "Fixed mount: optical-axis pitch relative to the airframe; -90 is "
        "straight down (nadir), 0 along the nose.", within(-90, 90))
    fixed_roll_deg: float = setting(
        0.0, "deg", "Fixed mount: roll about the optical axis.", within(-180, 180))
    fixed_yaw_deg: float = setting(
        0.0, "deg", "Fixed mount: yaw relative to the nose, positive to the right.",
        within(-180, 180))

    @property
    def image_wh(self) -> SizeWH:
        return (self.image_width_px, self.image_height_px)


@dataclass(frozen=True)
class AdaptiveConfig:
    """The Adaptive Resizer: every nadir frame is resized so that the reference object covers
    the reference area in the model input, whatever the altitude."""

    reference_class: str = setting(
        "car", "", "Class whose typical size fixes the target ground sample distance.",
        not_empty)
    reference_length_m: float = setting(
        4.5, "m", "Typical length of the reference object.", greater_than(0))
    reference_width_m: float = setting(
        1.8, "m", "Typical width of the reference object.", greater_than(0))
    reference_area_px2: float = setting(
        450.0, "px²", "Area the reference object shall cover in the model input (450: a car "
        "33.5 px long, which detectors trained on COCO-like imagery find). A model that "
        "carries its own reference (onboard.reference) runs at that one instead: the bundled "
        "BEV expert at 225.", greater_than(0))
    stride_px: int = setting(
        8, "px", "Model stride: every input side is a multiple of it.", greater_than(0))
    min_input_side_px: int = setting(
        64, "px", "Smallest shorter side of the model input (a multiple of stride_px).",
        within(8, 4096))
    max_input_side_px: int = setting(
        1536, "px", "Largest longer side of the model input (a multiple of stride_px).",
        within(8, 8192))
    max_upscale: float = setting(
        2.0, "", "Largest enlargement of a frame; above it the objects stay smaller than the "
        "reference area.", at_least(1))
    buckets_px: Tuple[int, ...] = setting(
        (128, 192, 256, 320, 384, 512, 640, 768, 896, 1024, 1280, 1536), "px",
        "Allowed lengths of the model input's longer side, increasing, multiples of "
        "stride_px, the last equal to max_input_side_px; each is one TensorRT engine shape, "
        "warmed up at start. Empty: stride rounding only.",
        each(greater_than(0)), strictly_increasing)
# fmt: on


#: Output layouts the detector decodes (onboard.core.boxes).
LAYOUTS = (
    "onboard",
    "yolov8",
    "yolov5",
    "yolox",
    "yolox-decoded",
    "efficientdet",
    "detr",
    "nms",
)
#: How a fixed-input model sees a nadir frame.
FIXED_INPUT_POLICIES = ("tiles", "letterbox")
#: What happens to the classes a class map does not name.
UNMAPPED_POLICIES = ("keep", "drop")
#: [detector] precision: the bundled experts' weights (onboard/models: bev.onnx or bev.int8.onnx).
PRECISIONS = ("fp32", "int8")

#: Sources of the altitude above ground, as the configuration names them.
ALTITUDE_SOURCES = ("rangefinder", "terrain", "relative", "barometric")
BACKENDS = ("pymavlink", "mavsdk")


# fmt: off
@dataclass(frozen=True)
class TelemetryConfig:
    """The link to the autopilot, and how its telemetry becomes the vehicle state at each
    frame's exposure. Defaults listen on loopback UDP for a simulated or forwarded
    autopilot."""

    backend: str = setting(
        "pymavlink", "", '"pymavlink" or "mavsdk" (the MAVSDK library decodes what the '
        "pymavlink link's connection and checks let in: lock, pinning and signing alike; "
        'see docs/telemetry.md).', one_of(BACKENDS))
    connection: str = setting(
        "udpin:127.0.0.1:14550", "", "pymavlink connection string: udpin:HOST:PORT, "
        "udpout:HOST:PORT, tcp:HOST:PORT, or a serial port with its baud rate such as "
        "/dev/ttyTHS0,921600.", mavlink_connection)
    system_id: int = setting(
        0, "", "Autopilot system id to lock onto; 0: the first autopilot whose heartbeat is "
        "steady (2 in a row), re-locking when it has been silent for relock_after_s and "
        "another, not heard while it spoke, is steady.",
        within(0, 255))
    component_id: int = setting(
        0, "", "Autopilot component id to lock onto; 0: the one whose heartbeat locks.",
        within(0, 255))
    state_components: Tuple[int, ...] = setting(
        (154, 171, 172, 173, 174, 175), "", "Components of the locked system, besides the "
        "autopilot's, whose messages may change the vehicle state: gimbals "
        "(MAV_COMP_ID_GIMBAL 154, GIMBAL2-6 171-175). Any other component is refused and "
        "counted.", each(within(1, 255)))
    signing_key: str = setting(
        "", "", "MAVLink 2 signing key, 64 hexadecimal digits (32 bytes), the key set on the "
        "autopilot: unsigned and wrongly signed frames are then rejected and counted, and our "
        "frames are signed. Empty: nothing is verified, and signed frames are counted as "
        "signed by an unknown key.", hex_key)
    source_system: int = setting(
        1, "", "Our own system id (the vehicle's, usually 1).", within(1, 255))
    source_component: int = setting(
        191, "", "Our component id; 191 is MAV_COMP_ID_ONBOARD_COMPUTER.", within(1, 255))
    heartbeat_hz: float = setting(1.0, "Hz", "Rate of our HEARTBEAT.", greater_than(0))
    timesync_hz: float = setting(
        10.0, "Hz", "Rate of our TIMESYNC requests; more exchanges, a better best round "
        "trip.", greater_than(0))
    request_streams: bool = setting(
        True, "", "Ask the autopilot for the streams needed (MAV_CMD_SET_MESSAGE_INTERVAL), "
        "at lock and again after a reboot or a lost link.")
    altitude_priority: Tuple[str, ...] = setting(
        ("rangefinder", "terrain", "relative", "barometric"), "",
        "Sources of the altitude above ground, best first; the first fresh one is used: "
        "rangefinder (down, within range), terrain (terrain database or bottom clearance), "
        "relative (above home), barometric (above the ground pressure at start).",
        each(one_of(ALTITUDE_SOURCES)), unique_and_some)
    rangefinder_max_m: float = setting(
        40.0, "m", "Rangefinder readings beyond this are not used, whatever the sensor's own "
        "maximum.", greater_than(0))
    max_age_ms: float = setting(
        500.0, "ms", "A value older than this at a frame's exposure is stale and not used.",
        greater_than(0))
    max_extrapolation_ms: float = setting(
        200.0, "ms", "A value is extrapolated past its newest sample by at most this (200 ms "
        "rides out one lost packet of a 10 Hz stream).", at_least(0))
    ground_pressure_samples: int = setting(
        10, "", "Pressure samples averaged at start as the ground reference of barometric "
        "altitude (start the service on the ground).", greater_than(0))
    link_timeout_ms: float = setting(
        3000.0, "ms", "No message from the autopilot for this long: the link is lost.",
        greater_than(0))
    relock_after_s: float = setting(
        30.0, "s", "Another autopilot (or the same ids at another address) takes the lock only "
        "after the locked one has been silent this long, and never one heard while the "
        "locked one spoke: a flood that makes the kernel drop the autopilot's datagrams "
        "silences it for seconds, not for this long. 0: never re-lock.", within(0, 3600))
    autopilot_address: str = setting(
        "", "", "UDP HOST:PORT the autopilot sends from (its router's or its own): only the "
        "autopilot at this address is locked onto, whoever speaks first — the field default "
        "for a known wiring (docs/trust.md). Empty: any address.", optional_udp_address)
    receive_buffer_bytes: int = setting(
        4 * 1024 * 1024, "bytes", "The UDP socket's receive buffer asked of the kernel (it "
        "grants at most net.core.rmem_max): room for bursts and floods before datagrams are "
        "dropped; the kernel's drops are counted in the link's health.",
        within(65536, 256 * 1024 * 1024))
    history_s: float = setting(
        20.0, "s", "Telemetry kept for interpolation.", greater_than(0), within(0, 600))
    min_amsl_m: float = setting(
        -500.0, "m", "Lowest plausible altitude above mean sea level (the Dead Sea shore is "
        "at -430 m); a value below it is rejected and counted.")
    max_amsl_m: float = setting(
        10000.0, "m", "Highest plausible altitude above mean sea level; a value above it is "
        "rejected and counted.")
    max_agl_m: float = setting(
        500.0, "m", "Highest plausible height above the ground or home (a rangefinder "
        "distance, a terrain clearance, a relative altitude); beyond it a value is rejected "
        "and counted. The vehicle's flight envelope: a multirotor survey flies at 120 m, "
        "few drones reach 500.", greater_than(0), within(0, 10000))
    max_climb_rate_mps: float = setting(
        50.0, "m/s", "Fastest plausible climb or descent: a height that changed faster since "
        "the last value accepted is rejected (after 5 in a row the new one is taken), and no "
        "height is extrapolated faster.", greater_than(0))
    max_ground_speed_mps: float = setting(
        100.0, "m/s", "Fastest plausible ground speed: a position that moved faster since the "
        "last one accepted (plus 50 m of GPS noise) is rejected (after 5 in a row the new one "
        "is taken), and no position is extrapolated faster.", greater_than(0))
    height_noise_m: float = setting(
        15.0, "m", "Two sources of one height, or GPS noise, may differ by this much at the "
        "same instant without either being wrong (the climb-rate gate's allowance).",
        at_least(0))
# fmt: on


# fmt: off
@dataclass(frozen=True)
class DetectorConfig:
    """How the ONNX models run. On a Jetson: TensorRT (FP16, engines cached per input shape),
    then CUDA, then CPU; elsewhere the CPU provider."""

    providers: Tuple[str, ...] = setting(
        ("TensorrtExecutionProvider", "CUDAExecutionProvider", "CPUExecutionProvider"), "",
        "onnxruntime execution providers, best first; unavailable ones are skipped with a "
        "logged reason.", not_empty)
    tensorrt_fp16: bool = setting(True, "", "Let TensorRT run in half precision.")
    engine_cache_dir: str = setting(
        "/var/cache/onboard/trt", "", "Where TensorRT keeps the engines it builds (one per "
        "input shape).")
    precision: str = setting(
        "fp32", "", 'The bundled experts\' weights: "fp32", or "int8" — the static INT8 '
        'experts (ONNX QDQ, calibrated on training frames) beside them, 1.6x less CPU a '
        'frame on this x86 CPU for at most 1 AP50 (bench int8, the model card). A model '
        'file configured in [experts] is used as it is. With TensorRT keep "fp32": it '
        'builds FP16 engines from it (tensorrt_fp16).', one_of(PRECISIONS))
    intra_op_threads: int = setting(
        0, "", "Threads within an operator; 0: onnxruntime's default.", at_least(0))
    inter_op_threads: int = setting(
        0, "", "Threads across operators; 0: onnxruntime's default.", at_least(0))
    spin_wait: bool = setting(
        False, "", "onnxruntime's pool threads spin while they wait for work (onnxruntime's "
        "default) instead of sleeping. Off here: on 2 CPU cores with 2 threads sleeping "
        "gave 16 % more BEV frames a second for 27 % less CPU a frame (bench threads), "
        "the spinning threads taking the cores the link, Zenoh and the other expert need.")
    memory_pattern: bool = setting(
        False, "", "onnxruntime's memory pattern (enable_mem_pattern): one block planned "
        "per input shape from its second run on. With the adaptive model's many shapes "
        "it holds a block for each and grows the memory after the warm-up (+500 MB on "
        "the bundled experts, no faster: bench arena); off, the memory is flat once "
        "every shape has run.")
    shared_arena: bool = setting(
        True, "", "One CPU memory arena for both experts (onnxruntime's environment "
        "allocator) instead of one each: 190 MB less on the bundled experts, flat after "
        "the warm-up, no slower (bench arena).")
    score_threshold: float = setting(
        0.3, "", "Detections scoring below this are dropped.", within(0, 1))
    class_score_thresholds: Tuple[Tuple[str, float], ...] = setting(
        (), "", "Per-class score thresholds, by class name, in place of score_threshold (an "
        "inline table such as { person = 0.2, car = 0.4 }).", each_value(within(0, 1)))
    iou_threshold: float = setting(
        0.5, "", "Per-class NMS: a box overlapping a better one by more than this is dropped.",
        within(0, 1))
    merge_classes: Tuple[str, ...] = setting(
        ("car", "van", "truck"), "", "Classes (the service's names) that are one object where "
        "their boxes overlap: NMS runs across them, the best-scoring class kept (a car box and "
        "a truck box on one vehicle are one detection). Empty: NMS within each class only.")
    containment_threshold: float = setting(
        0.7, "", "NMS also drops a box when more than this share of the smaller box lies "
        "inside a better one of its class (or merged classes): the part-length boxes on a "
        "bus or a truck, whose IoU with the whole is small. 1: off.", within(0, 1))
    labels_file: str = setting(
        "", "", "Class names, one a line in class order, for a model that carries none in "
        "its metadata (ours or Ultralytics' names); empty: none. [experts] bev_labels_file "
        "and baseline_labels_file override it per expert.")
    class_map: Tuple[Tuple[str, str], ...] = setting(
        (), "", "Model class → the service's class (an inline table such as { bus = "
        "\"truck\", motorcycle = \"car\" }); messages carry both. Empty: a COCO model gets "
        "the COCO map (car, motorcycle → car; truck, bus → truck; person), any other model "
        "its own names.")
    fixed_input: str = setting(
        "tiles", "", 'A fixed-input model as the BEV expert: "tiles" — the frame resized to the '
        'target GSD and covered by the fewest tiles of the model\'s input, overlapping by the '
        'reference object\'s length — or "letterbox" (the whole frame scaled into one input).',
        one_of(FIXED_INPUT_POLICIES))
    max_tiles: int = setting(
        16, "", "Most GSD tiles per frame (model runs); beyond it the scale is reduced, "
        "recorded as the clamp max_tiles.", within(1, 256))
    unmapped: str = setting(
        "keep", "", 'Classes the class map does not name: "keep" them under their own name, '
        'or "drop" them.', one_of(UNMAPPED_POLICIES))


@dataclass(frozen=True)
class ExpertsConfig:
    """The two detectors: the BEV adaptive expert for frames looking straight down, the
    baseline expert (fixed input size) for oblique ones or when the altitude is unknown.
    Empty paths mean the models bundled with the package."""

    bev_model: str = setting(
        "", "", "ONNX file of the BEV adaptive expert; empty: the bundled one.")
    baseline_model: str = setting(
        "", "", "ONNX file of the baseline expert; empty: the bundled one.")
    bev_layout: str = setting(
        "", "", "Output layout of the BEV model when its metadata does not say: "
        + ", ".join(LAYOUTS) + "; empty: from the metadata.", one_of(("", *LAYOUTS)))
    baseline_layout: str = setting(
        "", "", "Output layout of the baseline model when its metadata does not say; empty: "
        "from the metadata.", one_of(("", *LAYOUTS)))
    bev_labels_file: str = setting(
        "", "", "Class names of the BEV model (one a line), in place of [detector] "
        "labels_file; empty: that one.")
    baseline_labels_file: str = setting(
        "", "", "Class names of the baseline model, in place of [detector] labels_file.")
    bev_max_off_nadir_deg: float = setting(
        15.0, "deg", "Frames whose camera axis is within this angle of straight down go to "
        "the BEV expert.", within(0, 90))
    hysteresis_deg: float = setting(
        3.0, "deg", "A frame leaves the BEV expert only beyond bev_max_off_nadir_deg plus "
        "this, so that a gimbal at the threshold does not flip experts every frame.",
        within(0, 30))
    bev_min_agl_m: float = setting(
        3.0, "m", "Below this height above the ground nadir frames go to the baseline expert "
        "(a vehicle on the ground, taking off or landing: the ground in view is too small "
        "for the BEV expert's resolution).", at_least(0))
    ground_plane: bool = setting(
        True, "", "Oblique frames (beyond bev_max_off_nadir_deg, up to "
        "ground_max_off_nadir_deg) go to the BEV expert through ground-plane resizing: the "
        "frame warped onto the ground at the expert's GSD with the altitude and the camera "
        "attitude at the exposure, its boxes mapped back (docs/detectors.md). Off: they go "
        "to the baseline expert.")
    ground_max_off_nadir_deg: float = setting(
        65.0, "deg", "The most off-nadir angle that goes to the ground plane; beyond it (a "
        "view near the horizon) the baseline expert.", within(0, 90))
    ground_max_range_m: float = setting(
        400.0, "m", "The ground plane reaches at most this far (horizontally) from the point "
        "below the camera.", greater_than(0))
    ground_max_stretch: float = setting(
        2.0, "", "The ground plane reaches only where the frame's own GSD is at most this "
        "many times the expert's target GSD (farther, the warp would only enlarge blur).",
        greater_than(0))
    ground_max_raster_px: int = setting(
        2_000_000, "px", "The most pixels of the ground plane's raster (the far side is cut "
        "first); it also fits the BEV expert's largest input for the frame's size (one of "
        "the shapes warmed up at start: [adaptive] buckets_px).", greater_than(0))
# fmt: on


ZENOH_MODES = ("peer", "client")


# fmt: off
@dataclass(frozen=True)
class ZenohConfig:
    """Detections and status to ground stations over Eclipse Zenoh. The default is a peer
    listening on loopback with multicast scouting off: nothing leaves the machine until
    endpoints are configured."""

    vehicle_id: str = setting(
        "1", "", "This vehicle's name in the key expressions onboard/<vehicle_id>/...; "
        "letters, digits, '-' and '_', at most 64.", name_chunk, length_at_most(64))
    mode: str = setting(
        "peer", "", "Zenoh mode: peer, or client of a router.", one_of(ZENOH_MODES))
    listen: Tuple[str, ...] = setting(
        ("tcp/127.0.0.1:7447",), "", "Endpoints to listen on, such as tcp/0.0.0.0:7447 or "
        "tls/...; empty: none. A client listens nowhere.", each(zenoh_endpoint))
    connect: Tuple[str, ...] = setting(
        (), "", "Endpoints (routers or peers) to connect to, such as tcp/192.168.1.10:7447.",
        each(zenoh_endpoint))
    multicast_scouting: bool = setting(
        False, "", "Find peers by UDP multicast on the local network.")
    tls_root_ca: str = setting(
        "", "", "TLS: the CA certificate (PEM) that signs the peers; empty: no TLS files.")
    tls_certificate: str = setting("", "", "TLS: this node's certificate (PEM).")
    tls_private_key: str = setting("", "", "TLS: this node's private key (PEM).")
    tls_mutual: bool = setting(
        False, "", "TLS: require a certificate signed by tls_root_ca from every peer that "
        "connects (mutual TLS); without, TLS encrypts but lets in a peer that has none.")
    username: str = setting("", "", "User/password authentication: the user.")
    password: str = setting("", "", "User/password authentication: the password.")
    usrpwd_dictionary: str = setting(
        "", "", "User/password authentication: the file of the peers allowed to connect, one "
        "user:password a line (Zenoh's dictionary_file; a router needs the same). Needed when "
        "the node listens: without it every peer is refused.")
    reconnect_max_s: float = setting(
        1.0, "s", "Longest wait between attempts to reach a lost router or peer (the first "
        "is after 0.1 s, then doubled): a client is back within about this long of its "
        "router's return. A client whose router is not up at start opens anyway and "
        "keeps trying; messages until then are counted as dropped.", within(0.1, 60))
    image_hz: float = setting(
        0.0, "Hz", "Processed frames as JPEG on onboard/<vehicle_id>/image at most this often "
        "(by exposure time), for a ground station's Foxglove (onboard gcs --foxglove); 0: "
        "none. Each is about 30-80 KB at 640 px: mind the radio link.", within(0, 30))
    image_max_side_px: int = setting(
        640, "px", "Those images are shrunk to this longer side.", within(64, 4096))
    image_jpeg_quality: int = setting(70, "", "Their JPEG quality.", within(1, 100))


# fmt: off
@dataclass(frozen=True)
class RouterConfig:
    """``onboard router``: a Zenoh router for a fleet (on a ground station or a relay).
    Vehicles and ground stations connect to it as clients; with access control on, each
    vehicle (its username is its vehicle_id) may publish only under
    ``onboard/<vehicle_id>/`` and ground stations may only subscribe, query and select
    a vehicle's target."""

    listen: Tuple[str, ...] = setting(
        ("tcp/127.0.0.1:7447",), "", "Endpoints the router listens on, such as "
        "tcp/0.0.0.0:7447 or tls/0.0.0.0:7447.", each(zenoh_endpoint), not_empty)
    access_control: bool = setting(
        True, "", "Refuse what the fleet's roles do not allow (below); off: every "
        "authenticated node may publish and subscribe anything.")
    vehicles: Tuple[str, ...] = setting(
        (), "", "The vehicles' usernames, each equal to that vehicle's [zenoh] vehicle_id.",
        each(name_chunk))
    ground_stations: Tuple[str, ...] = setting(
        (), "", "The ground stations' usernames.", each(name_chunk))
    usrpwd_dictionary: str = setting(
        "", "", "The user:password file (one a line) of every vehicle and ground station; "
        "a node without a line in it is refused.")
    tls_root_ca: str = setting(
        "", "", "TLS: the CA certificate (PEM) that signs the nodes; empty: no TLS files.")
    tls_certificate: str = setting("", "", "TLS: the router's certificate (PEM).")
    tls_private_key: str = setting("", "", "TLS: the router's private key (PEM).")
    tls_mutual: bool = setting(
        False, "", "TLS: require a certificate signed by tls_root_ca from every node.")


@dataclass(frozen=True)
class CaptureConfig:
    """The camera. Frames are stamped at read time (CLOCK_MONOTONIC) less the exposure
    latency, numbered, and reopened with back-off when the source fails."""

    source: str = setting(
        "sim", "", '"sim" (the synthetic camera, only inside onboard sim), a device index '
        'such as "0", a V4L2 path, an RTSP/HTTP URL, a video file, a GStreamer pipeline '
        '(needs an OpenCV built with GStreamer, as JetPack\'s is), or folder:DIR.', not_empty)
    rate_hz: float = setting(
        5.0, "Hz", "Frame rate of the synthetic camera; other sources deliver at their own "
        "rate.", greater_than(0))
    exposure_latency_ms: float = setting(
        0.0, "ms", "How long before the frame is read its exposure happened (sensor readout, "
        "ISP, driver queue); measure it once per camera.", at_least(0))
    reopen_initial_s: float = setting(
        0.5, "s", "First wait before reopening a failed source; doubled on each failure.",
        greater_than(0))
    reopen_max_s: float = setting(
        8.0, "s", "Longest wait between reopening attempts.", greater_than(0))
    may_appear_later: bool = setting(
        False, "", "The camera device or file may appear after start (a USB camera that "
        "enumerates late): config check does not require it, and run waits for it.")


@dataclass(frozen=True)
class GeorefConfig:
    """The 1-sigma errors behind the ground uncertainty of each detection's latitude and
    longitude: attitude, the vehicle's position, and the altitude of each source."""

    attitude_sigma_deg: float = setting(
        1.0, "deg", "Camera-axis attitude error (vehicle attitude and gimbal together).",
        at_least(0))
    position_sigma_m: float = setting(
        1.5, "m", "Horizontal error of the vehicle's GPS fix.", at_least(0))
    rangefinder_sigma_m: float = setting(
        0.1, "m", "Altitude error of the rangefinder.", at_least(0))
    terrain_sigma_m: float = setting(
        3.0, "m", "Altitude error of terrain clearance (the terrain database's).",
        at_least(0))
    relative_sigma_m: float = setting(
        2.0, "m", "Altitude error of height above home (flat ground assumed).", at_least(0))
    barometric_sigma_m: float = setting(
        1.5, "m", "Altitude error of barometric height over the start's ground pressure.",
        at_least(0))
    landed_sigma_m: float = setting(
        0.3, "m", "Altitude error on the ground (the autopilot says landed): the camera's "
        "mount height, taken as 0.", at_least(0))
    max_ground_range_m: float = setting(
        750.0, "m", "A detection further than this from the point below the camera gets no "
        "latitude and longitude (1.5 × the default [telemetry] max_agl_m): near the horizon a "
        "ray lands kilometres away.", greater_than(0), within(0, 100000))
    max_sigma_m: float = setting(
        50.0, "m", "A detection whose georeferencing 1-sigma exceeds this gets no latitude "
        "and longitude: a position that uncertain misleads more than it tells.",
        greater_than(0), within(0, 100000))

    def altitude_sigma_m(self, source: str) -> float:
        """The altitude error of one source (one of ALTITUDE_SOURCES, or "landed")."""
        sigma: float = getattr(self, f"{source}_sigma_m")
        return sigma


@dataclass(frozen=True)
class TrackerConfig:
    """How tracks are made from the detections, kept and ended (onboard/core/tracker.py)."""

    confirm_hits: int = setting(
        3, "", "A track is confirmed once seen in this many of its last confirm_window "
        "frames (and stays confirmed).", within(1, 100))
    confirm_min_score: float = setting(
        0.5, "", "A track is confirmed only once one of its detections scored at least "
        "this (0: any): a detector's false positives persist at lower scores than real "
        "objects.", within(0, 1))
    confirm_window: int = setting(
        5, "frames", "The frames confirm_hits counts in; a tentative track whose window "
        "holds fewer hits ends.", within(1, 100))
    end_after_s: float = setting(
        3.0, "s", "A track unseen for longer than this ends (or, standing still, is "
        "remembered: remember_s).", within(0.05, 3600))
    remember_s: float = setting(
        120.0, "s", "A confirmed track standing still (still_speed_mps) that ends unseen is "
        "remembered where it stood, out of the published tracks, until this long after it "
        "was last seen: a detection within reid_distance_m of it gives it back its "
        "identity (a survey's next lane sees the parked cars of the last one again; 0: "
        "nothing is remembered).",
        within(0, 3600))
    still_speed_mps: float = setting(
        1.0, "m/s", "A track slower than this when it ends is standing still, and is "
        "remembered.", within(0, 100))
    reid_distance_m: float = setting(
        1.5, "m", "A detection this close to a remembered track, and to no live track "
        "of its group, is that track's object again (cars side by side in a parking lot "
        "stand 2.5 m apart).", within(0.01, 100))
    gate_chi2: float = setting(
        13.8, "", "The association gate: the squared Mahalanobis distance of a detection "
        "to a track's predicted ground position (13.8: chi-square, 2 degrees of freedom, "
        "99.9 %).", within(1, 100))
    acceleration_sigma_mps2: float = setting(
        2.0, "m/s²", "The white-noise acceleration of the constant-velocity model.",
        within(0.01, 50))
    max_distance_m: float = setting(
        6.0, "m", "A detection farther than this from a track's predicted position never "
        "continues it, whatever the gate (a track coasting for seconds has a wide one, and "
        "would take the next car of its lane).", within(0.1, 1000))
    duplicate_iou: float = setting(
        0.4, "", "Detections of one group (vehicles, or one class) overlapping a better one "
        "by more than this much of the smaller box are the same object: one measurement (a "
        "detector's per-class suppression leaves a car box and a van box on one vehicle).",
        within(0.05, 1))
    merge_distance_m: float = setting(
        1.0, "m", "A track closer than this on the ground to an older one of its group is "
        "the same object, and ends (two tracks on one object take its detection in turn; "
        "two cars are never this close).", within(0, 100))
    min_sigma_m: float = setting(
        0.5, "m", "A detection's own ground 1-sigma, at least: a box's centre is not the "
        "object's.", within(0.01, 100))
    box_sigma_share: float = setting(
        0.1, "", "A detection's own ground 1-sigma is at least this share of its box's size "
        "on the ground (corner to corner): a box's centre wanders with its size (a truck's "
        "box that holds half of it in one frame, two cars of a queue in one box).",
        within(0, 1))
    georef_sigma_share: float = setting(
        0.0, "", "How much of a detection's georeferencing 1-sigma the filter takes as the "
        "detection's own noise. Georeferencing's errors (the vehicle's position, attitude "
        "and altitude) are common to a frame's detections and change slowly: they move "
        "every track together and leave the tracks' motion alone; taken as each "
        "detection's own noise, they make the filter smooth over seconds and lag every "
        "car that brakes. The published 1-sigma of a track adds them back.",
        within(0, 1))
    edge_sigma_m: float = setting(
        2.5, "m", "Floor of the ground 1-sigma of a box the frame's edge cuts: its centre "
        "is off the object's by up to half its length (2.5: half a car's).", within(0, 100))
    initial_speed_sigma_mps: float = setting(
        8.0, "m/s", "A new track's speed is unknown: its 1-sigma per axis.", within(0.1, 100))
    min_iou: float = setting(
        0.3, "", "Where georeferencing is withheld, a box continues a track when it "
        "overlaps the track's last box at least this much.", within(0.01, 1))

    @property
    def end_after_ns(self) -> int:
        return round(self.end_after_s * 1e9)


@dataclass(frozen=True)
class TargetsConfig:
    """What the service tells the autopilot and the ground station over MAVLink
    (onboard/core/targets.py): STATUSTEXT announcements of new tracks, from the onboard
    component, and one target as CAMERA_TRACKING_GEO_STATUS and
    CAMERA_TRACKING_IMAGE_STATUS, from the MAVLink camera ([mavlink_camera])."""

    announce: Tuple[str, ...] = setting(
        ("person",), "", "A STATUSTEXT when a confirmed track of one of these classes first "
        "appears; empty: none.", each(not_empty))
    announce_interval_s: float = setting(
        2.0, "s", "At most one announcement per this interval; the others wait their turn "
        "(at most 20; the rest are counted as suppressed).", within(0.1, 3600))
    announce_severity: str = setting(
        "info", "", "The STATUSTEXT severity: info, notice or warning.",
        one_of(("info", "notice", "warning")))
    target: str = setting(
        "newest", "", "Which confirmed track is the target: newest (the latest confirmed of "
        "target_classes), best (the best score) or none.", one_of(("newest", "best", "none")))
    target_classes: Tuple[str, ...] = setting(
        ("person",), "", "The classes a target may be of.", each(not_empty))
    target_hz: float = setting(
        2.0, "Hz", "How often the target's CAMERA_TRACKING_* messages are sent.",
        within(0.1, 50))
    camera_device_id: int = setting(
        0, "", "CAMERA_TRACKING_*'s camera_device_id: 0 for this component's own camera, "
        "1-6 for a camera attached to the autopilot.", within(0, 6))


@dataclass(frozen=True)
class MavlinkCameraConfig:
    """The service as a MAVLink camera (onboard/core/camera_protocol.py): a component of its
    own, with a HEARTBEAT as MAV_TYPE_CAMERA, that QGroundControl and Mission Planner find
    by themselves, ask what it is (CAMERA_INFORMATION, with the tracking capabilities) and
    where its video is (VIDEO_STREAM_INFORMATION), and on whose video the operator draws a
    rectangle or taps a point to pick the target (MAV_CMD_CAMERA_TRACK_RECTANGLE / POINT).
    The target's CAMERA_TRACKING_* messages then come from this component: a ground station
    draws the tracked rectangle only from a camera it knows."""

    component_id: int = setting(
        100, "", "The camera's component id, 100-105 (MAV_COMP_ID_CAMERA to CAMERA6: what "
        "ground stations look for; another MAVLink camera of the vehicle on 100 needs "
        "another). 0: no camera component, and the tracking messages come from the onboard "
        "component ([telemetry] source_component).", zero_or_within(100, 105))
    vendor: str = setting(
        "onboard-detector", "", "CAMERA_INFORMATION's vendor name (at most 32 bytes).",
        not_empty, bytes_at_most(32))
    model: str = setting(
        "onboard", "", "CAMERA_INFORMATION's model name (at most 32 bytes): the name a ground "
        "station lists the camera by.", not_empty, bytes_at_most(32))
    stream: str = setting(
        "none", "", 'The video stream announced by VIDEO_STREAM_INFORMATION: "none", "rtsp", '
        '"rtp-udp" (H.264/H.265 over RTP, QGroundControl\'s default), "mpegts-udp" or '
        '"tcp-mpeg".', one_of(("none", "rtsp", "rtp-udp", "mpegts-udp", "tcp-mpeg")))
    stream_uri: str = setting(
        "", "", "Where the stream is: rtsp and tcp-mpeg, its URL (rtsp://HOST:PORT/PATH); "
        "rtp-udp and mpegts-udp, the UDP port the ground station listens on (QGroundControl's "
        "default is 5600). At most 160 bytes.", bytes_at_most(160))
    stream_encoding: str = setting(
        "h264", "", 'The stream\'s encoding: "h264" or "h265".', one_of(("h264", "h265")))
    stream_rate_hz: float = setting(
        15.0, "Hz", "The stream's frame rate, as announced.", within(0.1, 240))


VIDEO_ENCODERS = ("x264", "jetson")


@dataclass(frozen=True)
class VideoOutConfig:
    """The operator's video (onboard/adapters/video_out.py): every frame the service
    processed, with its boxes, class, score, track and a line of expert, height and angle
    drawn on it, as H.264 over RTP to a ground station (QGroundControl plays
    udp://0.0.0.0:5600 by default). Encoded on a thread of its own from the newest frame
    only: a frame that comes while one is being encoded replaces the one waiting (counted),
    and a slow encoder or a dead network never slows detection. Off by default."""

    enabled: bool = setting(False, "", "Send the annotated video.")
    url: str = setting(
        "udp://127.0.0.1:5600", "", "Where the RTP stream goes: udp://HOST:PORT of the "
        "ground station (QGroundControl's video input listens on port 5600).", video_url)
    width_px: int = setting(
        1280, "px", "The stream's width (even); the frame is fitted inside with its aspect "
        "kept.", within(64, 3840))
    height_px: int = setting(720, "px", "The stream's height (even).", within(64, 2160))
    rate_hz: float = setting(
        15.0, "Hz", "At most this many pictures a second (by exposure time); frames in "
        "between are not sent.", within(0.5, 60))
    bitrate_kbps: int = setting(
        2000, "kbit/s", "The encoder's target bit rate.", within(100, 50_000))
    keyframe_interval_s: float = setting(
        1.0, "s", "A key frame (with SPS and PPS) at least this often: how long a ground "
        "station that joins waits for a picture.", within(0.1, 60))
    encoder: str = setting(
        "x264", "", 'The H.264 encoder: "x264" (software, libx264 in the PyAV wheel, on '
        'any machine) or "jetson" (the Jetson\'s hardware encoder, nvv4l2h264enc through '
        "JetPack's OpenCV with GStreamer; refused at the start where OpenCV has no "
        "GStreamer).", one_of(VIDEO_ENCODERS))
    packet_bytes: int = setting(
        1200, "bytes", "Largest RTP packet (its UDP payload): below the link's MTU, so that "
        "no datagram is fragmented on the way.", within(100, 65_000))
    payload_type: int = setting(
        96, "", "The RTP payload type (dynamic: 96-127; QGroundControl expects 96).",
        within(96, 127))


@dataclass(frozen=True)
class CotConfig:
    """Cursor-on-Target: the confirmed tracks as CoT events over UDP, for ATAK, WinTAK and
    iTAK (onboard/core/cot.py). Off by default; the default address is loopback."""

    enabled: bool = setting(False, "", "Send CoT events.")
    address: str = setting(
        "127.0.0.1:4242", "", "HOST:PORT the events go to: a TAK client's or server's UDP "
        "input, or a multicast group such as 239.2.3.1:6969 (ATAK's SA mesh).", udp_address)
    rate_hz: float = setting(
        1.0, "Hz", "Each track is sent at most this often.", within(0.01, 50))
    stale_s: float = setting(
        10.0, "s", "An event is stale this long after it is sent (a TAK client then drops "
        "the track unless a newer event came).", within(1, 3600))


@dataclass(frozen=True)
class ServiceConfig:
    """The service's rhythm and its queues."""

    status_hz: float = setting(1.0, "Hz", "Rate of the status message.", within(0.01, 100))
    telemetry_hz: float = setting(
        10.0, "Hz", "Rate of the telemetry message (the vehicle state the service holds, "
        "its clock sync and the link's health) on Zenoh and in the flight log, where "
        "Foxglove plots it; 0: none.", within(0, 100))
    publish_queue: int = setting(
        64, "", "Messages waiting for the publishers (Zenoh, the recorder); when full the "
        "oldest is dropped, counted in status.", within(1, 100_000))
    telemetry_wait_ms: float = setting(
        30.0, "ms", "After inference, the georeferencing waits at most this long for "
        "telemetry newer than the frame's exposure, so that the attitude is interpolated "
        "rather than extrapolated.", within(0, 1000))
    ready_link_wait_s: float = setting(
        60.0, "s", "Under systemd (Type=notify): READY=1 once the models are warm and the "
        "autopilot link has locked, or this long after the start without a link (the "
        "status then says so; every frame goes to the baseline expert).", within(0, 3600))
    detector_stall_s: float = setting(
        10.0, "s", "A frame in the detector longer than this is a hung detector: the "
        "watchdog (WatchdogSec) is no longer fed, and systemd restarts the service. Well "
        "above the slowest inference (the warm-up, before READY=1, builds every TensorRT "
        "engine: none is built in flight).", within(0.1, 3600))
# fmt: on


RECORDER_COMPRESSIONS = ("zstd", "lz4", "none")
IMAGE_FORMATS = ("jpeg", "png")


# fmt: off
@dataclass(frozen=True)
class RecorderConfig:
    """The flight recorder: raw MAVLink, the state of each frame, frames as JPEG, detections,
    annotations, positions, status and timings, to MCAP files that Foxglove opens and
    onboard replay reads."""

    enabled: bool = setting(True, "", "Record onboard run and onboard sim.")
    directory: str = setting(
        "runs", "", "Where the logs go (created if missing): an absolute path, or one below "
        "the working directory.", not_empty, stays_inside)
    compression: str = setting(
        "zstd", "", "Chunk compression: zstd, lz4 or none.", one_of(RECORDER_COMPRESSIONS))
    flush_s: float = setting(
        0.5, "s", "The chunk in progress is written at least this often: what a crash can "
        "lose.", within(0.05, 10))
    image_format: str = setting(
        "jpeg", "", "Logged frames as jpeg (small), or png (lossless: a replay sees exactly "
        "the flight's pixels and gives its detections; about 4 times the bytes and CPU).",
        one_of(IMAGE_FORMATS))
    jpeg_quality: int = setting(
        80, "", "JPEG quality of the logged frames.", within(1, 100))
    frame_every: int = setting(
        1, "", "Log the image of every n-th processed frame (detections: all).",
        within(1, 10_000))
    image_max_side_px: int = setting(
        1280, "px", "Logged images are shrunk to this longer side; 0: as captured.",
        within(0, 100_000))
    queue: int = setting(
        512, "", "Records waiting for the writer thread; beyond it new records are dropped "
        "(counted, in status): logging never slows detection. A replay, with no deadline, "
        "waits for the writer instead.", within(1, 1_000_000))
    rotate_mb: float = setting(
        1024.0, "MB", "Start a new file after this size; 0: never.", at_least(0))
    rotate_s: float = setting(
        0.0, "s", "Start a new file after this long; 0: never.", at_least(0))
# fmt: on
