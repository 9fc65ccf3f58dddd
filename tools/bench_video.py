"""The annotated video's benchmark: what encoding costs, what it costs the service, and how
late a picture reaches the ground station.

    python3 tools/dev.py bench video [--pairs 10] [--window-s 2] [--json]

1. **The encoder alone**: the synthetic camera's 1280 × 720 frames (rendered beforehand)
   offered to ``[video_out]`` at 15 Hz, with one box, for 10 s; the encoder thread's CPU
   time per picture (fitting, drawing, encoding, sending) and the latency from the offer
   to the decoded picture at the receiver.
2. **The service with and without it**, paired (onboard/core/paired.py): one run of
   ``bench service``'s (real MAVLink from an autopilot process, frames offered at 15 Hz,
   Zenoh to a ground station; the 120 m leg at nadir, a steady scene) with ``[video_out]``
   on, paused in the A windows and sending in the B ones, A B B A …. The process's CPU
   time per processed frame in each window; per pair the video's cost (on over off, less
   one), its median with a 95 % interval, and the goal's verdict; the latency from each
   frame's exposure to its decoded picture.
3. **QGroundControl's requests**, throughout that run: a ground station process on the
   autopilot's radio (``sim-autopilot --radio``) asks the camera component for
   CAMERA_INFORMATION and VIDEO_STREAM_INFORMATION in turn every ASK_EVERY_S, as
   QGroundControl does at discovery; the time from each request to its message, through
   the autopilot's routing and the service busy detecting (and encoding).

The receiver is its own process (the ground station's machine): it holds a UDP port it
bound itself, joins the RTP packets into H.264 and decodes them with FFmpeg (PyAV), and
reads each picture's exposure from its RTP timestamp (the service's CLOCK_MONOTONIC at
90 kHz: one clock on one machine). Prints figures; asserts nothing.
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

from onboard.adapters.video_out import VideoOut
from onboard.config import default_config
from onboard.core import camera_protocol as cp
from onboard.core import overlay, paired, rtp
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
    stdin closes, one JSON line: each request's instant (CLOCK_MONOTONIC, ns), its time to
    its COMMAND_ACK and to the message (ms; None: not heard before the next request), and
    the URIs the stream was said at."""
    # lazy: only the ground station's process speaks MAVLink (v2, through onboard's import)
    from onboard.adapters.pymavlink_import import mavutil

    station = mavutil.mavlink_connection(
        "udpin:127.0.0.1:0", source_system=255, source_component=190
    )
    done = ready(station.port.getsockname()[1])
    asked: List[Dict[str, Any]] = []
    uris = set()
    camera = None
    next_ask_ns = 0
    while not done.is_set():
        message = station.recv_match(blocking=True, timeout=0.01)
        now_ns = time.monotonic_ns()
        if message is not None and message.get_srcComponent() == CAMERA_COMPONENT:
            kind = message.get_type()
            if kind == "HEARTBEAT":
                camera = message.get_srcSystem()
            pending = asked[-1] if asked else None
            acked = kind == "COMMAND_ACK" and message.command == cp.MAV_CMD_REQUEST_MESSAGE
            if pending is not None and acked and pending["ack_ms"] is None:
                pending["ack_ms"] = (now_ns - pending["sent_ns"]) / 1e6
                pending["result"] = int(message.result)
            if pending is not None and kind == pending["name"] and pending["reply_ms"] is None:
                pending["reply_ms"] = (now_ns - pending["sent_ns"]) / 1e6
                if kind == "VIDEO_STREAM_INFORMATION":
                    uris.add(str(message.uri))
        if camera is not None and now_ns >= next_ask_ns:
            message_id = list(ASKED)[len(asked) % len(ASKED)]
            station.mav.command_long_send(
                camera, CAMERA_COMPONENT, cp.MAV_CMD_REQUEST_MESSAGE, 0,
                message_id, 0, 0, 0, 0, 0, 0,
            )  # fmt: skip
            asked.append({"name": ASKED[message_id], "sent_ns": now_ns, "ack_ms": None,
                          "reply_ms": None, "result": None})  # fmt: skip
            next_ask_ns = now_ns + int(ASK_EVERY_S * 1e9)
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


def service_run(config: Any, frames: bench_service.Rendered, args: Any) -> Dict[str, Any]:
    """One run of ``bench service``'s with ``[video_out]`` on, paused in the A windows and
    sending in the B ones; the receiver and QGroundControl's requests throughout."""
    receiver, port = start_receiver()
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

    def switch(condition: str, run: Any) -> None:
        video = next(s for s in run.service.sinks if isinstance(s, VideoOut))
        video.paused = condition == "a"

    windows = bench_service.Windows(args.pairs, args.window_s, switch)
    trial_args = argparse.Namespace(**vars(args), seconds=windows.seconds, radio=radio)
    figures = bench_service.trial(config, frames, trial_args, windows)
    heard = stop_receiver(receiver)
    asked = stop_receiver(station)
    result = {
        "frames_processed": figures["frames_processed"],
        "windows": figures["windows"],
        "video_out": figures["sinks"].get("video_out"),
        # Those asked while the service ran its windows (not during its warm-up or after).
        "camera_requests": [
            r
            for r in asked["asked"]
            if figures["windows"][0]["start_ns"] <= r["sent_ns"] < figures["windows"][-1]["end_ns"]
        ],
        "stream_uris": asked["uris"],
    }
    result.update(latency_figures("exposure_to_decoded", heard["latency_ms"]))
    return result


def cost_figures(windows: Sequence[Dict[str, Any]]) -> Dict[str, Any]:
    """Per pair, the process's CPU time a frame with the video over without it, less one;
    the median with its 95 % interval, and the medians of each."""
    _, figures = bench_service.window_rates(windows)
    cost = paired.ratios(figures, lambda off, on: on / off - 1)
    off = paired.ratios(figures, lambda a, b: a)
    on = paired.ratios(figures, lambda a, b: b)
    return {
        "cost": paired.estimate(cost) if cost else None,
        "cpu_ms_off": paired.median(off) if off else None,
        "cpu_ms_on": paired.median(on) if on else None,
    }


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="bench video", description=__doc__.split("\n")[0])
    parser.add_argument("--pairs", type=int, default=10, help="pairs of windows (off, on)")
    parser.add_argument("--window-s", type=float, default=1.5, help="each window's length")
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
    windows = bench_service.Windows(args.pairs, args.window_s)
    frames = bench_service.render_frames(base, bench_service.LEVEL_LEG_S, windows.seconds, RATE_HZ)
    alone = encoder_alone(frames, min(10.0, windows.seconds))
    print("bench video: the encoder alone done", file=sys.stderr, flush=True)
    run_args = argparse.Namespace(
        rate_hz=RATE_HZ,
        start_at_s=bench_service.LEVEL_LEG_S,
        no_nice=False,
        pairs=args.pairs,
        window_s=args.window_s,
    )
    run = service_run(base, frames, run_args)
    result: Dict[str, Any] = {
        "encoder_alone": alone,
        "run": run,
        **cost_figures(run["windows"]),
        "camera_requests": request_figures(run["camera_requests"]),
        "stream_uris": run["stream_uris"],
    }
    if args.json:
        print(json.dumps(result, default=dataclasses.asdict))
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
        f"  encoder alone (10 s): {alone['pictures_sent']} pictures sent, "
        f"{alone['replaced']} replaced; encoder thread CPU "
        f"{alone['encoder_cpu_ms_per_picture']:.1f} ms a picture (draw, encode, send; "
        f"{alone['encode_wall_ms_mean']:.1f} ms wall); {alone['kbit_per_s']:.0f} kbit/s; "
        f"decoded {alone['offer_to_decoded_pictures']} pictures {', '.join(alone['sizes'])}"
    )
    print(
        f"  offer to decoded picture: p50 {alone['offer_to_decoded_p50_ms']:.1f} ms, "
        f"p99 {alone['offer_to_decoded_p99_ms']:.1f} ms"
    )
    run = result["run"]
    print(
        f"  the service, one run: {args.pairs} pairs of {args.window_s:g} s windows, A B B A "
        f"...; A the video paused, B sending (frames offered at {RATE_HZ:g} Hz):"
    )
    for w in run["windows"]:
        print(
            f"    pair {w['pair']:2d} video {'on ' if w['condition'] == 'b' else 'off'} "
            f"{w['frames']:4d} frames {w['frames'] / w['wall_s']:6.2f} fps "
            f"{w['cpu_s'] / max(1, w['frames']) * 1e3:6.1f} ms CPU a frame"
        )
    v = run["video_out"] or {}
    print(
        f"    {v.get('sent')} pictures sent, {v.get('replaced')} replaced; exposure to decoded "
        f"p50 {run['exposure_to_decoded_p50_ms']:.0f} ms, p99 "
        f"{run['exposure_to_decoded_p99_ms']:.0f} ms ({run['exposure_to_decoded_pictures']} "
        "pictures)   goal: p99 <= 250 ms"
    )
    cost = result["cost"]
    if cost is None:
        print("  no complete pair: nothing to estimate")
    else:
        print(
            f"  the process's CPU a frame (medians): off {result['cpu_ms_off']:.1f} ms, on "
            f"{result['cpu_ms_on']:.1f} ms"
        )
        print("  " + paired.describe("video out's cost", cost, 0.05, at_least=False))
    asked = result["camera_requests"]
    print(
        f"  QGroundControl's requests (REQUEST_MESSAGE for CAMERA_INFORMATION and "
        f"VIDEO_STREAM_INFORMATION every {ASK_EVERY_S:g} s by the autopilot's radio, while the "
        f"windows ran): {asked['answered']} of {asked['asked']} answered, {asked['accepted']} "
        f"accepted; request to message p50 {asked['reply_p50_ms']:.1f} ms, p99 "
        f"{asked['reply_p99_ms']:.1f} ms, max {asked['reply_max_ms']:.1f} ms   goal <= 100 ms"
    )
    print(f"  the stream's URI as VIDEO_STREAM_INFORMATION says it: {result['stream_uris']}")


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
