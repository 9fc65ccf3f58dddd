"""pymavlink, imported the one way this project needs it: MAVLink 2.

pymavlink reads ``MAVLINK20`` once, at import, and without it speaks MAVLink 1
and cannot send messages above id 255 (GIMBAL_DEVICE_ATTITUDE_STATUS,
MOUNT_ORIENTATION). A MAVLink 2 parser reads MAVLink 1 frames as well. Every
module that needs pymavlink imports ``mavutil`` (or ``DFReader``) from here.

Its default dialect (``MAVLINK_DIALECT``) is set to the one every connection of this
project names, ``ardupilotmega``: pymavlink's own default is ``all``, so the first
connection loaded a second 2 MB module. Where no ``.pyc`` was written (``pip
--no-compile``, ``PYTHONDONTWRITEBYTECODE``) that is a compile of 0.3 s whose 65 MB of
heap, freed, stayed resident the whole flight when it came after the models had loaded
(``onboard sim``: the simulated autopilot's connection opens after the warm-up); loaded
here, at import, it comes before them and the models' loading reuses it.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
#: The dialect every connection here names (common.xml and ArduPilot's extensions).
DIALECT = "ardupilotmega"
os.environ.setdefault("MAVLINK_DIALECT", DIALECT)

# DFReader (DataFlash logs) imports mavutil itself: it too must come after the environment.
from pymavlink import DFReader, mavutil  # noqa: E402 — after the environment it reads

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # pragma: no cover - imported too early
    raise ImportError("pymavlink was imported before onboard set MAVLINK20=1; import onboard first")

__all__ = ["DIALECT", "DFReader", "mavutil"]
