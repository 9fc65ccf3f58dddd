"""What ``onboard run`` will meet, checked before it starts (``onboard config check``).

A configuration can be valid and still not run: a TLS file that is missing, a port
another process holds, a model file that is no ONNX model, a camera folder that is not
there. ``run`` met these after its warm-up, with a traceback, and systemd restarted it in
a loop. Each check here opens what ``run`` would open — a file, a socket, a model — and
closes it again, and says in one line what is wrong and under which key.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import List

from onboard.adapters.sockets import bind_problem
from onboard.adapters.zenoh_bus import ZenohBusError, file_problems
from onboard.adapters.zenoh_router import router_entries
from onboard.config import Config
from onboard.errors import OnboardError
from onboard.pipeline import Experts
from onboard.sections import CaptureConfig, RecorderConfig, RouterConfig, ZenohConfig
from onboard.settings import host_port


def problems(config: Config, models: bool = True) -> List[str]:
    """Every problem ``run`` would meet, one line each naming the key (empty: none).
    ``models``: also load both experts (seconds; ``run`` loads them anyway)."""
    found = [
        *_tls_files(config.zenoh),
        *_zenoh_ports(config.zenoh),
        *_telemetry(config.telemetry.connection),
        *_camera(config.capture),
        *_recorder(config.recorder),
        *_router(config.router),
    ]
    if models:
        found += _models(config)
    return found


def _tls_files(zenoh: ZenohConfig) -> List[str]:
    # The check run makes before Zenoh reads them: regular files within their limits.
    return file_problems(zenoh, "zenoh")


def _router(router: RouterConfig) -> List[str]:
    """The roles of a file that configures ``onboard router`` (its unit's ExecStartPre):
    a user:password file that is missing, or lacks a role's user."""
    if not (router.vehicles or router.ground_stations or router.usrpwd_dictionary):
        return []  # a vehicle's file: no router's roles in it
    try:
        router_entries(router)
    except ZenohBusError as error:
        return [str(error)]
    return []


def _zenoh_ports(zenoh: ZenohConfig) -> List[str]:
    found: List[str] = []
    if zenoh.mode == "client":
        return found  # a client listens nowhere
    for endpoint in zenoh.listen:
        protocol, _, address = endpoint.partition("/")
        if protocol not in ("tcp", "tls", "ws", "udp", "quic"):
            continue
        host, port = host_port(address)
        if port == 0:
            continue  # any free port
        kind = socket.SOCK_DGRAM if protocol in ("udp", "quic") else socket.SOCK_STREAM
        problem = bind_problem(kind, host, port)
        if problem is not None:
            found.append(f"zenoh.listen {endpoint}: {problem.text}")
    return found


def _telemetry(connection: str) -> List[str]:
    if connection.startswith("udpin:"):
        try:
            host, port = host_port(connection[len("udpin:") :])
        except ValueError:
            return []  # the link says what is wrong with the string itself
        problem = bind_problem(socket.SOCK_DGRAM, host, port)
        return [] if problem is None else [f"telemetry.connection {connection}: {problem.text}"]
    device = connection.split(",", 1)[0]
    if device.startswith("/dev/") and not os.path.exists(device):
        return [f"telemetry.connection {connection}: no device {device}"]
    return []


def _camera(capture: CaptureConfig) -> List[str]:
    source = capture.source
    if source.startswith("folder:"):
        folder = source[len("folder:") :]
        return [] if Path(folder).is_dir() else [f"capture.source {source}: no such folder"]
    if "://" in source or "!" in source or source.isdigit() or source == "sim":
        return []  # a stream, a GStreamer pipeline, a camera index: opened at run time
    if capture.may_appear_later:
        return []
    if not os.path.exists(source):
        what = "device" if source.startswith("/dev/") else "file"
        return [
            f"capture.source {source}: no such {what} (or set capture.may_appear_later = true "
            "for a camera that enumerates after start)"
        ]
    return []


def _recorder(recorder: RecorderConfig) -> List[str]:
    if not recorder.enabled:
        return []
    folder = Path(recorder.directory)
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        return [f"recorder.directory {recorder.directory}: {existing} is not a folder"]
    if not os.access(existing, os.W_OK | os.X_OK):
        return [f"recorder.directory {recorder.directory}: {existing} is not writable"]
    return []


def _models(config: Config) -> List[str]:
    try:
        Experts(config)
    except OnboardError as error:
        return [str(error)]
    return []
