"""Readiness and liveness for a service manager (systemd's notify protocol), decided from
the status message: when the service may say it is ready, whether it may tell the
watchdog it is alive, and the one line that says where it stands.

Pure: the status message and the seconds waited are arguments.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Optional


@dataclass(frozen=True)
class Liveness:
    """What the service tells its manager after one status message."""

    #: READY=1 may be said (once said, it stays said).
    ready: bool
    #: WATCHDOG=1 may be sent: the detector is not stuck on one frame.
    alive: bool
    #: The STATUS= line.
    text: str
    #: Why READY=1 was said without a locked autopilot link ("" otherwise).
    ready_without_link: str = ""


def warm_up_text(done: int, total: int, building: str = "") -> str:
    """The STATUS= line while the models warm up (``building``: the TensorRT engines
    built on the way, and why)."""
    if building:
        return f"building TensorRT engines ({building}): {done}/{total} input shapes"
    return f"warming up the models: {done}/{total} input shapes"


def liveness(
    status: Mapping[str, Any],
    waited_s: float,
    link_wait_s: float,
    stall_s: float,
    was_ready: bool,
) -> Liveness:
    """Readiness, liveness and the status line from one ``status`` message.

    Ready (after the warm-up, which comes before the first status message) once the
    autopilot link is locked, or once ``link_wait_s`` has passed without it: a service
    with no autopilot still detects (every frame goes to the baseline expert), and says
    so. Alive while no frame has been in the detector longer than ``stall_s``: a hung
    inference stops the watchdog's pings, and a stalled event loop sends no status at
    all.
    """
    link_state = str(status.get("link", {}).get("state", "unknown"))
    busy_s: Optional[float] = status.get("detector", {}).get("busy_s")
    locked = link_state == "ok"
    ready = was_ready or locked or waited_s >= link_wait_s
    without = ""
    if ready and not was_ready and not locked:
        without = f"no autopilot link ({link_state}) after {link_wait_s:g} s"
    stalled = busy_s is not None and busy_s > stall_s
    if stalled:
        text = f"detector stalled: one frame for {busy_s:.0f} s (limit {stall_s:g} s)"
    elif not ready:
        text = f"waiting for the autopilot (link {link_state}, {waited_s:.0f} of {link_wait_s:g} s)"
    elif status.get("state") == "stopping":
        text = "stopping"
    else:
        fps = status.get("fps")
        text = str(status.get("health", "unknown"))
        if isinstance(fps, (int, float)):
            text += f", {fps:.1f} fps"
        problems = [str(p) for p in status.get("problems", [])]
        if problems:
            text += ": " + "; ".join(problems)
    return Liveness(ready=ready, alive=not stalled, text=text, ready_without_link=without)
