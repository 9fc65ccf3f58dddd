"""The telemetry backend the configuration names, behind one interface.

Both backends are async context managers that feed a
:class:`~onboard.core.telemetry.Telemetry` and report ``health()``.
"""

from __future__ import annotations

from typing import Sequence

from onboard.adapters.link_base import TelemetryLinkBase
from onboard.core.telemetry import Telemetry
from onboard.ports import RawListener
from onboard.sections import TelemetryConfig


def open_link(
    config: TelemetryConfig,
    telemetry: Telemetry,
    raw_listeners: Sequence[RawListener] = (),
) -> TelemetryLinkBase:
    """The link of ``config.backend`` (not yet entered). ``raw_listeners`` get every MAVLink
    frame's bytes as it crosses the link (the flight recorder), from either backend: the
    MAVSDK backend reads through the pymavlink link's connection and checks."""
    if config.backend == "mavsdk":
        # Lazy, both: only the configured backend is loaded (MAVSDK's native library adds
        # 3.2 MB of RSS to the service when it reads the autopilot with pymavlink).
        from onboard.adapters.mavsdk_link import MavsdkLink

        return MavsdkLink(config, telemetry, raw_listeners=raw_listeners)
    from onboard.adapters.mavlink_link import MavlinkLink  # lazy: see above

    return MavlinkLink(config, telemetry, raw_listeners=raw_listeners)
