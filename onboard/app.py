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
import platform
from importlib import metadata as importlib_metadata
from typing import IO, Any, Dict, List, Optional, Sequence

import cv2
import numpy as np
import onnxruntime
from scipy.optimize import linear_sum_assignment

from onboard.adapters.camera import CameraCapture, CaptureOptions
from onboard.adapters.cot_sender import CotSender
from onboard.adapters.recorder import FlightRecorder
from onboard.adapters.systemd_notify import SystemdNotify
from onboard.adapters.telemetry_source import open_link
from onboard.adapters.video_out import VideoOut
from onboard.adapters.zenoh_bus import ZenohBus
from onboard.config import Config
from onboard.core.camera_protocol import identity_of
from onboard.core.messages import (
    ModelRecord,
    flight_metadata,
    info_message,
    model_record,
)
from onboard.mavlink_targets import MavlinkTargets
from onboard.pipeline import Experts
from onboard.ports import Sink, Sources
from onboard.runtime import install_stop_signals
from onboard.service import Service, ServiceReport
from onboard.version import __version__


def software_versions() -> Dict[str, str]:
    """Versions of everything that changes what the service does."""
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


def model_records(experts: Experts) -> Dict[str, ModelRecord]:
    """Each expert's model as the ``info`` message and the flight log name it."""
    return {
        name: model_record(detector.spec, detector.model.providers)
        for name, detector in experts.detectors.items()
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
    ``$NOTIFY_SOCKET`` is set), Cursor-on-Target (``[cot] enabled``) and the annotated video
    (``[video_out] enabled``), then ``sinks``. The path of
    each log file the recorder starts is printed to ``out``."""
    experts = experts or Experts(config)
    # Worked out once, for the info message and the flight log alike.
    versions = software_versions()
    models = model_records(experts)
    info = info_message(
        config.zenoh,
        versions,
        models,
        config.camera,
        config.capture.source,
        config.telemetry,
        config.experts,
        sources.describe,
    )
    wired: List[Sink] = []
    camera = identity_of(config.mavlink_camera, config.camera, __version__, config.video_out)
    targets = MavlinkTargets(config.targets, camera, config.mavlink_camera.component_id)
    if zenoh:
        wired.append(ZenohBus(config.zenoh, info=lambda: info, on_target=targets.select_payload))
    if recording is not None:
        wired.append(
            FlightRecorder(
                config.recorder,
                {
                    **flight_metadata(
                        dataclasses.asdict(config),
                        versions,
                        models,
                        {n: d.model.model_sha256() for n, d in experts.detectors.items()},
                        sources.describe,
                    ),
                    **recording.metadata,
                },
                name=f"onboard-{config.zenoh.vehicle_id}",
                on_file=None if out is None else _announce(out),
                path=recording.path,
                # A log's replay has no deadline to keep: its recorder waits, drops nothing.
                wait=sources.lossless,
                wall_offset_ns=sources.wall_offset_ns,
            )
        )
    wired.append(targets)
    # Under systemd (Type=notify) only: elsewhere $NOTIFY_SOCKET is unset and it says nothing.
    wired.append(SystemdNotify(config.service))
    if config.cot.enabled:
        wired.append(CotSender(config.cot, config.zenoh.vehicle_id))
    if config.video_out.enabled:
        wired.append(VideoOut(config.video_out))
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
