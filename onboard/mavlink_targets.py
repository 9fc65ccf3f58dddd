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

With ``[mavlink_camera] component_id`` (100 by default) the sink is also the
service's MAVLink camera (:mod:`onboard.core.camera_protocol`): the link beats
for that component too and hands it the commands a ground station addresses to
it; the answers, and the tracking messages, leave from it. An operator's
rectangle or point on the video selects the target as a Zenoh selection does.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Dict, Mapping, Optional, Sequence, Tuple

from onboard.core import camera_protocol
from onboard.core.camera_protocol import CameraIdentity, Command
from onboard.core.targets import (
    FrameContext,
    MavlinkOut,
    TargetsState,
    on_tracks,
    parse_selection,
    select,
    set_interval,
)
from onboard.ports import Link, Sink
from onboard.sections import TargetsConfig

#: COMMAND_ACK results by name, for the status.
RESULT_NAMES = {
    camera_protocol.ACCEPTED: "accepted",
    camera_protocol.DENIED: "denied",
    camera_protocol.UNSUPPORTED: "unsupported",
    camera_protocol.FAILED: "failed",
}


class MavlinkTargets(Sink):
    """Announcements and the target over the telemetry link."""

    status_name = "mavlink_out"

    def __init__(
        self,
        config: TargetsConfig,
        camera: Optional[CameraIdentity] = None,
        camera_component: int = 0,
        now_ns: Callable[[], int] = time.monotonic_ns,
    ) -> None:
        self.config = config
        self.camera = camera
        #: The component the tracking messages and the camera's answers leave from
        #: (0: the link's own, the onboard component).
        self.camera_component = camera_component if camera is not None else 0
        self._now_ns = now_ns
        self._start_ns = now_ns()
        self.state = TargetsState()
        self.context: Optional[FrameContext] = None
        #: The last frame's tracks and its context: what an operator's rectangle means.
        self._last_tracks: Sequence[Mapping[str, Any]] = ()
        self._last_context: Optional[FrameContext] = None
        self.camera_commands: Dict[str, int] = {}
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
        if self.camera_component:
            link.serve_component(
                self.camera_component, camera_protocol.heartbeat(), self.on_command
            )

    def on_command(self, command: Command) -> Sequence[MavlinkOut]:
        """A ground station's command to the camera (on the link's task, as ``put`` runs
        on the publishing task of the same loop): its answer, applied to the target."""
        assert self.camera is not None
        boot_ms = max(0, (self._now_ns() - self._start_ns) // 1_000_000) & 0xFFFFFFFF
        answer = camera_protocol.answer(
            command, self.camera, boot_ms, self._last_tracks, self._last_context
        )
        name = RESULT_NAMES.get(answer.result, str(answer.result))
        self.camera_commands[name] = self.camera_commands.get(name, 0) + 1
        if answer.selection is not None:
            self.state = select(self.state, answer.selection[0])
            self.selections += 1
        if answer.interval is not None:
            self.state = set_interval(self.state, *answer.interval)
        return answer.messages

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
        self._last_tracks, self._last_context = message["tracks"], context
        self.state, out = on_tracks(self.state, message, context, self.config)
        if not out:
            return
        sent = 0
        if self.link is not None:
            # Announcements are the onboard computer's; the tracking messages the camera's
            # (a ground station draws them for the camera component they come from).
            tracking = [m for m in out if m.name.startswith("camera_tracking")]
            own = [m for m in out if not m.name.startswith("camera_tracking")]
            component = self.camera_component or None
            sent = self.link.send(own) if own else 0
            sent += self.link.send(tracking, component) if tracking else 0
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
            "camera_component": self.camera_component,
            "camera_commands": dict(self.camera_commands),
        }
