"""Records: the plain-JSON forms of the values that leave the process.

One encoder per value, shared by every output that carries it (the command
line's ``--json`` now; Zenoh and MCAP messages later), so that a field has one
name and one unit everywhere.
"""

from __future__ import annotations

from typing import Any, Dict, Optional

from onboard.core.geometry import quat_to_euler_deg
from onboard.core.link_health import LinkHealth
from onboard.types import Quaternion, ResizePlan, VehicleState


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


def _ms(age_ns: Optional[int]) -> Optional[float]:
    return None if age_ns is None else age_ns / 1e6


def _euler(q: Optional[Quaternion]) -> Dict[str, Optional[float]]:
    if q is None:
        return {"roll_deg": None, "pitch_deg": None, "yaw_deg": None}
    roll, pitch, yaw = quat_to_euler_deg(q)
    return {"roll_deg": roll, "pitch_deg": pitch, "yaw_deg": yaw}


def vehicle_state_record(state: VehicleState) -> Dict[str, Any]:
    """A vehicle state as a JSON-ready dict; angles in degrees, ages in milliseconds."""
    agl = state.altitude_agl
    gimbal = _euler(state.gimbal)
    return {
        "t_local_ns": state.t_local_ns,
        "t_boot_ns": state.t_boot_ns,
        "altitude_agl_m": None if agl is None else agl.value,
        "altitude_source": None if agl is None else agl.source,
        "altitude_age_ms": None if agl is None else _ms(agl.age_ns),
        "altitude_candidates": [
            {"source": c.source, "altitude_m": c.value, "age_ms": _ms(c.age_ns)}
            for c in state.altitude_candidates
        ],
        "altitude_relative_m": state.altitude_relative_m,
        "altitude_amsl_m": state.altitude_amsl_m,
        "altitude_gps_m": state.altitude_gps_m,
        "lat_deg": state.lat_deg,
        "lon_deg": state.lon_deg,
        **_euler(state.attitude),
        "attitude_age_ms": _ms(state.attitude_age_ns),
        "gimbal_frame": state.gimbal_frame,
        "gimbal_roll_deg": gimbal["roll_deg"],
        "gimbal_pitch_deg": gimbal["pitch_deg"],
        "gimbal_yaw_deg": gimbal["yaw_deg"],
        "gimbal_age_ms": _ms(state.gimbal_age_ns),
        "off_nadir_deg": state.off_nadir_deg,
        "stale": list(state.stale),
    }


def link_health_record(health: LinkHealth) -> Dict[str, Any]:
    """Link health as a JSON-ready dict."""
    return {
        "state": health.state,
        "system_id": health.system_id,
        "messages": health.messages,
        "rates_hz": [[name, rate] for name, rate in health.rates_hz],
        "bad_frames": health.bad_frames,
        "unknown_ids": health.unknown_ids,
        "other_systems": health.other_systems,
        "lost_packets": health.lost_packets,
        "loss_fraction": health.loss_fraction,
        "reboots": health.reboots,
        "link_losses": health.link_losses,
        "last_message_age_ms": health.last_message_age_ms,
        "queue_drops": health.queue_drops,
    }
