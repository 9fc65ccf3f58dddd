"""Which expert sees a frame: the BEV adaptive model or the baseline, and why.

The adaptive model is trained on frames looking straight down and resized by
altitude; it is only right when both hold. Everything else — an oblique
camera, an unknown camera attitude, an altitude that is missing or stale —
goes to the baseline expert, which needs neither. A hysteresis band keeps a
gimbal hovering at the threshold from flipping experts frame by frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from onboard.sections import ExpertsConfig

EXPERTS = ("bev", "baseline")


@dataclass(frozen=True)
class ExpertChoice:
    """The expert for one frame and the reason, in words fit for a status line."""

    expert: str  # one of EXPERTS
    reason: str


def choose_expert(
    off_nadir_deg: Optional[float],
    altitude_agl_m: Optional[float],
    previous: Optional[str],
    policy: ExpertsConfig,
) -> ExpertChoice:
    """BEV when the camera looks down (within the threshold, widened by the
    hysteresis while the previous frame was BEV) and a fresh altitude above the
    ground is known and at least ``bev_min_agl_m``: on the ground, taking off or
    landing, a frame goes to the baseline, never to a plan it cannot have."""
    if off_nadir_deg is None:
        return ExpertChoice("baseline", "camera attitude unknown")
    if altitude_agl_m is None:
        return ExpertChoice("baseline", "altitude unknown or stale")
    if not altitude_agl_m >= policy.bev_min_agl_m:  # NaN is below too
        return ExpertChoice(
            "baseline",
            f"altitude {altitude_agl_m:.1f} m below the BEV expert's {policy.bev_min_agl_m:g} m",
        )
    limit = policy.bev_max_off_nadir_deg
    if previous == "bev":
        limit += policy.hysteresis_deg
    if off_nadir_deg <= limit:
        return ExpertChoice("bev", f"off-nadir {off_nadir_deg:.1f}° ≤ {limit:g}°")
    return ExpertChoice("baseline", f"off-nadir {off_nadir_deg:.1f}° > {limit:g}°")
