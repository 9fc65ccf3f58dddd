"""Flight recorder and replay benchmark: the recorder's cost on the service, replay at full
speed against bare inference on the same frames, and what a SIGKILL loses.

    python3 tools/dev.py bench recorder [--pairs 10] [--window-s 2] [--replay-pairs 6] [--json]

1. The service benchmark (``bench service``: real MAVLink from an autopilot process,
   frames offered at 40 Hz, Zenoh to a ground station; the 120 m leg at nadir, a steady
   scene) with the recorder on, paused in
   the A windows and recording in the B ones, A B B A … in one run (onboard/core/paired.py);
   per pair the cost, 1 - FPS(on) / FPS(off), and on the process's CPU a frame; their
   medians with 95 % intervals and the goal's verdict; the writer thread's CPU.
2. The log recorded replayed at ``--speed max`` (decoding its JPEG frames, feeding its
   MAVLink, georeferencing, messages), against ``detect_frame`` alone on the same decoded
   frames with the same experts and altitudes, ``--replay-pairs`` pairs A B B A … in a
   process of its own; then ``onboard replay``'s peak resident memory on that log
   stretched to 1 and to 10 minutes (a frame a second).
3. ``onboard sim`` recording, killed with SIGKILL after 5 s: the seconds between the
   kill and the log's last readable message.

Prints figures; asserts nothing.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Dict, List, Sequence

from onboard.adapters import sockets
from onboard.adapters.recorder import FlightRecorder
from onboard.config import default_config
from onboard.core import paired
from onboard.logs import read_summary
from onboard.pipeline import Experts, detect_frame
from onboard.replay import read_log, replay
from tools import bench_service

ROOT = Path(__file__).resolve().parent.parent


def replay_pass(log: Any, config: Any) -> Dict[str, Any]:
    """One replay of ``log`` at ``--speed max``: its frames, FPS, the process's CPU a frame,
    and what the flight made of each frame (for the bare pass)."""
    done = asyncio.run(replay(log, config, "max"))
    frames = done.service.frames_processed
    return {
        "frames": frames,
        "fps": frames / done.service.wall_s,
        # The run's own (the service's report): opening the models is not the replay's.
        "cpu_ms": sum(done.service.cpu_s.values()) * 1e3 / max(1, frames),
        "messages": done.messages,
    }


def bare_pass(log: Any, messages: Sequence[Any], experts: Any, config: Any) -> Dict[str, Any]:
    """``detect_frame`` alone over the log's frames, decoded as the replay decodes them,
    with the experts and altitudes the replay used: FPS and CPU a frame of the inference
    (the decoding apart, as a camera's frames come decoded)."""
    images = [
        (logged.image(), message["expert"]) for logged, message in zip(log.images(), messages)
    ]
    cpu_ns = time.process_time_ns()
    wall_ns = time.perf_counter_ns()
    for image, expert in images:
        assert image is not None
        detector = experts.detectors[expert["name"]]
        bev = expert["name"] == "bev"
        detect_frame(detector, image, expert["altitude_agl_m"], config, gsd_tiles=bev)
    wall_s = (time.perf_counter_ns() - wall_ns) / 1e9
    return {
        "frames": len(images),
        "fps": len(images) / wall_s,
        "cpu_ms": (time.process_time_ns() - cpu_ns) / 1e6 / max(1, len(images)),
    }


def paired_replay(path: str, config: Any, pairs: int) -> Dict[str, Any]:
    """``pairs`` pairs of (a replay of the log, the bare inference over its frames), in the
    order A B B A … (onboard/core/paired.py): per pair the replay's FPS over the bare one's; the
    median with its 95 % interval."""
    log = read_log(path)
    experts = Experts(config)
    experts.warm_up()
    messages = replay_pass(log, config)["messages"]  # a replay to warm up, not measured
    windows: List[Dict[str, Any]] = []
    for pair, condition in paired.schedule(pairs):
        if condition == "a":
            figures = replay_pass(log, config)
            del figures["messages"]
        else:
            figures = bare_pass(log, messages, experts, config)
        windows.append({"pair": pair, "condition": condition, **figures})
    fps = [(w["pair"], w["condition"], w["fps"]) for w in windows]
    cpu = [(w["pair"], w["condition"], w["cpu_ms"]) for w in windows]
    over = paired.estimate(paired.ratios(fps, lambda a, b: a / b))
    cost = paired.estimate(paired.ratios(cpu, lambda a, b: a / b - 1))
    return {
        "frames": windows[0]["frames"],
        "windows": windows,
        "replay_over_bare": dataclasses.asdict(over),
        "cpu_cost": dataclasses.asdict(cost),
    }


def in_a_fresh_process(flag: str, path: str, pairs: int) -> Dict[str, Any]:
    """This benchmark's ``flag PATH`` (``--replay-only``: :func:`paired_replay`) in a
    process of its own, as a user runs a replay: the trials' sessions, threads and memory
    are not there to disturb it."""
    done = subprocess.run(
        [sys.executable, "-m", "tools.bench_recorder", flag, path, "--replay-pairs", str(pairs)],
        capture_output=True,
        text=True,
        check=True,
        cwd=str(ROOT),
    )
    figures: Dict[str, Any] = json.loads(done.stdout.splitlines()[-1])
    return figures


def stretched_log(source: str, out: Path, seconds: float, frame_period_s: float) -> Path:
    """A log of ``seconds`` made of ``source`` played again and again, its times (the
    records' and the frames' inside the messages) shifted on by the source's span each
    time, one frame kept per ``frame_period_s`` (all its MAVLink kept): a long flight for
    measuring memory, without flying it in real time. Its MAVLink repeats (the autopilot's
    times go back each round: the telemetry sees reboots), which changes nothing of what
    memory a replay takes."""
    from mcap.writer import Writer

    from onboard.logs import bounded_messages

    with open(source, "rb") as stream:
        records = list(bounded_messages(stream))
    first = min(m.publish_time for _, _, m in records)
    span = max(m.publish_time for _, _, m in records) - first + 1
    period_ns = int(frame_period_s * 1e9)
    with open(out, "wb") as stream:
        writer = Writer(stream)
        writer.start(profile="", library="onboard-detector (bench recorder)")
        schemas: Dict[int, int] = {}
        channels: Dict[int, int] = {}
        last_frame = -(2**62)
        round_ = 0
        while round_ * span < seconds * 1e9:
            shift = round_ * span
            for schema, channel, message in records:
                if schema is not None and schema.id not in schemas:
                    schemas[schema.id] = writer.register_schema(
                        schema.name, schema.encoding, schema.data
                    )
                if channel.id not in channels:
                    channels[channel.id] = writer.register_channel(
                        channel.topic,
                        channel.message_encoding,
                        schemas.get(channel.schema_id, 0),
                        dict(channel.metadata),
                    )
                t_ns = message.publish_time + shift
                if t_ns - first >= seconds * 1e9:
                    continue
                data = message.data
                if channel.topic == "/camera/image":
                    if t_ns - last_frame < period_ns:
                        continue
                    last_frame = t_ns

                elif channel.topic == "/onboard/detections":
                    record = json.loads(data)
                    record["frame"]["t_exposure_local_ns"] += shift
                    record["frame"]["t_capture_local_ns"] += shift
                    data = json.dumps(record).encode()
                writer.add_message(
                    channels[channel.id],
                    log_time=message.log_time + shift,
                    data=data,
                    publish_time=t_ns,
                )
            round_ += 1
        writer.finish()
    return out


# Runs a command and prints its peak RSS (kB) as the last line. A child's ru_maxrss
# includes the high-water mark of the memory it was forked from (Linux records the old
# address space's at exec): measured straight from this benchmark, which holds gigabytes
# by then, every replay would read as this process's size. From this small process, the
# figure is the replay's own.
_PEAK_RSS_WRAPPER = (
    "import os, subprocess, sys\n"
    "child = subprocess.Popen(sys.argv[1:])\n"
    "_, status, usage = os.wait4(child.pid, 0)\n"
    "code = os.WEXITSTATUS(status) if os.WIFEXITED(status) else -1\n"
    "print(f'peak_rss_kb {usage.ru_maxrss} status {code}')\n"
)


def replay_rss(path: str) -> Dict[str, Any]:
    """``onboard replay PATH --speed max`` as a user runs it, in a process of its own: its
    frames, frame rate and peak resident memory (its own ru_maxrss, from wait4 in a small
    wrapper process: nothing of this benchmark's is in it)."""
    done = subprocess.run(
        [
            sys.executable,
            "-c",
            _PEAK_RSS_WRAPPER,
            sys.executable,
            "-m",
            "onboard",
            "replay",
            path,
            "--speed",
            "max",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        cwd=str(ROOT),
        check=False,
    )
    lines = done.stdout.splitlines()
    _, peak_kb, _, status = lines[-1].split()
    replayed = next(line for line in lines if line.startswith("replayed"))
    return {
        "status": int(status),
        "frames": int(replayed.split()[1]),
        "fps": float(replayed.split("(", 1)[1].split()[0]),
        "peak_rss_mb": int(peak_kb) / 1024,
        "log_mb": Path(path).stat().st_size / 1e6,
    }


def memory_figures(source: str, folder: Path) -> Dict[str, Any]:
    """Replay's peak RSS on a 1-minute and a 10-minute log (a frame a second)."""
    out: Dict[str, Any] = {}
    for minutes in (1, 10):
        log = stretched_log(source, folder / f"long-{minutes}min.mcap", 60.0 * minutes, 1.0)
        out[f"{minutes}min"] = replay_rss(str(log))
    out["ratio"] = out["10min"]["peak_rss_mb"] / out["1min"]["peak_rss_mb"]
    return out


def second_reader(path: str) -> Dict[str, Any]:
    """tools/mcap_check (Foxglove's @mcap/core and @foxglove/schemas) on one log: what
    `mcap doctor --strict-message-order` would say, and more (None: Node.js or the npm
    packages are not there)."""
    script = ROOT / "tools" / "mcap_check" / "check.mjs"
    if not (script.parent / "node_modules").is_dir():
        return {"errors": None, "warnings": None}
    beside = Path(sys.executable).parent / "node"
    done = subprocess.run(
        [str(beside) if beside.exists() else "node", str(script), path],
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
    )
    report = json.loads(done.stdout.splitlines()[-1])
    return {
        "messages": report["messages"],
        "errors": len(report["errors"]),
        "warnings": len(report["warnings"]),
        "first": (report["errors"] + report["warnings"])[:1],
    }


def reader_text(report: Dict[str, Any]) -> str:
    """What :func:`second_reader` found, in words."""
    if report["errors"] is None:
        return "not run (tools/mcap_check has no node_modules: python3 tools/dev.py venv)"
    return f"{report['errors']} errors, {report['warnings']} warnings"


def import_figures(source: str, folder: Path, seconds: float = 200.0) -> Dict[str, Any]:
    """A ``seconds`` tlog and its video, made of ``source``'s MAVLink and frames played
    again and again (times shifted on each round, as :func:`stretched_log`), imported with
    ``onboard log import`` and replayed at ``--speed max``."""
    import cv2

    from onboard.logs import bounded_messages
    from onboard.replay import read_log

    packets: List[Any] = []
    with open(source, "rb") as stream:
        for _, channel, message in bounded_messages(stream):
            if channel.topic == "/mavlink/in":
                packets.append((message.publish_time, bytes(message.data)))
    frames = list(read_log(source).images())
    first = min(packets[0][0], frames[0].exposure_ns)
    span = max(packets[-1][0], frames[-1].exposure_ns) - first + 1
    to_unix = time.time_ns() - first
    tlog = folder / "long.tlog"
    rounds = int(seconds * 1e9 // span) + 1
    with open(tlog, "wb") as out:
        for r in range(rounds):
            for t_ns, data in packets:
                at = t_ns + r * span
                if at - first < seconds * 1e9:
                    out.write(int((at + to_unix) // 1000).to_bytes(8, "big") + data)
    period_s = (frames[-1].exposure_ns - frames[0].exposure_ns) / 1e9 / max(1, len(frames) - 1)
    fps = 1.0 / period_s if period_s > 0 else 10.0
    video = folder / "long.mp4"
    first_image = frames[0].image()
    assert first_image is not None
    height, width = first_image.shape[:2]
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"mp4v"), fps, (width, height))
    count = int(seconds * fps)
    images = [f.image() for f in frames]
    for k in range(count):
        image = images[k % len(images)]
        if image is not None:
            writer.write(image)
    writer.release()
    offset_s = (frames[0].exposure_ns - first) / 1e9
    imported = folder / "long-imported.mcap"
    began = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "onboard", "log", "import", str(tlog), str(imported),
         "--video", str(video), "--video-start", f"+{offset_s:.3f}", "--json"],
        capture_output=True, text=True, check=True, cwd=str(ROOT),
    )  # fmt: skip
    import_s = time.monotonic() - began
    written = json.loads(done.stdout)
    replayed = replay_rss(str(imported))
    return {
        "seconds": seconds,
        "tlog_mb": tlog.stat().st_size / 1e6,
        "video_mb": video.stat().st_size / 1e6,
        "import_s": import_s,
        "written": written,
        "replay": replayed,
        "doctor": second_reader(str(imported)),
    }


def free_port(kind: int) -> int:
    """A loopback port nothing holds now (the benchmark never uses the defaults)."""
    return sockets.free_port(kind)


def sigkill_loss(folder: Path) -> Dict[str, Any]:
    toml = folder / "kill.toml"
    toml.write_text(
        f'[recorder]\ndirectory = "{folder / "killed"}"\n'
        f'[zenoh]\nlisten = ["tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"]\n'
        f'[telemetry]\nconnection = "udpin:127.0.0.1:{free_port(socket.SOCK_DGRAM)}"\n'
    )
    process = subprocess.Popen(
        [
            sys.executable,
            "-u",
            "-m",
            "onboard",
            "sim",
            "--config",
            str(toml),
            "--duration",
            "120",
            "--summary-every-s",
            "1",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        cwd=str(ROOT),
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )
    assert process.stdout is not None
    for line in process.stdout:
        if line.startswith("t+") and float(line[2:7]) >= 5.0:
            break
    killed_ns = time.monotonic_ns()
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)
    (path,) = (folder / "killed").glob("*.mcap")
    summary = read_summary(str(path))
    last_ns = max(c.last_ns for c in summary.channels.values())
    return {
        "lost_s": (killed_ns - last_ns) / 1e9,
        "messages_readable": summary.messages,
        "truncated": summary.truncated,
    }


def recorder_windows(config: Any, args: Any) -> Dict[str, Any]:
    """One run of ``bench service``'s with the recorder on, paused in the A windows and
    recording in the B ones (onboard/core/paired.py): per pair its cost on the FPS, 1 - on/off,
    and on the process's CPU a frame, on/off - 1; medians with 95 % intervals."""

    def switch(condition: str, run: Any) -> None:
        recorder = next(s for s in run.service.sinks if isinstance(s, FlightRecorder))
        recorder.paused = condition == "a"

    windows = bench_service.Windows(args.pairs, args.window_s, switch)
    frames = bench_service.render_frames(config, bench_service.LEVEL_LEG_S, windows.seconds, 40.0)
    trial_args = argparse.Namespace(
        seconds=windows.seconds, rate_hz=40.0, start_at_s=bench_service.LEVEL_LEG_S, no_nice=False
    )
    figures = bench_service.trial(config, frames, trial_args, windows)
    fps, cpu = bench_service.window_rates(figures["windows"])
    return {
        "windows": figures["windows"],
        "fps_cost": paired.estimate(paired.ratios(fps, lambda off, on: 1 - on / off)),
        "cpu_cost": paired.estimate(paired.ratios(cpu, lambda off, on: on / off - 1)),
        "recorder": figures["recorder"],
        "wall_s": figures["wall_s"],
    }


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(prog="bench recorder", description=__doc__.split("\n")[0])
    parser.add_argument("--pairs", type=int, default=10, help="pairs of windows (off, on)")
    parser.add_argument("--window-s", type=float, default=1.5, help="each window's length")
    parser.add_argument("--replay-pairs", type=int, default=6, help="pairs of (replay, bare)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--replay-only", metavar="LOG", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.replay_only:
        print(json.dumps(paired_replay(args.replay_only, default_config(), args.replay_pairs)))
        return 0
    folder = Path(tempfile.mkdtemp(prefix="bench-recorder-"))
    base = default_config()
    config = dataclasses.replace(
        base,
        recorder=dataclasses.replace(base.recorder, enabled=True, directory=str(folder / "runs")),
    )
    windows = recorder_windows(config, args)
    last = windows["recorder"]
    replayed = in_a_fresh_process("--replay-only", last["file"], args.replay_pairs)
    result = {
        "windows": windows["windows"],
        "recorder_fps_cost": dataclasses.asdict(windows["fps_cost"]),
        "recorder_cpu_cost": dataclasses.asdict(windows["cpu_cost"]),
        "recorder_cpu_share": last["cpu_s"] / windows["wall_s"],
        "recorded_mb": last["bytes"] / 1e6,
        "recorded_images": last["frames_logged"],
        "recorder_dropped": last["dropped"],
        "replay": replayed,
        "replay_memory": memory_figures(last["file"], folder),
        "doctor": second_reader(last["file"]),
        "import": import_figures(last["file"], folder),
        **{f"sigkill_{k}": v for k, v in sigkill_loss(folder).items()},
    }
    if args.json:
        print(json.dumps(result))
        return 0
    print(
        f"bench recorder: one run of bench service (frames offered at 40 Hz), {args.pairs} "
        f"pairs of {args.window_s:g} s windows A B B A ...; A the recorder paused, B recording"
    )
    for w in windows["windows"]:
        print(
            f"  pair {w['pair']:2d} recorder {'on ' if w['condition'] == 'b' else 'off'} "
            f"{w['frames']:4d} frames {w['frames'] / w['wall_s']:6.2f} fps "
            f"{w['cpu_s'] / max(1, w['frames']) * 1e3:6.1f} ms CPU a frame"
        )
    print("  " + paired.describe("recorder's cost on the FPS", windows["fps_cost"], 0.03, False))
    print(
        "  "
        + paired.describe("recorder's cost on the CPU a frame", windows["cpu_cost"], 0.03, False)
    )
    print(
        f"  recorder writer thread: {100 * result['recorder_cpu_share']:.1f} % of one core over "
        f"the run (paused half of it); {result['recorded_mb']:.1f} MB, "
        f"{result['recorded_images']} JPEG frames; dropped "
        f"{result['recorder_dropped'] or 'nothing'}"
    )
    print(
        f"  replay --speed max against the bare inference on its frames, {args.replay_pairs} "
        f"pairs A B B A ... ({replayed['frames']} frames a pass, a process of its own):"
    )
    for w in replayed["windows"]:
        print(
            f"    pair {w['pair']:2d} {'replay' if w['condition'] == 'a' else 'bare  '} "
            f"{w['fps']:6.2f} fps {w['cpu_ms']:6.1f} ms CPU a frame"
        )
    over = paired.Estimate(**replayed["replay_over_bare"])
    cost = paired.Estimate(**replayed["cpu_cost"])
    print("    " + paired.describe("FPS, replay over bare", over, 0.95, at_least=True))
    print(
        f"    the replay's CPU a frame over the bare one's (decoding its JPEGs included): "
        f"median {100 * cost.median:+.1f} %, 95 % interval {100 * cost.low:+.1f} to "
        f"{100 * cost.high:+.1f} %"
    )
    doctor = result["doctor"]
    print(
        f"  the recorded log in the second reader (Foxglove's @mcap/core, strict order, "
        f"@foxglove/schemas): {reader_text(doctor)} {doctor.get('first') or ''}  goal 0 and 0"
    )
    memory = result["replay_memory"]
    print(
        f"  replay's peak RSS: {memory['1min']['peak_rss_mb']:.0f} MB on a 1-minute log "
        f"({memory['1min']['frames']} frames, {memory['1min']['log_mb']:.1f} MB), "
        f"{memory['10min']['peak_rss_mb']:.0f} MB on a 10-minute log "
        f"({memory['10min']['frames']} frames, {memory['10min']['log_mb']:.1f} MB): "
        f"ratio {memory['ratio']:.3f}   goal <= 1.10"
    )
    done = result["import"]
    print(
        f"  log import: a {done['seconds']:g} s tlog ({done['tlog_mb']:.1f} MB) and its video "
        f"({done['video_mb']:.1f} MB) in {done['import_s']:.1f} s: "
        f"{done['written']['mavlink']} MAVLink packets, {done['written']['frames']} frames; "
        f"replayed: {done['replay']['frames']} frames at {done['replay']['fps']:.1f} fps, peak RSS "
        f"{done['replay']['peak_rss_mb']:.0f} MB; second reader {reader_text(done['doctor'])}"
    )
    print(
        f"  SIGKILL after 5 s of onboard sim: {result['sigkill_lost_s']:.2f} s lost "
        f"(flush_s {base.recorder.flush_s:g}); {result['sigkill_messages_readable']} messages "
        f"readable   goal <= 1 s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
