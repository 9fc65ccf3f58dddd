"""pymavlink, imported the one way this project needs it: MAVLink 2.

pymavlink reads ``MAVLINK20`` once, at import, and without it speaks MAVLink 1
and cannot send messages above id 255 (GIMBAL_DEVICE_ATTITUDE_STATUS,
MOUNT_ORIENTATION). A MAVLink 2 parser reads MAVLink 1 frames as well. Every
module that needs pymavlink imports ``mavutil`` from here.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # pragma: no cover - imported too early
    raise ImportError("pymavlink was imported before onboard set MAVLINK20=1; import onboard first")

__all__ = ["mavutil"]
