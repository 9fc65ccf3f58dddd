"""The annotated video's benchmark: what encoding costs, what it costs the service, and how
late a picture reaches the ground station.

    python3 tools/dev.py bench video [--seconds 12] [--trials 2] [--json]

1. **The encoder alone**: the synthetic camera's 1280 × 720 frames (rendered beforehand)
   offered to ``[video_out]`` at 15 Hz, with one box, for ``--seconds``; the encoder
   thread's CPU time per picture (fitting, drawing, encoding, sending) and the latency
   from the offer to the decoded picture at the receiver.
2. **The service with and without it**, paired: ``bench service``'s run (real MAVLink
   from an autopilot process, frames offered at 15 Hz, Zenoh to a ground station) with
   ``[video_out]`` off and on, trials interleaved. The service's CPU time per processed
   frame (the whole process's, as its report counts it) in each, and their ratio; with it
   on, the latency from each frame's exposure to its decoded picture.
3. **QGroundControl's requests**, in every trial of 2: a ground station process on the
   autopilot's radio (``sim-autopilot --radio``) asks the camera component for
   CAMERA_INFORMATION and VIDEO_STREAM_INFORMATION in turn every ASK_EVERY_S, as
   QGroundControl does at discovery; the time from each request to its message, through
   the autopilot's routing and the service busy detecting (and encoding).

The receiver is its own process (the ground station's machine), running in both trials:
it holds a UDP port it bound itself, joins the RTP packets into H.264 and decodes them with
FFmpeg (PyAV), and reads each picture's exposure from its RTP timestamp (the service's
CLOCK_MONOTONIC at 90 kHz: one clock on one machine). Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import socket
import sys
import threading
import time
from typing import Any, Dict, List, Sequence

import numpy as np

from onboard.adapters.video_out import VideoOut
from onboard.config import default_config
from onboard.core import camera_protocol as cp
from onboard.core import overlay, rtp
from tools import bench_service

WIDTH, HEIGHT, RATE_HZ = 1280, 720, 15.0
#: The service's camera component ([mavlink_camera] component_id's default).
CAMERA_COMPONENT = 100


class Decoder:
    """RTP packets in, decoded pictures out (FFmpeg's H.264 decoder through PyAV)."""

    def __init__(self) -> None:
        import av  # lazy: only the receiver decodes

        self._av = av
        self._codec: Any = av.CodecContext.create("h264", "r")
        # One thread: frame threading would hold each picture back by a frame per thread.
        self._codec.thread_count = 1
        self._packets: List[bytes] = []

    def packet(self, datagram: bytes) -> List[Any]:
        """The pictures this packet completes (none until a picture's last packet)."""
        self._packets.append(datagram)
        if not rtp.marker(datagram):
            return []
        units = rtp.units_of(self._packets)
        self._packets = []
        annexb = b"".join(b"\x00\x00\x00\x01" + unit for unit in units)
        return list(self._codec.decode(self._av.Packet(annexb)))


def pictures_from(
    receiver: socket.socket, wanted: int, bound_s: float, alive: Any = None
) -> List[Any]:
    """Decoded pictures (H × W × 3 BGR) from the stream arriving on ``receiver``, until
    ``wanted``, ``bound_s`` or, with ``alive``, once ``alive()`` is False."""
    decoder = Decoder()
    pictures: List[Any] = []
    deadline = time.monotonic() + bound_s
    receiver.settimeout(1.0)
    while len(pictures) < wanted and time.monotonic() < deadline and (alive is None or alive()):
        try:
            datagram = receiver.recv(65536)
        except socket.timeout:
            continue
        pictures += [p.to_ndarray(format="bgr24") for p in decoder.packet(datagram)]
    return pictures


def ready(port: int) -> threading.Event:
    """A process of the ground station's: says ``ready PORT`` (the port it listens on),
    and gives the event set once its stdin closes (the benchmark's word to stop)."""
    print(f"ready {port}", flush=True)
    done = threading.Event()

    def until_stdin_closes() -> None:
        sys.stdin.read()
        done.set()

    threading.Thread(target=until_stdin_closes, daemon=True).start()
    return done


def receive(stop_after_s: float) -> None:
    """The receiver process: prints ``ready PORT``, then, once its stdin closes (or after
    ``stop_after_s``), one JSON line: the pictures' size and count and each one's latency
    (ms) from the exposure in its RTP timestamp to its decoding."""

    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    receiver.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    done = ready(receiver.getsockname()[1])
    decoder = Decoder()
    latencies_ms: List[float] = []
    sizes = set()
    receiver.settimeout(0.2)
    deadline = time.monotonic() + stop_after_s
    while not done.is_set() and time.monotonic() < deadline:
        try:
            datagram = receiver.recv(65536)
        except socket.timeout:
            continue
        stamp = rtp.timestamp_of(datagram)
        for picture in decoder.packet(datagram):
            now = rtp.timestamp_90k(time.monotonic_ns())
            latencies_ms.append(((now - stamp) & 0xFFFFFFFF) / rtp.CLOCK_HZ * 1e3)
            sizes.add(f"{picture.width}x{picture.height}")
    print(json.dumps({"pictures": len(latencies_ms), "sizes": sorted(sizes),
                      "latency_ms": latencies_ms}), flush=True)  # fmt: skip


#: The camera's messages a ground station asks for by REQUEST_MESSAGE, in turn.
ASKED = {cp.CAMERA_INFORMATION: "CAMERA_INFORMATION",
         cp.VIDEO_STREAM_INFORMATION: "VIDEO_STREAM_INFORMATION"}  # fmt: skip
#: How often the ground station asks (QGroundControl asks once at discovery, then again
#: on each reconnect: this is many discoveries in one run).
ASK_EVERY_S = 0.5


def request_camera() -> None:
    """QGroundControl's side, a process of its own: prints ``ready PORT`` (the UDP port it
    listens on, for the autopilot's radio), waits for the camera's HEARTBEAT, then asks for
    CAMERA_INFORMATION and VIDEO_STREAM_INFORMATION in turn every ASK_EVERY_S by
    MAV_CMD_REQUEST_MESSAGE, as QGroundControl does (system 255, component 190). Once its
    stdin closes, one JSON line: each request's time to its COMMAND_ACK and to the message
    (ms; None: not heard before the next request), and the URIs the stream was said at."""
    # lazy: only the ground station's process speaks MAVLink (v2, through onboard's import)
    from onboard.adapters.pymavlink_import import mavutil

    station = mavutil.mavlink_connection(
        "udpin:127.0.0.1:0", source_system=255, source_component=190
    )
    done = ready(station.port.getsockname()[1])
    asked: List[Dict[str, Any]] = []
    uris = set()
    camera = None
    next_ask = 0.0
    while not done.is_set():
        message = station.recv_match(blocking=True, timeout=0.01)
        now = time.monotonic()
        if message is not None and message.get_srcComponent() == CAMERA_COMPONENT:
            kind = message.get_type()
            if kind == "HEARTBEAT":
                camera = message.get_srcSystem()
            pending = asked[-1] if asked else None
            acked = kind == "COMMAND_ACK" and message.command == cp.MAV_CMD_REQUEST_MESSAGE
            if pending is not None and acked and pending["ack_ms"] is None:
                pending["ack_ms"] = (now - pending["sent"]) * 1e3
                pending["result"] = int(message.result)
            if pending is not None and kind == pending["name"] and pending["reply_ms"] is None:
                pending["reply_ms"] = (now - pending["sent"]) * 1e3
                if kind == "VIDEO_STREAM_INFORMATION":
                    uris.add(str(message.uri))
        if camera is not None and now >= next_ask:
            message_id = list(ASKED)[len(asked) % len(ASKED)]
            station.mav.command_long_send(
                camera, CAMERA_COMPONENT, cp.MAV_CMD_REQUEST_MESSAGE, 0,
                message_id, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip
            asked.append({"name": ASKED[message_id], "sent": now, "ack_ms": None,
                          "reply_ms": None, "result": None})  # fmt: skip
            next_ask = now + ASK_EVERY_S
    for entry in asked:
        del entry["sent"]
    print(json.dumps({"asked": asked, "uris": sorted(uris)}), flush=True)


def start_receiver() -> Any:
    process = bench_service.other_machine(
        [sys.executable, "-m", "tools.bench_video", "--receive"], nice=True
    )
    port = int(process.stdout.readline().split()[1])
    return process, port


def stop_receiver(process: Any) -> Dict[str, Any]:
    out, _ = process.communicate("", timeout=60)
    return dict(json.loads(out.strip().splitlines()[-1]))


def latency_figures(prefix: str, values: Sequence[float]) -> Dict[str, Any]:
    p50, p99 = bench_service.percentiles(values)
    return {f"{prefix}_p50_ms": p50, f"{prefix}_p99_ms": p99, f"{prefix}_pictures": len(values)}


def encoder_alone(frames: bench_service.Rendered, seconds: float) -> Dict[str, Any]:
    """The frames offered to the video out at its rate, as the service would."""
    receiver, port = start_receiver()
    config = default_config().video_out
    config = dataclasses.replace(
        config, enabled=True, url=f"udp://127.0.0.1:{port}", width_px=WIDTH, height_px=HEIGHT
    )
    sink = VideoOut(config)

    def overlay_for(rendered: Any) -> Any:
        """The frame's true boxes drawn as detections would be: as many as the service draws."""

        def draw(placement: overlay.Fit) -> overlay.Overlay:
            boxes = rendered.boxes_xyxy.tolist()
            labels = [f"{c} 0.90 #{i}" for c, i in zip(rendered.categories, rendered.object_ids)]
            return overlay.overlay(placement, boxes, labels, [0] * len(boxes), "#1  bev  AGL 70 m")

        return draw

    async def run() -> None:
        async with sink:
            start = time.monotonic()
            n = 0
            while time.monotonic() - start < seconds:
                rendered = frames[n % len(frames)][2]
                sink.offer(rendered.image, time.monotonic_ns(), overlay_for(rendered))
                n += 1
                await asyncio.sleep(max(0.0, start + n / RATE_HZ - time.monotonic()))
            await asyncio.sleep(0.5)  # the last picture on its way

    asyncio.run(run())
    heard = stop_receiver(receiver)
    return {
        "pictures_sent": sink.sent,
        "replaced": sink.replaced,
        "encoder_cpu_ms_per_picture": sink.cpu_ns / sink.sent / 1e6 if sink.sent else None,
        "encode_wall_ms_mean": sink.encode_ns_total / sink.sent / 1e6 if sink.sent else None,
        "kbit_per_s": sink.bytes_sent * 8 / 1e3 / seconds,
        "sizes": heard["sizes"],
        **latency_figures("offer_to_decoded", heard["latency_ms"]),
    }


def service_trial(
    config: Any, frames: bench_service.Rendered, args: Any, video: bool
) -> Dict[str, Any]:
    receiver, port = start_receiver()
    if video:
        config = dataclasses.replace(
            config,
            video_out=dataclasses.replace(
                config.video_out,
                enabled=True,
                url=f"udp://127.0.0.1:{port}",
                width_px=WIDTH,
                height_px=HEIGHT,
                rate_hz=RATE_HZ,
            ),
        )
    # QGroundControl on the autopilot's radio, asking for the camera's messages throughout.
    station = bench_service.other_machine(
        [sys.executable, "-m", "tools.bench_video", "--request"], nice=True
    )
    radio = f"udpout:127.0.0.1:{int(station.stdout.readline().split()[1])}"
    figures = bench_service.trial(config, frames, argparse.Namespace(**vars(args), radio=radio))
    heard = stop_receiver(receiver)
    asked = stop_receiver(station)
    cpu_s = sum(figures["cpu_share"].values()) * figures["wall_s"]
    result = {
        "video": video,
        "frames_processed": figures["frames_processed"],
        "service_fps": figures["service_fps"],
        "cpu_ms_per_frame": cpu_s / figures["frames_processed"] * 1e3,
        "video_out": figures["sinks"].get("video_out"),
        "camera_requests": asked["asked"],
        "stream_uris": asked["uris"],
    }
    if video:
        result.update(latency_figures("exposure_to_decoded", heard["latency_ms"]))
    return result


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="bench video", description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=12.0)
    parser.add_argument("--trials", type=int, default=2)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--receive", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--request", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.receive:
        receive(3600.0)
        return 0
    if args.request:
        request_camera()
        return 0
    base = default_config()
    base = dataclasses.replace(base, recorder=dataclasses.replace(base.recorder, enabled=False))
    frames = bench_service.render_frames(base, 85.0, args.seconds, RATE_HZ)
    alone = encoder_alone(frames, args.seconds)
    print("bench video: the encoder alone done", file=sys.stderr, flush=True)
    trial_args = argparse.Namespace(
        seconds=args.seconds, rate_hz=RATE_HZ, start_at_s=85.0, no_nice=False
    )
    trials: List[Dict[str, Any]] = []
    for number in range(1, args.trials + 1):
        for video in (False, True):
            trials.append(service_trial(base, frames, trial_args, video))
            progress = f"trial {number} of {args.trials}, video {'on' if video else 'off'}"
            print(f"bench video: {progress} done", file=sys.stderr, flush=True)
    off = [t["cpu_ms_per_frame"] for t in trials if not t["video"]]
    on = [t["cpu_ms_per_frame"] for t in trials if t["video"]]
    latencies = [v for t in trials if t["video"] for v in [t["exposure_to_decoded_p99_ms"]]]
    requests = [r for t in trials for r in t["camera_requests"]]
    result: Dict[str, Any] = {
        "encoder_alone": alone,
        "trials": trials,
        "service_cpu_ms_per_frame_off": float(np.median(off)),
        "service_cpu_ms_per_frame_on": float(np.median(on)),
        "video_cost": float(np.median(on)) / float(np.median(off)) - 1.0,
        "exposure_to_decoded_p99_ms_worst": max(latencies) if latencies else None,
        "camera_requests": request_figures(requests),
        "stream_uris": sorted({u for t in trials if t["video"] for u in t["stream_uris"]}),
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print_result(result, args)
    return 0


def request_figures(requests: Sequence[Dict[str, Any]]) -> Dict[str, Any]:
    """The ground station's requests: how many, answered and accepted, and the time to
    the message asked for (p50, p99, max in ms, of those answered)."""
    replies = [r["reply_ms"] for r in requests if r["reply_ms"] is not None]
    p50, p99 = bench_service.percentiles(replies)
    return {
        "asked": len(requests),
        "answered": len(replies),
        "accepted": sum(r["result"] == cp.ACCEPTED for r in requests),
        "reply_p50_ms": p50,
        "reply_p99_ms": p99,
        "reply_max_ms": max(replies) if replies else float("nan"),
    }


def print_result(result: Dict[str, Any], args: Any) -> None:
    alone = result["encoder_alone"]
    print(
        f"bench video: {WIDTH} x {HEIGHT} at {RATE_HZ:g} Hz, libx264 ultrafast/zerolatency, "
        f"RTP over loopback UDP to a receiver process decoding with FFmpeg (PyAV)"
    )
    print(
        f"  encoder alone ({args.seconds:g} s): {alone['pictures_sent']} pictures sent, "
        f"{alone['replaced']} replaced; encoder thread CPU "
        f"{alone['encoder_cpu_ms_per_picture']:.1f} ms a picture (draw, encode, send; "
        f"{alone['encode_wall_ms_mean']:.1f} ms wall); {alone['kbit_per_s']:.0f} kbit/s; "
        f"decoded {alone['offer_to_decoded_pictures']} pictures {', '.join(alone['sizes'])}"
    )
    print(
        f"  offer to decoded picture: p50 {alone['offer_to_decoded_p50_ms']:.1f} ms, "
        f"p99 {alone['offer_to_decoded_p99_ms']:.1f} ms"
    )
    print(
        f"  the service, {args.trials} interleaved trials each way ({args.seconds:g} s, "
        f"frames offered at {RATE_HZ:g} Hz):"
    )
    for t in result["trials"]:
        line = (
            f"    video {'on ' if t['video'] else 'off'}: {t['frames_processed']} frames, "
            f"{t['service_fps']:.2f} fps, {t['cpu_ms_per_frame']:.1f} ms CPU a frame"
        )
        if t["video"]:
            v = t["video_out"] or {}
            line += (
                f"; {v.get('sent')} pictures sent, {v.get('replaced')} replaced; exposure to "
                f"decoded p50 {t['exposure_to_decoded_p50_ms']:.0f} ms, "
                f"p99 {t['exposure_to_decoded_p99_ms']:.0f} ms "
                f"({t['exposure_to_decoded_pictures']} pictures)"
            )
        print(line)
    print(
        f"  the service's CPU a frame (medians): off {result['service_cpu_ms_per_frame_off']:.1f}"
        f" ms, on {result['service_cpu_ms_per_frame_on']:.1f} ms: video out costs "
        f"{100 * result['video_cost']:+.1f} %   goal <= 5 %"
    )
    worst = result["exposure_to_decoded_p99_ms_worst"]
    if worst is not None:
        print(f"  exposure to decoded picture, p99 (worst trial): {worst:.0f} ms   goal <= 250 ms")
    asked = result["camera_requests"]
    print(
        f"  QGroundControl's requests (REQUEST_MESSAGE for CAMERA_INFORMATION and "
        f"VIDEO_STREAM_INFORMATION every {ASK_EVERY_S:g} s by the autopilot's radio, every "
        f"trial): {asked['answered']} of {asked['asked']} answered, {asked['accepted']} "
        f"accepted; request to message p50 {asked['reply_p50_ms']:.1f} ms, p99 "
        f"{asked['reply_p99_ms']:.1f} ms, max {asked['reply_max_ms']:.1f} ms   goal <= 100 ms"
    )
    print(f"  the stream's URI as VIDEO_STREAM_INFORMATION says it: {result['stream_uris']}")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
