"""The service's running figures and health, from what each frame and adapter reported.

Pure: the service passes every time in and turns the summaries into the
``status`` message.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any, Deque, Dict, List, Mapping, Optional, Sequence, Tuple, TypedDict

import numpy as np

from onboard.core.experts import EXPERTS


@dataclass(frozen=True)
class FrameStat:
    """What one processed frame cost, for the status window."""

    t_done_ns: int
    expert: str
    #: Capture (read) to the message handed to the publishers.
    latency_ns: int
    inference_ns: int
    detections: int


class Percentiles(TypedDict):
    """Milliseconds at the median and the 99th percentile (None: no frame)."""

    p50: Optional[float]
    p99: Optional[float]


class WindowSummary(TypedDict):
    """The status window's figures: FPS, percentiles and expert share over the window;
    frames and detections since start."""

    window_s: float
    fps: float
    latency_ms: Percentiles
    inference_ms: Percentiles
    expert_share: Dict[str, float]
    frames_by_expert: Dict[str, int]
    detections: int


def _percentiles_ms(values_ns: Sequence[int]) -> Percentiles:
    if not values_ns:
        return {"p50": None, "p99": None}
    p50, p99 = np.percentile(np.asarray(values_ns, dtype=np.float64), [50, 99])
    return {"p50": float(p50) / 1e6, "p99": float(p99) / 1e6}


class StatsWindow:
    """The frames of the last ``window_ns``, and totals since start."""

    def __init__(self, window_ns: int) -> None:
        self.window_ns = window_ns
        self._recent: Deque[FrameStat] = deque()
        self.totals: Dict[str, int] = dict.fromkeys(EXPERTS, 0)
        self.detections_total = 0

    def add(self, stat: FrameStat) -> None:
        self._recent.append(stat)
        self.totals[stat.expert] = self.totals.get(stat.expert, 0) + 1
        self.detections_total += stat.detections

    def summary(self, now_ns: int, started_ns: int) -> WindowSummary:
        """FPS, latency and inference percentiles, and expert share over the window
        (or the time since ``started_ns``, when shorter)."""
        while self._recent and self._recent[0].t_done_ns < now_ns - self.window_ns:
            self._recent.popleft()
        recent = list(self._recent)
        count = len(recent)
        share = {e: (sum(s.expert == e for s in recent) / count if count else 0.0) for e in EXPERTS}
        span_s = max(1e-9, min(self.window_ns, now_ns - started_ns) / 1e9)
        return {
            "window_s": span_s,
            "fps": count / span_s,
            "latency_ms": _percentiles_ms([s.latency_ns for s in recent]),
            "inference_ms": _percentiles_ms([s.inference_ns for s in recent]),
            "expert_share": share,
            "frames_by_expert": dict(self.totals),
            "detections": self.detections_total,
        }


def service_health(
    link_state: str,
    camera_connected: bool,
    camera_finished: bool,
    altitude_source: Optional[str],
    drops: Sequence[Tuple[str, int]],
    frame_errors: int,
    recorder: Optional[Mapping[str, Any]] = None,
) -> Tuple[str, List[str]]:
    """("ok" | "degraded" | "down", the problems in words) from what the parts report.

    Down: no camera, or no frames can be processed. Degraded: the service
    works, but something a pilot should know is wrong (no autopilot, no
    altitude — every frame goes to the baseline expert —, lost messages, a
    flight recorder that cannot write: ``recorder`` is its status).
    """
    problems: List[str] = []
    problem = recorder_problem(recorder or {})
    if problem is not None:
        problems.append(problem)
    down = False
    if not camera_connected:
        problems.append("camera source finished" if camera_finished else "camera not delivering")
        down = not camera_finished
    if link_state != "ok":
        problems.append(f"autopilot link {link_state}")
    if altitude_source is None:
        problems.append("no fresh altitude: every frame goes to the baseline expert")
    for what, count in drops:
        if count:
            problems.append(f"{count} {what} dropped")
    if frame_errors:
        problems.append(f"{frame_errors} frames failed")
    if down:
        return "down", problems
    return ("degraded" if problems else "ok"), problems


def recorder_problem(status: Mapping[str, Any]) -> Optional[str]:
    """The flight recorder's trouble in words, from its status (its ``disk_full`` and its
    dropped ``write errors``), or None: a log that is not being written is a problem a
    pilot must know of, not a counter."""
    errors = int(dict(status.get("dropped") or {}).get("write errors", 0))
    if status.get("disk_full"):
        return f"recorder: disk full ({errors} write errors)"
    if errors:
        return f"recorder: {errors} write errors ({status.get('last_error', '')})"
    return None
