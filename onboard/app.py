"""The one place that wires the service: configuration + sources → a ready service.

``onboard run``, ``onboard sim`` and ``onboard replay`` differ only in the
:class:`~onboard.ports.Sources` they hand to :func:`build_service`: the live
link and camera (:func:`live_sources`), the simulated autopilot and synthetic
camera (:mod:`onboard.sim.flight`), or a flight log (:mod:`onboard.replay`).
Here the experts are opened, the ``info`` message made (a function of the
configuration, the models and the sources), and the sinks chosen — the Zenoh
bus, the flight recorder, and whatever the caller adds — once; nothing
rewrites them afterwards.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hashlib
import json
import platform
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import IO, Any, Dict, List, Optional, Sequence

import numpy as np

from onboard import __version__
from onboard.config import Config
from onboard.core.messages import SCHEMAS
from onboard.pipeline import Experts
from onboard.ports import Sink, Sources
from onboard.service import Service, ServiceReport


def software_versions() -> Dict[str, str]:
    """Versions of everything that changes what the service does."""
    import cv2
    import onnxruntime

    versions = {
        "onboard": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "onnxruntime": onnxruntime.__version__,
        "opencv": cv2.__version__,
    }
    # Modules without a __version__ (zenoh): their distributions' metadata has one.
    for name, distribution in (
        ("zenoh", "eclipse-zenoh"),
        ("pymavlink", "pymavlink"),
        ("mavsdk", "mavsdk"),
        ("mcap", "mcap"),
    ):
        with contextlib.suppress(importlib_metadata.PackageNotFoundError):
            versions[name] = importlib_metadata.version(distribution)
    return versions


def info_message(config: Config, experts: Experts, describe: Dict[str, str]) -> Dict[str, Any]:
    """The ``info`` message: versions, models, the configuration that matters, the sources."""
    models = {}
    for name, detector in experts.detectors.items():
        fixed = detector.spec.fixed_input_wh
        models[name] = {
            "name": detector.spec.name,
            "path": str(detector.path),
            "layout": detector.spec.layout,
            "classes": list(detector.spec.classes),
            "providers": list(detector.model.providers),
            "fixed_input_wh": None if fixed is None else list(fixed),
        }
    camera = config.camera
    return {
        "schema": SCHEMAS["info"],
        "vehicle_id": config.zenoh.vehicle_id,
        "versions": software_versions(),
        "models": models,
        "config": {
            "camera": {
                "image_wh": [camera.image_width_px, camera.image_height_px],
                "sensor_mm": [camera.sensor_width_mm, camera.sensor_height_mm],
                "focal_length_mm": camera.focal_length_mm,
                "mount": camera.mount,
            },
            "capture_source": config.capture.source,
            "telemetry": {
                "backend": config.telemetry.backend,
                "connection": config.telemetry.connection,
                "altitude_priority": list(config.telemetry.altitude_priority),
            },
            "experts": {
                "bev_max_off_nadir_deg": config.experts.bev_max_off_nadir_deg,
                "hysteresis_deg": config.experts.hysteresis_deg,
            },
            "zenoh": {
                "mode": config.zenoh.mode,
                "listen": list(config.zenoh.listen),
                "connect": list(config.zenoh.connect),
                "tls": bool(config.zenoh.tls_root_ca),
            },
            "sources": dict(describe),
        },
    }


def flight_metadata(config: Config, experts: Experts, describe: Dict[str, str]) -> Dict[str, str]:
    """The flight log's ``onboard`` metadata record: versions, configuration, models (with
    their SHA-256), camera and sources, each as JSON."""
    models = {}
    for name, detector in experts.detectors.items():
        digest = hashlib.sha256(Path(detector.path).read_bytes()).hexdigest()
        models[name] = {
            "name": detector.spec.name,
            "path": str(detector.path),
            "sha256": digest,
            "providers": list(detector.model.providers),
        }
    as_dict = dataclasses.asdict(config)
    # Secrets never reach a log: a flight log is shared far more widely than the vehicle.
    as_dict["zenoh"]["password"] = "***" if config.zenoh.password else ""
    as_dict["telemetry"]["signing_key"] = "***" if config.telemetry.signing_key else ""
    return {
        "versions": json.dumps(software_versions()),
        "config": json.dumps(as_dict),
        "models": json.dumps(models),
        "camera": json.dumps(as_dict["camera"]),
        "sources": json.dumps(describe),
    }


@dataclasses.dataclass(frozen=True)
class Recording:
    """Where the flight recorder writes: rotating files in ``[recorder] directory`` (no
    ``path``), or exactly one file; ``metadata`` is added to the log's own."""

    path: Optional[str] = None
    metadata: Dict[str, str] = dataclasses.field(default_factory=dict)


def build_service(
    config: Config,
    sources: Sources,
    sinks: Sequence[Sink] = (),
    zenoh: bool = True,
    recording: Optional[Recording] = None,
    out: Optional[IO[str]] = None,
    experts: Optional[Experts] = None,
) -> Service:
    """A ready service over ``sources``: the experts opened, the Zenoh bus (``zenoh``) and
    the flight recorder (``recording``) first among its sinks, the tracks to MAVLink
    (always: a replay's link sends nothing), systemd's notify protocol (where
    ``$NOTIFY_SOCKET`` is set) and Cursor-on-Target (``[cot] enabled``), then ``sinks``. The path of
    each log file the recorder starts is printed to ``out``."""
    from onboard.adapters.cot_sender import CotSender
    from onboard.adapters.recorder import FlightRecorder
    from onboard.adapters.systemd_notify import SystemdNotify
    from onboard.adapters.zenoh_bus import ZenohBus
    from onboard.mavlink_targets import MavlinkTargets

    experts = experts or Experts(config)
    info = info_message(config, experts, sources.describe)
    wired: List[Sink] = []
    targets = MavlinkTargets(config.targets)
    if zenoh:
        wired.append(ZenohBus(config.zenoh, info=lambda: info, on_target=targets.select_payload))
    if recording is not None:
        wired.append(
            FlightRecorder(
                config.recorder,
                {**flight_metadata(config, experts, sources.describe), **recording.metadata},
                name=f"onboard-{config.zenoh.vehicle_id}",
                on_file=None if out is None else _announce(out),
                path=recording.path,
            )
        )
    from scipy.optimize import linear_sum_assignment

    wired.append(targets)
    # Under systemd (Type=notify) only: elsewhere $NOTIFY_SOCKET is unset and it says nothing.
    wired.append(SystemdNotify(config.service))
    if config.cot.enabled:
        wired.append(CotSender(config.cot, config.zenoh.vehicle_id))
    return Service(config, sources, [*wired, *sinks], experts, info, linear_sum_assignment)


def recording_of(config: Config) -> Optional[Recording]:
    """The recording ``[recorder]`` asks for in flight: rotating files, or none."""
    return Recording() if config.recorder.enabled else None


def _announce(out: IO[str]) -> Any:
    def announce(path: str) -> None:
        print(f"onboard: recording to {path}", file=out, flush=True)

    return announce


def live_sources(config: Config) -> Sources:
    """The vehicle's own: the autopilot link ``[telemetry]`` names and the camera of
    ``[capture]``."""
    from onboard.adapters.camera import CameraCapture, CaptureOptions
    from onboard.adapters.telemetry_source import open_link

    options = CaptureOptions.from_config(config.capture)
    return Sources(
        open_link=lambda telemetry, raw: open_link(config.telemetry, telemetry, raw),
        open_camera=lambda slot: CameraCapture(config.capture.source, slot, options),
        describe={"camera": config.capture.source, "autopilot": config.telemetry.connection},
    )


async def run_service(
    service: Service, duration_s: Optional[float] = None, stop: Optional[asyncio.Event] = None
) -> ServiceReport:
    """Run until SIGINT or SIGTERM, ``stop``, ``duration_s`` or the source's end."""
    from onboard.runtime import install_stop_signals

    stop = stop or asyncio.Event()
    restore = install_stop_signals(stop)
    timer = None
    if duration_s is not None:
        timer = asyncio.get_event_loop().call_later(duration_s, stop.set)
    try:
        return await service.run(stop)
    finally:
        restore()
        if timer is not None:
            timer.cancel()
