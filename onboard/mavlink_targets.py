"""The tracks to the autopilot and the ground station over MAVLink: a sink of the service.

It keeps the last frame's context (from its ``detections`` message) and, for each
``tracks`` message, asks :func:`onboard.core.targets.on_tracks` what to send — a
STATUSTEXT for a new watched track, the target's CAMERA_TRACKING_GEO_STATUS and
CAMERA_TRACKING_IMAGE_STATUS — and hands that to the telemetry link. A ground
station selects the target by a put on ``onboard/<vehicle>/target`` (the Zenoh bus
hands it to :meth:`MavlinkTargets.select_payload`). The link which sends it
from the onboard component to the autopilot (the autopilot routes it on to the
ground station: ArduPilot and PX4 forward a companion's broadcast messages to their
other links). A replay's link sends nothing.
"""

from __future__ import annotations

from typing import Any, Dict, Mapping, Optional, Tuple

from onboard.core.targets import FrameContext, TargetsState, on_tracks, parse_selection, select
from onboard.ports import Link, Sink
from onboard.sections import TargetsConfig


class MavlinkTargets(Sink):
    """Announcements and the target over the telemetry link."""

    status_name = "mavlink_out"

    def __init__(self, config: TargetsConfig) -> None:
        self.config = config
        self.state = TargetsState()
        self.context: Optional[FrameContext] = None
        self.link: Optional[Link] = None
        self.sent = 0
        self.unsent = 0
        #: A ground station's selection not yet applied (set on Zenoh's thread: one
        #: assignment of a tuple, read once on the publishing task).
        self._selection: Optional[Tuple[Optional[int]]] = None
        self.selections = 0
        self.selections_refused = 0
        self.last_refusal = ""

    def select_payload(self, payload: bytes) -> None:
        """A selection as it arrived (``onboard/<vehicle>/target``): checked, then applied
        with the next tracks message; a bad one is counted and named in the status."""
        track_id, problem = parse_selection(payload)
        if problem is not None:
            self.selections_refused += 1
            self.last_refusal = problem
            return
        self.selections += 1
        self._selection = (track_id,)

    def attach_link(self, link: Link) -> None:
        self.link = link

    def put(self, topic: str, message: Mapping[str, Any], data: bytes) -> None:
        if topic == "detections":
            self.context = FrameContext.of(message)
            return
        if topic != "tracks":
            return
        selection, self._selection = self._selection, None
        if selection is not None:
            self.state = select(self.state, selection[0])
        context = self.context
        if context is not None and context.frame_index != message["frame_index"]:
            context = None  # not the same frame's: no box, no distance
        self.state, out = on_tracks(self.state, message, context, self.config)
        if not out:
            return
        sent = self.link.send(out) if self.link is not None else 0
        self.sent += sent
        self.unsent += len(out) - sent

    def status(self) -> Dict[str, Any]:
        state = self.state
        return {
            "sent": self.sent,
            "unsent": self.unsent,
            "announcements": state.texts_sent,
            "announcements_waiting": len(state.pending),
            "announcements_suppressed": state.suppressed,
            "target_id": state.target_id,
            "target_messages": state.target_messages,
            "selected": state.selected,
            "selections": self.selections,
            "selections_refused": self.selections_refused,
            "last_refusal": self.last_refusal,
        }
