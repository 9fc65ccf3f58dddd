"""Records: the plain-JSON forms of the values that leave the process.

One encoder per value, shared by every output that carries it (the command
line's ``--json`` now; Zenoh and MCAP messages later), so that a field has one
name and one unit everywhere.
"""

from __future__ import annotations

from typing import Any, Dict

from onboard.types import ResizePlan


def resize_plan_record(plan: ResizePlan) -> Dict[str, Any]:
    """A resize plan as a JSON-ready dict; sizes are ``[width, height]`` in pixels."""
    return {
        "native_wh": list(plan.native_wh),
        "gsd_native_m_per_px": plan.gsd_native_m_per_px,
        "gsd_target_m_per_px": plan.gsd_target_m_per_px,
        "gsd_model_m_per_px": plan.gsd_model_m_per_px,
        "ideal_scale": plan.ideal_scale,
        "scale": plan.scale,
        "clamped": plan.clamped,
        "clamp": plan.clamp,
        "resized_wh": list(plan.resized_wh),
        "input_wh": list(plan.input_wh),
        "bucket_px": plan.bucket_px,
        "pad_wh": list(plan.pad_wh),
        "padding_fraction": plan.padding_fraction,
        "interpolation": plan.interpolation,
    }
