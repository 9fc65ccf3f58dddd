"""Memory over a long simulated flight: the RSS of `onboard sim`, sampled from the moment it
tells systemd it is ready, and its growth.

    python3 tools/dev.py bench soak [--command sim|run] [--minutes 10] [--every-s 10]
                                    [--start-at-s 0] [--malloc onboard|glibc] [--json]

`onboard sim` runs as systemd would run the service: a child process with
``$NOTIFY_SOCKET`` on an AF_UNIX socket this benchmark binds, so that "ready" is
the service's own READY=1 (after the warm-up of every input shape and the
autopilot's lock), not a guess. From then on its RSS (``/proc/PID/status``
``VmRSS``) is read every ``--every-s`` seconds for ``--minutes``; the flight
from ``--start-at-s 0`` covers the whole scripted survey (climb, 40 m leg,
70 m leg, the oblique sweep, 120 m, 12 m; 301 s) and then hovers at its end.
The process holds the simulated autopilot and the renderer too, as `onboard sim` does.

``--command run`` soaks `onboard run` instead, the vehicle's command, with what it
meets on a vehicle: `onboard sim-autopilot` in a process of its own over real
MAVLink, and an IP camera — an MJPEG-over-HTTP stream on loopback, served by this
benchmark at 10 frames a second (the survey's frames rendered once, one per second
of flight, looped; OpenCV reads it as it reads a camera's stream). The frames do
not follow the telemetry's flight second by second; the memory does not depend on
it.

``--malloc glibc`` runs the service with glibc's malloc as it comes
(``ONBOARD_MALLOC=glibc``) instead of as :mod:`onboard.adapters.allocator` sets it
(a fixed mmap threshold, two arenas): what the setting changes.
Prints the RSS at start, at READY=1, each sample, the peak (``VmHWM``), and
the growth after ready: (last − at ready) / at ready, and (max − at ready) /
at ready. Goal: within 2 % over 10 minutes. Asserts nothing.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

from tools.bench_recorder import free_port

ROOT = Path(__file__).resolve().parent.parent


def memory_mb(pid: int) -> Dict[str, float]:
    """VmRSS and VmHWM of ``pid`` in MB (10^6 bytes)."""
    fields: Dict[str, float] = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            fields[key] = int(value.split()[0]) * 1024 / 1e6
    return fields


class MjpegCamera:
    """JPEG frames, looped, as an MJPEG-over-HTTP stream at ``rate_hz`` on loopback."""

    def __init__(self, frames: Sequence[bytes], rate_hz: float) -> None:
        from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

        class Stream(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.end_headers()
                index, begun = 0, time.monotonic()
                try:
                    while True:
                        data = frames[index % len(frames)]
                        head = b"--frame\r\nContent-Type: image/jpeg\r\nContent-Length: %d\r\n\r\n"
                        self.wfile.write(head % len(data) + data + b"\r\n")
                        index += 1
                        time.sleep(max(0.0, begun + index / rate_hz - time.monotonic()))
                except OSError:  # the service closed the stream
                    return

            def log_message(self, *args: Any) -> None:
                return

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Stream)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/stream.mjpg"
        threading.Thread(target=self.server.serve_forever, name="mjpeg", daemon=True).start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


def survey_jpegs(start_at_s: float, seconds: int = 300) -> List[bytes]:
    """The simulated survey's frames, one per second of flight from ``start_at_s``."""
    import cv2

    from onboard.config import default_config
    from onboard.sim.camera import SyntheticCamera
    from onboard.sim.scene import Scene
    from onboard.sim.world import Flight

    config = default_config()
    flight = Flight(0)
    camera = SyntheticCamera(config.camera, Scene(flight.terrain, 0), seed=0)
    frames = []
    for second in range(seconds):
        image = camera.render_state(flight.state(start_at_s + second)).image
        _, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 90])
        frames.append(data.tobytes())
    return frames


def soak(
    minutes: float, every_s: float, start_at_s: float, command: str = "sim", malloc: str = "onboard"
) -> Dict[str, Any]:
    name = f"@onboard-soak-{uuid.uuid4().hex}"
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    listener.bind("\0" + name[1:])
    listener.settimeout(0.5)
    helpers: List[Any] = []
    with tempfile.TemporaryDirectory(prefix="onboard-soak-") as folder:
        toml = Path(folder) / "onboard.toml"
        mavlink = free_port(socket.SOCK_DGRAM)
        text = (
            f'[telemetry]\nconnection = "udpin:127.0.0.1:{mavlink}"\n'
            f'[zenoh]\nlisten = ["tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"]\n'
            "[recorder]\nenabled = false\n"
        )
        duration = f"{minutes * 60 + 120:g}"
        if command == "run":
            camera = MjpegCamera(survey_jpegs(start_at_s), 10.0)
            helpers.append(camera)
            text += f'[capture]\nsource = "{camera.url}"\n'
            autopilot = subprocess.Popen(
                [sys.executable, "-m", "onboard", "sim-autopilot", "--mavlink",
                 f"udpout:127.0.0.1:{mavlink}", "--duration", duration,
                 "--start-at-s", f"{start_at_s:g}"],
                cwd=str(ROOT), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            )  # fmt: skip
            helpers.append(autopilot)
        toml.write_text(text)
        argv = [sys.executable, "-m", "onboard", command, "--config", str(toml)]
        argv += ["--duration", duration]
        if command == "sim":
            argv += ["--start-at-s", f"{start_at_s:g}"]
        env = {**os.environ, "NOTIFY_SOCKET": name, "PYTHONUNBUFFERED": "1"}
        env.pop("ONBOARD_MALLOC", None)
        if malloc == "glibc":
            env["ONBOARD_MALLOC"] = "glibc"
        started = time.monotonic()
        process = subprocess.Popen(
            argv, env=env, cwd=str(ROOT), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        try:
            time.sleep(1.0)
            at_start = memory_mb(process.pid)["VmRSS"]
            ready_s: Optional[float] = None
            while ready_s is None:
                if process.poll() is not None or time.monotonic() - started > 300:
                    raise SystemExit(f"bench soak: onboard {command} did not say READY=1 in 300 s")
                try:
                    if b"READY=1" in listener.recv(65536):
                        ready_s = time.monotonic() - started
                except socket.timeout:
                    pass
            samples: List[Dict[str, float]] = []
            ready_at = time.monotonic()
            while True:
                now_s = time.monotonic() - ready_at
                samples.append({"t_s": now_s, **memory_mb(process.pid)})
                print(f"  t+{now_s:5.0f} s  RSS {samples[-1]['VmRSS']:7.1f} MB", flush=True)
                if now_s >= minutes * 60:
                    break
                time.sleep(max(0.0, every_s - (time.monotonic() - ready_at - now_s)))
            peak = memory_mb(process.pid)["VmHWM"]
        finally:
            process.send_signal(signal.SIGTERM)
            try:
                process.wait(30)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
            listener.close()
            for helper in helpers:
                if isinstance(helper, MjpegCamera):
                    helper.close()
                else:
                    helper.terminate()
                    helper.wait(30)
    first, last = samples[0]["VmRSS"], samples[-1]["VmRSS"]
    highest = max(s["VmRSS"] for s in samples)
    return {
        "command": command,
        "malloc": malloc,
        "minutes": minutes,
        "start_at_s": start_at_s,
        "rss_at_start_mb": at_start,
        "ready_after_s": ready_s,
        "rss_at_ready_mb": first,
        "rss_last_mb": last,
        "rss_max_after_ready_mb": highest,
        "peak_rss_mb": peak,
        "growth_last": (last - first) / first,
        "growth_max": (highest - first) / first,
        "samples": samples,
        "exit_status": process.returncode,
    }


CAMERAS = {
    "sim": "",
    "run": "; onboard sim-autopilot, a 10 fps MJPEG camera over HTTP on loopback",
}


MALLOC = {
    "onboard": "fixed mmap threshold 256 KiB, 2 arenas",
    "glibc": "glibc's defaults",
}


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="bench soak", description=__doc__.split("\n")[0])
    parser.add_argument("--command", choices=["sim", "run"], default="sim")
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--every-s", type=float, default=10.0)
    parser.add_argument("--start-at-s", type=float, default=0.0)
    parser.add_argument("--malloc", choices=["onboard", "glibc"], default="onboard")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if not (args.minutes > 0 and args.every_s > 0 and args.start_at_s >= 0):
        parser.exit(2, "bench soak: --minutes and --every-s must be > 0, --start-at-s >= 0\n")
    print(
        f"bench soak: onboard {args.command} for {args.minutes:g} min after READY=1 (flight "
        f"from {args.start_at_s:g} s{CAMERAS[args.command]}; malloc: {MALLOC[args.malloc]}), "
        f"RSS every {args.every_s:g} s",
        flush=True,
    )
    result = soak(args.minutes, args.every_s, args.start_at_s, args.command, args.malloc)
    print(
        f"  RSS at start {result['rss_at_start_mb']:.0f} MB; READY=1 after "
        f"{result['ready_after_s']:.1f} s at {result['rss_at_ready_mb']:.0f} MB; "
        f"after {args.minutes:g} min {result['rss_last_mb']:.0f} MB "
        f"(max {result['rss_max_after_ready_mb']:.0f} MB); peak (VmHWM) "
        f"{result['peak_rss_mb']:.0f} MB"
    )
    print(
        f"  growth after ready: last {100 * result['growth_last']:+.1f} %, max "
        f"{100 * result['growth_max']:+.1f} %   goal within 2 %; exit status "
        f"{result['exit_status']}"
    )
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
