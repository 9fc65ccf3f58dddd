"""The service on a terminal: a status line, the live summary sink, the end-of-run summary.

What ``onboard run`` prints to the journal and ``onboard sim`` to its terminal;
``onboard gcs`` has its own, shorter line per vehicle.
"""

from __future__ import annotations

import os
import sys
from typing import IO, Any, List, Mapping, Optional, Sequence

from onboard.ports import Sink
from onboard.service import ServiceReport
from onboard.telemetry_view import fmt_optional


def status_line(status: Mapping[str, Any]) -> str:
    """One terminal line from a status message."""
    share = status["expert_share"]
    altitude = status["altitude"]
    latency = status["latency_ms"]
    frames = status["frames"]
    return (
        f"t+{status['uptime_s']:5.1f}s {status['health']:8s} {status['fps']:4.1f} fps  "
        f"bev {100 * share['bev']:3.0f}% baseline {100 * share['baseline']:3.0f}%  "
        f"frames {frames['processed']} (dropped {frames['dropped']})  "
        f"detections {frames['detections']}  latency p50 {fmt_optional(latency['p50'], '.0f')} "
        f"p99 {fmt_optional(latency['p99'], '.0f')} ms  "
        f"AGL {fmt_optional(altitude['altitude_agl_m'], '.1f')} m "
        f"({altitude['source'] or 'none'})  link {status['link']['state']}"
        + (f"  [{'; '.join(status['problems'])}]" if status["problems"] else "")
    )


class LiveSummary(Sink):
    """Prints a status line every ``every_s`` seconds, and the last one."""

    def __init__(self, out: IO[str], every_s: float) -> None:
        self.out, self.every_s = out, every_s
        self._next_s = 0.0

    def put(self, topic: str, message: Mapping[str, Any], data: bytes) -> None:
        if topic != "status":
            return
        if message["uptime_s"] >= self._next_s or message["state"] == "stopping":
            self._next_s = message["uptime_s"] + self.every_s
            print(status_line(message), file=self.out, flush=True)


def summary_lines(report: ServiceReport, more: Sequence[str] = ()) -> List[str]:
    """The end-of-run summary; ``more`` (the simulator's score) goes before the stop time."""
    processed = report.frames_processed
    lines = [
        f"frames: {report.frames_captured} captured, {processed} processed, "
        f"{report.frames_dropped} dropped by the latest-frame slot, {report.frame_errors} failed",
        f"fps: {processed / report.wall_s if report.wall_s else 0:.2f} over {report.wall_s:.1f} s",
        "experts: "
        + ", ".join(
            f"{name} {count} ({100 * count / processed if processed else 0:.0f} %)"
            for name, count in report.by_expert.items()
        ),
        f"detections: {report.detections}; published "
        + ", ".join(f"{k} {v}" for k, v in sorted(report.published.items()))
        + f"; {report.publish_dropped} dropped before publishing",
    ]
    sent = report.extras.get("mavlink_out")
    cot = report.extras.get("cot")
    lines.append(
        f"tracks: {report.tracks_started} started, {report.tracks_ended} ended, "
        f"{report.tracks_confirmed} confirmed at the end"
        + (
            f"; MAVLink {sent['sent']} sent ({sent['announcements']} announcements, "
            f"{sent['target_messages']} target updates), {sent['unsent']} unsent"
            if sent
            else ""
        )
        + (f"; CoT {cot['sent']} events to {cot['address']}" if cot else "")
    )
    recorded = report.extras.get("recorder")
    if recorded is not None:
        dropped = ", ".join(f"{n} {k}" for k, n in sorted(recorded["dropped"].items())) or "none"
        lines.append(
            f"recorded: {recorded['records']} records ({recorded['frames_logged']} images), "
            f"{recorded['bytes'] / 1e6:.1f} MB in {recorded['files']} file(s), last "
            f"{recorded['file']}; dropped: {dropped}"
            + ("; the disk filled up" if recorded["disk_full"] else "")
        )
    lines.extend(more)
    lines.append(f"stopped in {report.stop_s:.2f} s")
    return lines


def run_failure(report: ServiceReport, source: str) -> Optional[str]:
    """Why a finished run failed, in one line, or None."""
    if report.detector_hung:
        return str(report.last_status.get("last_error") or "the detector hung")
    camera = report.last_status.get("camera", {})
    if camera.get("finished") and not camera.get("opens"):
        # A source that ended without ever opening failed.
        return str(camera.get("last_error") or source)
    return None


def exit_status(report: ServiceReport, command: str, source: str) -> int:
    """0, or 1 with the run's failure on stderr: a unit's ``Restart=on-failure`` then fires
    and the operator sees why. After a hung detector the process ends here, at once: the
    interpreter's normal exit would tear down the inference session under the hung
    thread (onnxruntime then aborts the process); every sink has closed by now."""
    failure = run_failure(report, source)
    if failure is None:
        return 0
    print(f"onboard {command}: {failure}", file=sys.stderr, flush=True)
    if report.detector_hung:
        sys.stdout.flush()
        os._exit(1)
    return 1
