"""``onboard gcs``: a ground station that watches every vehicle's detections, tracks and status.

A Zenoh peer that connects to the given endpoints (no listening, no
multicast scouting unless asked), subscribes to ``onboard/<vehicle>/detections``,
``.../tracks`` and ``.../status`` and to the vehicles' liveliness tokens.
Without ``--json`` it prints a live view: one line per status, a line when a
vehicle appears or vanishes, a line per detections message with what was
found where, and a line per tracks message with each confirmed track (id,
class, position, speed, age). With ``--json`` each message is printed as it
came, one per line (presence changes as ``onboard.presence/1`` objects), for
scripts. ``classes`` keeps only the tracks of those classes (in both views).
"""

from __future__ import annotations

import dataclasses
import json
import queue
import sys
import time
from typing import IO, Any, Dict, List, Optional, Sequence, Tuple

import zenoh

from onboard.adapters.foxglove_live import FoxgloveLive
from onboard.adapters.zenoh_bus import ZenohBusError, first_line, session_entries
from onboard.adapters.zenoh_bus import zenoh_config as config_of
from onboard.config import default_config
from onboard.core.messages import IMAGE, SCHEMAS, presence_record, target_selection
from onboard.errors import OnboardError
from onboard.sections import ZenohConfig
from onboard.settings import zenoh_endpoint


def _session(connect: Sequence[str], zenoh_config: Optional[ZenohConfig] = None) -> Any:
    """A node that listens nowhere, scouts nothing, and connects to ``connect``: the
    vehicle's own ``[zenoh]`` mapping (``session_entries``) — with ``zenoh_config``'s mode
    (a client of a fleet's router), TLS files and credentials when given — and the ground
    station's endpoints."""
    for endpoint in connect:
        if zenoh_endpoint(endpoint) is not None:
            raise OnboardError(
                f"onboard gcs: --connect {endpoint!r} is not a Zenoh endpoint "
                "(PROTOCOL/ADDRESS:PORT, such as tcp/127.0.0.1:7447)"
            )
    ours = dataclasses.replace(
        zenoh_config or default_config().zenoh,
        listen=(),
        connect=tuple(connect),
        multicast_scouting=False,
        usrpwd_dictionary="",  # it accepts no one: it listens nowhere
    )
    try:
        config = config_of(session_entries(ours))
        return zenoh.open(config)
    except ZenohBusError as error:
        raise OnboardError(f"onboard gcs: {error}") from None
    except Exception as error:  # zenoh's errors carry the endpoint's problem
        raise OnboardError(
            f"onboard gcs: cannot open a Zenoh session to {list(connect)}: {first_line(error)}"
        ) from None


def _vehicle_of(key: str) -> str:
    parts = key.split("/")
    return parts[1] if len(parts) > 2 else key


def detections_line(message: Dict[str, Any]) -> str:
    """One terminal line for a detections message."""
    boxes = message.get("detections", [])
    frame = message.get("frame", {})
    vehicle = message.get("vehicle", {})
    expert = message.get("expert", {})
    latency = message.get("latency_ms", {})
    classes: Dict[str, int] = {}
    for box in boxes:
        classes[box["class"]] = classes.get(box["class"], 0) + 1
    first = next((b for b in boxes if b.get("lat_deg") is not None), None)
    where = (
        f" first at {first['lat_deg']:.6f}, {first['lon_deg']:.6f} ±{first['sigma_m']:.1f} m"
        if first
        else ""
    )
    agl = vehicle.get("altitude_agl_m")
    return (
        f"[{message.get('vehicle_id')}] frame {frame.get('index')}: {len(boxes)} found "
        f"({', '.join(f'{n} {k}' for k, n in sorted(classes.items())) or 'nothing'}) by "
        f"{expert.get('name')} at AGL {'—' if agl is None else f'{agl:.1f} m'}, "
        f"{latency.get('total', 0):.0f} ms{where}"
    )


def tracks_line(message: Dict[str, Any], shown: int = 6) -> str:
    """One terminal line for a tracks message: the newest ``shown`` tracks first."""
    tracks = sorted(message.get("tracks", []), key=lambda t: -int(t["track_id"]))
    parts = []
    for t in tracks[:shown]:
        where = (
            f"{t['lat_deg']:.6f}, {t['lon_deg']:.6f}"
            if t.get("lat_deg") is not None
            else "in the image only"
        )
        speed = "" if t.get("speed_mps") is None else f" {t['speed_mps']:.1f} m/s"
        coast = "" if t.get("seen") else " (unseen)"
        parts.append(f"#{t['track_id']} {t['class']} {where}{speed} {t['age_s']:.1f} s{coast}")
    more = f"; {len(tracks) - shown} more" if len(tracks) > shown else ""
    return (
        f"[{message.get('vehicle_id')}] tracks {_after(message.get('frame_index'))}: "
        f"{len(tracks)}{': ' if parts else ''}{'; '.join(parts)}{more}"
    )


def _after(frame_index: Any) -> str:
    """What a tracks message follows: a frame, or none (a source without frames)."""
    return "with no frame" if frame_index is None else f"after frame {frame_index}"


def status_line(message: Dict[str, Any]) -> str:
    share = message.get("expert_share", {})
    return (
        f"[{message.get('vehicle_id')}] status {message.get('health')} "
        f"{message.get('fps', 0):.1f} fps, bev {100 * share.get('bev', 0):.0f} %, "
        f"link {message.get('link', {}).get('state')}, camera "
        f"{'ok' if message.get('camera', {}).get('connected') else 'down'}, "
        f"altitude {message.get('altitude', {}).get('source') or 'none'}"
        + (f" [{'; '.join(message['problems'])}]" if message.get("problems") else "")
    )


def watch(
    connect: Sequence[str],
    vehicle: str,
    as_json: bool,
    count: Optional[int],
    out: IO[str],
    duration_s: Optional[float] = None,
    zenoh_config: Optional[ZenohConfig] = None,
    classes: Sequence[str] = (),
    target: Optional[Tuple[Optional[int]]] = None,
    foxglove: Optional[Tuple[str, int]] = None,
) -> Tuple[int, Dict[str, int]]:
    """Print what arrives until ``count`` detections messages, the duration, or Ctrl-C;
    tracks only of ``classes`` when some are given. With ``target`` (one vehicle), the
    selection — ``(track id,)``, or ``(None,)`` to give the choice back to the
    vehicle's rule — is put on ``onboard/<vehicle>/target`` once the vehicle is online.
    With ``foxglove`` (host, port; port 0: a free one), every message, telemetry too, is
    served to Foxglove on the flight log's channels (:mod:`onboard.adapters.foxglove_live`).

    Returns the exit status and the messages seen per topic.
    """
    # (topic, key, payload) from Zenoh's threads; queue.Queue[...] is 3.9+ syntax.
    inbox: Any = queue.Queue()
    live = None
    # What it says of Foxglove: beside the JSON lines, never among them.
    notices = sys.stderr if as_json else out
    if foxglove is not None:
        live = FoxgloveLive(foxglove[0], foxglove[1], per_vehicle=vehicle == "*")
        print(
            f"onboard gcs: Foxglove WebSocket on ws://{foxglove[0]}:{live.port} "
            "(Foxglove: Open connection, Foxglove WebSocket)",
            file=notices,
            flush=True,
        )
    session = _session(connect, zenoh_config)
    declared: List[Any] = []
    seen: Dict[str, int] = {
        "detections": 0, "tracks": 0, "status": 0, "telemetry": 0, "image": 0, "presence": 0,
        "bad": 0,
    }  # fmt: skip
    topics = ("detections", "tracks", "status") + (("telemetry", "image") if live else ())
    try:
        for topic in topics:
            declared.append(
                session.declare_subscriber(
                    f"onboard/{vehicle}/{topic}",
                    lambda s, t=topic: inbox.put((t, str(s.key_expr), s.payload.to_bytes())),
                )
            )
        declared.append(
            session.liveliness().declare_subscriber(
                f"onboard/{vehicle}/alive",
                lambda s: inbox.put(("presence", str(s.key_expr), str(s.kind).encode())),
                history=True,
            )
        )
        if not as_json:
            print(
                f"onboard gcs: watching onboard/{vehicle}/ via {', '.join(connect)}; Ctrl-C stops",
                file=out,
                flush=True,
            )
        deadline = None if duration_s is None else time.monotonic() + duration_s
        while count is None or seen["detections"] < count:
            if deadline is not None and time.monotonic() >= deadline:
                break
            try:
                topic, key, payload = inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            seen[topic] += 1
            if topic == "presence":
                alive = payload.endswith(b"PUT")
                if alive and target is not None:
                    selection = target_selection(target[0])
                    session.put(f"onboard/{vehicle}/target", json.dumps(selection))
                    if not as_json:
                        print(
                            f"[{vehicle}] target selection sent: {selection}",
                            file=out,
                            flush=True,
                        )
                    target = None
                record = presence_record(_vehicle_of(key), alive)
                print(
                    json.dumps(record)
                    if as_json
                    else f"[{record['vehicle_id']}] {'online' if alive else 'offline'}",
                    file=out,
                    flush=True,
                )
                continue
            try:
                message = json.loads(payload)
            except ValueError:
                seen["bad"] += 1
                print(
                    f"onboard gcs: {key}: not JSON ({len(payload)} bytes), ignored",
                    file=out,
                    flush=True,
                )
                continue
            if live is not None and isinstance(message, dict):
                _serve(live, topic, key, message)
            if topic in ("telemetry", "image"):
                continue  # for Foxglove only: the terminal has the status
            is_tracks = isinstance(message, dict) and message.get("schema") == SCHEMAS["tracks"]
            if is_tracks and classes and isinstance(message.get("tracks"), list):
                kept = [t for t in message["tracks"] if t.get("class") in classes]
                message = {**message, "tracks": kept}
            if as_json:
                print(json.dumps(message, separators=(",", ":")), file=out, flush=True)
            elif is_tracks:
                print(tracks_line(message), file=out, flush=True)
            elif message.get("schema") == SCHEMAS["status"]:
                print(status_line(message), file=out, flush=True)
            else:
                print(detections_line(message), file=out, flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        for item in declared:
            item.undeclare()
        session.close()
        if live is not None:
            live.close()
            served = sum(live.sent.values())
            print(
                f"onboard gcs: Foxglove: {served} records served, {live.refused} messages "
                "refused (not what their schema says)",
                file=notices,
                flush=True,
            )
    return 0, seen


def _serve(live: FoxgloveLive, topic: str, key: str, message: Dict[str, Any]) -> None:
    """A message to Foxglove, if its schema is its topic's (another is not the log's)."""
    if message.get("schema") == SCHEMAS.get(topic, IMAGE if topic == "image" else None):
        live.put(topic, _vehicle_of(key), message, time.time_ns())
