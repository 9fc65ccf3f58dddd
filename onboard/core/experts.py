"""Which expert sees a frame — the BEV adaptive model, on the frame or on its ground plane,
or the baseline — and why.

The adaptive model is trained on frames looking straight down and resized by
altitude; it is right when both hold. An oblique frame with the altitude and
the camera's attitude known is warped onto the ground plane at the expert's GSD
(:mod:`onboard.core.ground_plane`) and seen by the same model: on real oblique
photographs it finds far more than the baseline (docs/results.md). Everything
else — a view near the horizon, an unknown camera attitude, an altitude that is
missing or stale — goes to the baseline expert, which needs neither. Hysteresis
bands keep a gimbal hovering at a threshold from flipping routes frame by frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from onboard.sections import ExpertsConfig

EXPERTS = ("bev", "baseline")
#: How the BEV expert sees a frame: the frame resized, or its ground plane.
VIEWS = ("frame", "ground")


@dataclass(frozen=True)
class ExpertChoice:
    """The expert for one frame, how it sees it, and the reason, in words fit for a status
    line."""

    expert: str  # one of EXPERTS
    reason: str
    view: str = "frame"  # one of VIEWS (the baseline: "frame")

    @property
    def route(self) -> str:
        """ "bev", "ground" or "baseline": what the hysteresis remembers."""
        return "ground" if self.view == "ground" else self.expert


def choose_expert(
    off_nadir_deg: Optional[float],
    altitude_agl_m: Optional[float],
    previous: Optional[str],
    policy: ExpertsConfig,
) -> ExpertChoice:
    """BEV on the frame when the camera looks down (within the threshold, widened by the
    hysteresis while the previous route was BEV) and a fresh altitude above the ground is
    known and at least ``bev_min_agl_m``: on the ground, taking off or landing, a frame goes
    to the baseline, never to a plan it cannot have. Beyond it, BEV on the ground plane
    up to ``ground_max_off_nadir_deg`` (widened while the previous route was the ground
    plane) where ``ground_plane`` is on; the baseline beyond. ``previous`` is the previous
    choice's :attr:`ExpertChoice.route`."""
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
    if policy.ground_plane:
        ground = policy.ground_max_off_nadir_deg
        if previous == "ground":
            ground += policy.hysteresis_deg
        if off_nadir_deg <= ground:
            return ExpertChoice(
                "bev",
                f"off-nadir {off_nadir_deg:.1f}° > {limit:g}°, ≤ {ground:g}°: the ground plane",
                "ground",
            )
        return ExpertChoice("baseline", f"off-nadir {off_nadir_deg:.1f}° > {ground:g}°")
    return ExpertChoice("baseline", f"off-nadir {off_nadir_deg:.1f}° > {limit:g}°")


def choose_requested(
    requested: str,
    off_nadir_deg: Optional[float],
    altitude_agl_m: Optional[float],
    policy: ExpertsConfig,
) -> ExpertChoice:
    """A still's expert as a user asks for it (``onboard detect --expert``, ``tools/evaluate
    --expert``): "auto", the service's own choice; "bev", the BEV expert on the frame within
    ``bev_max_off_nadir_deg`` and on the ground plane beyond (whatever the ground plane's
    own limit); "baseline", the baseline."""
    if requested == "auto":
        return choose_expert(off_nadir_deg, altitude_agl_m, None, policy)
    if requested == "bev" and (off_nadir_deg or 0.0) > policy.bev_max_off_nadir_deg:
        return ExpertChoice("bev", "--expert, on the ground plane", "ground")
    return ExpertChoice(requested, "--expert")
