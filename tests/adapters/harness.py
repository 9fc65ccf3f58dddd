"""Fly the simulated autopilot against a real link on loopback UDP, for a few seconds."""

from __future__ import annotations

import asyncio
import socket
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Dict, List, Optional, Sequence

from onboard.adapters.sockets import free_port
from onboard.config import default_config
from onboard.core.telemetry import Telemetry
from onboard.ports import RawListener
from onboard.sections import CameraConfig
from onboard.sim.autopilot import SimAutopilot, SimOptions, run_in_thread

DEFAULTS = default_config()


def free_udp_port() -> int:
    return free_port(socket.SOCK_DGRAM)


@dataclass
class Flown:
    autopilot: SimAutopilot
    telemetry: Telemetry
    link: Any
    health: Any
    probes: List[Dict[str, Any]] = field(default_factory=list)


Probe = Callable[[int, Telemetry, SimAutopilot, Any], Optional[Dict[str, Any]]]


def fly(
    seconds: float,
    backend: str = "pymavlink",
    camera: Optional[CameraConfig] = None,
    telemetry_changes: Optional[Dict[str, Any]] = None,
    probe: Optional[Probe] = None,
    probe_every_s: float = 0.1,
    before_link: Optional[Callable[[SimAutopilot], None]] = None,
    raw_listeners: Sequence[RawListener] = (),
    **sim: Any,
) -> Flown:
    """Start the autopilot, open the link, let it run; returns what was seen."""
    port = free_udp_port()
    config = replace(
        DEFAULTS.telemetry,
        backend=backend,
        connection=f"udpin:127.0.0.1:{port}",
        **(telemetry_changes or {}),
    )
    telemetry = Telemetry(config, camera or DEFAULTS.camera)
    autopilot, thread = run_in_thread(SimOptions(connection=f"udpout:127.0.0.1:{port}", **sim))
    if before_link is not None:
        before_link(autopilot)

    async def run() -> Flown:
        from onboard.adapters.telemetry_source import open_link

        async with open_link(config, telemetry, raw_listeners) as link:
            flown = Flown(autopilot, telemetry, link, None)
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                await asyncio.sleep(probe_every_s)
                if probe is not None:
                    sample = probe(time.monotonic_ns(), telemetry, autopilot, link)
                    if sample is not None:
                        flown.probes.append(sample)
            flown.health = link.health()
            return flown

    try:
        return asyncio.run(run())
    finally:
        autopilot.stop()
        thread.join(5)
