"""The International Standard Atmosphere's troposphere: pressure ↔ altitude.

Used both ways: the simulated autopilot turns its true altitude into a
barometer reading, and the telemetry turns a reading back into height above
the ground pressure taken at start. Valid below 11 km.
"""

from __future__ import annotations

import math

SEA_LEVEL_PRESSURE_HPA = 1013.25
SEA_LEVEL_TEMPERATURE_K = 288.15
LAPSE_RATE_K_PER_M = 0.0065
# g·M / (R·L): 9.80665 · 0.0289644 / (8.3144598 · 0.0065)
EXPONENT = 5.255877


def pressure_hpa_at(altitude_amsl_m: float) -> float:
    """Static pressure at an altitude above mean sea level."""
    ratio = 1.0 - LAPSE_RATE_K_PER_M * altitude_amsl_m / SEA_LEVEL_TEMPERATURE_K
    return float(SEA_LEVEL_PRESSURE_HPA * ratio**EXPONENT)


def pressure_altitude_m(pressure_hpa: float) -> float:
    """Altitude above mean sea level of a static pressure (the inverse of pressure_hpa_at)."""
    if not (math.isfinite(pressure_hpa) and pressure_hpa > 0.0):
        raise ValueError(f"pressure must be > 0 hPa, got {pressure_hpa!r}")
    ratio: float = (pressure_hpa / SEA_LEVEL_PRESSURE_HPA) ** (1.0 / EXPONENT)
    return SEA_LEVEL_TEMPERATURE_K / LAPSE_RATE_K_PER_M * (1.0 - ratio)


def height_above_reference_m(pressure_hpa: float, reference_hpa: float) -> float:
    """Height above the place where the pressure was ``reference_hpa``."""
    return pressure_altitude_m(pressure_hpa) - pressure_altitude_m(reference_hpa)
