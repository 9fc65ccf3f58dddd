"""``onboard sim-autopilot``: the simulated ArduPilot/PX4 flying the survey over real MAVLink."""

from __future__ import annotations

import argparse
import json
import math
import signal
from typing import IO

from onboard.commands.common import flight_times, radio_endpoint, radio_flag, within
from onboard.errors import OnboardError

NAME = "sim-autopilot"
HELP = "a simulated ArduPilot/PX4 flying the survey mission over real MAVLink"
PARENTS = (radio_flag(),)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.description = (
        "Fly the scripted survey and stream it as an ArduPilot or PX4 flight "
        "controller does, on real MAVLink; answers TIMESYNC and SET_MESSAGE_INTERVAL."
    )
    parser.add_argument(
        "--mavlink",
        default="udpout:127.0.0.1:14550",
        metavar="URL",
        help="pymavlink connection string (default: udpout:127.0.0.1:14550)",
    )
    parser.add_argument("--profile", choices=["ardupilot", "px4"], default="ardupilot")
    parser.add_argument(
        "--gimbal",
        choices=["v2", "legacy", "fixed"],
        default="v2",
        help="v2: GIMBAL_DEVICE_ATTITUDE_STATUS; legacy: MOUNT_ORIENTATION and "
        "MOUNT_STATUS; fixed: no gimbal messages",
    )
    parser.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--system-id", type=int, default=1)
    parser.add_argument("--mavlink1", action="store_true", help="send MAVLink 1 frames")
    parser.add_argument("--clock-drift-ppm", type=float, default=0.0)
    parser.add_argument(
        "--boot-age-s",
        type=float,
        default=123.456,
        help="how long the autopilot has been up at the start: its clock offset",
    )
    parser.add_argument("--jitter-ms", type=float, default=0.0, help="latency jitter, uniform")
    parser.add_argument("--loss", type=float, default=0.0, help="fraction of packets dropped")
    parser.add_argument(
        "--garbage-every-s",
        type=float,
        default=0.0,
        help="send random bytes and a CRC-bad frame this often",
    )
    parser.add_argument(
        "--reboot-at-s",
        type=float,
        metavar="T",
        help="reboot at flight time T (2 s down, clock from zero)",
    )
    parser.add_argument("--silence-at-s", type=float, metavar="T", help="fall silent at T")
    parser.add_argument("--silence-s", type=float, default=10.0, help="for this long")
    parser.add_argument("--start-at-s", type=float, default=0.0, help="flight time to start at")
    parser.add_argument(
        "--announce",
        action="store_true",
        help="first print the clocks as one JSON line (for benchmarks)",
    )


def run(args: argparse.Namespace, out: IO[str]) -> int:
    # Lazy: see onboard.commands (what run needs loads when it runs).
    from onboard.sim.autopilot import SimAutopilot, SimOptions

    options = SimOptions(
        connection=args.mavlink,
        profile=args.profile,
        gimbal=args.gimbal,
        seed=args.seed,
        duration_s=args.duration,
        system_id=args.system_id,
        mavlink1=args.mavlink1,
        clock_drift_ppm=args.clock_drift_ppm,
        boot_age_s=args.boot_age_s,
        jitter_ms=args.jitter_ms,
        loss=args.loss,
        garbage_every_s=args.garbage_every_s,
        reboot_at_s=args.reboot_at_s,
        silence_at_s=args.silence_at_s,
        silence_s=args.silence_s,
        start_at_s=args.start_at_s,
        radio_connection=radio_endpoint(NAME, args.radio),
    )
    # A MAVLink system id is one byte, and 0 is "everyone"; a crystal drifts by tens of ppm,
    # a broken one by hundreds: beyond 1 % no clock sync is meant to hold.
    within(NAME, "--system-id", args.system_id, 1, 255, "", "a MAVLink system id")
    within(NAME, "--clock-drift-ppm", args.clock_drift_ppm, -10_000, 10_000, "ppm")
    flight_times(
        NAME,
        args.seed,
        start_at_s=args.start_at_s,
        reboot_at_s=args.reboot_at_s,
        silence_at_s=args.silence_at_s,
    )
    if not 0.0 <= args.loss < 1.0:
        raise OnboardError(
            f"onboard sim-autopilot: --loss must be within [0, 1), got {args.loss:g}"
        )
    for name in ("duration", "jitter_ms", "garbage_every_s", "silence_s", "boot_age_s"):
        value = getattr(args, name)
        if value is not None and not (math.isfinite(value) and value >= 0):
            flag = "--" + name.replace("_", "-")
            raise OnboardError(f"onboard sim-autopilot: {flag} must be >= 0, got {value:g}")
    autopilot = SimAutopilot(options)
    try:
        autopilot.open()
    except Exception as error:  # pymavlink's errors for a bad connection string vary
        raise OnboardError(
            f"onboard sim-autopilot: --mavlink {args.mavlink!r} cannot be opened: {error}"
        ) from None
    flight_s = autopilot.flight.duration_s
    if args.announce:
        # One JSON line with the clocks, so that another process (a benchmark)
        # can compute this flight's truth: CLOCK_MONOTONIC is system-wide.
        print(json.dumps(autopilot.clocks()), file=out, flush=True)
    print(
        f"sim-autopilot: {args.profile} profile, gimbal {args.gimbal}, seed {args.seed}, "
        f"MAVLink {'1' if args.mavlink1 else '2'} to {args.mavlink}; mission {flight_s:.0f} s"
        + (f", stopping after {args.duration:g} s" if args.duration is not None else "")
        + "; Ctrl-C stops",
        file=out,
        flush=True,
    )
    # SIGTERM (systemd, a test harness) ends the flight as Ctrl-C does.
    signal.signal(signal.SIGTERM, lambda *_: autopilot.stop())
    try:
        autopilot.run()
    except KeyboardInterrupt:
        pass
    finally:
        autopilot.close()
    sent = sum(v for k, v in autopilot.sent.items() if k != "GARBAGE")
    print(
        f"sim-autopilot: sent {sent} messages ({autopilot.dropped} dropped on purpose), "
        f"answered {autopilot.timesync_answers} TIMESYNC, {len(autopilot.commands)} interval "
        f"requests, {autopilot.reboots} reboots",
        file=out,
    )
    return 0
