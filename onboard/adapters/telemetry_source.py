"""The telemetry backend the configuration names, behind one interface.

Both backends are async context managers that feed a
:class:`~onboard.core.telemetry.Telemetry` and report ``health()``.
"""

from __future__ import annotations

from typing import Any

from onboard.core.telemetry import Telemetry
from onboard.types import TelemetryConfig


def open_link(config: TelemetryConfig, telemetry: Telemetry) -> Any:
    """The link of ``config.backend`` (not yet entered)."""
    if config.backend == "mavsdk":
        from onboard.adapters.mavsdk_link import MavsdkLink

        return MavsdkLink(config, telemetry)
    from onboard.adapters.mavlink_link import MavlinkLink

    return MavlinkLink(config, telemetry)
