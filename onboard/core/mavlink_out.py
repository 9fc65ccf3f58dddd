"""Vehicle values as the MAVLink messages an autopilot sends them in: the units converted
once, for everything that plays an autopilot here (the simulated one, and the log
importer that turns DataFlash records into the packets a replay reads).

Pure: values in, a :class:`~onboard.core.targets.MavlinkOut` (the message's name and its
fields) out; the caller packs it with its own pymavlink connection
(``getattr(mav, f"{out.name}_encode")(**out.as_kwargs())``).
"""

from __future__ import annotations

import math

from onboard.core.targets import MavlinkOut


def attitude(time_boot_ms: int, roll_deg: float, pitch_deg: float, yaw_deg: float) -> MavlinkOut:
    """ATTITUDE: the vehicle's Euler angles in radians, its rates unknown (0)."""
    return MavlinkOut(
        "attitude",
        (
            ("time_boot_ms", time_boot_ms),
            ("roll", math.radians(roll_deg)),
            ("pitch", math.radians(pitch_deg)),
            ("yaw", math.radians(yaw_deg)),
            ("rollspeed", 0.0),
            ("pitchspeed", 0.0),
            ("yawspeed", 0.0),
        ),
    )
