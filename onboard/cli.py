"""``onboard <command>``: parse the arguments, load the configuration, call one function.

Every failure the user can fix is an :class:`~onboard.errors.OnboardError`:
printed as one line on stderr, without a traceback, with exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from typing import IO, Any, Dict, List, Optional, Sequence, Tuple

from onboard import __version__
from onboard.config import Config, default_config, load_config, render_example
from onboard.core.boxes import LAYOUTS
from onboard.core.experts import EXPERTS
from onboard.core.gsd import ground_sample_distance, reference_box_px
from onboard.core.messages import resize_plan_record
from onboard.core.resize import bucket_shapes, plan_for_altitude, reference_length_px
from onboard.errors import OnboardError
from onboard.types import SizeWH

#: A sweep longer than this is a typo (a step of 0.001 m), not a pre-flight check.
MAX_SWEEP_ROWS = 10_000

EXIT_USAGE = 2


def _load(path: Optional[str]) -> Tuple[Config, str]:
    """The configuration and the name to show for it."""
    if path is None:
        return default_config(), "built-in defaults"
    return load_config(path), path


def _parse_sweep(text: str) -> List[float]:
    """``START:STOP:STEP`` in metres, STOP included."""
    usage = f"onboard plan: --sweep must be START:STOP:STEP in metres, e.g. 5:120:5; got {text!r}"
    parts = text.split(":")
    if len(parts) != 3:
        raise OnboardError(usage)
    try:
        start, stop, step = (float(p) for p in parts)
    except ValueError:
        raise OnboardError(usage) from None
    if not all(math.isfinite(v) for v in (start, stop, step)):
        raise OnboardError(usage)
    if start <= 0:
        raise OnboardError(f"onboard plan: --sweep START must be > 0 m above ground, got {start:g}")
    if stop < start:
        raise OnboardError(f"onboard plan: --sweep STOP must be >= START ({start:g}), got {stop:g}")
    if step <= 0:
        raise OnboardError(f"onboard plan: --sweep STEP must be > 0, got {step:g}")
    count = math.floor((stop - start) / step + 1e-9) + 1
    if count > MAX_SWEEP_ROWS:
        raise OnboardError(
            f"onboard plan: --sweep {text} gives {count} altitudes, more than {MAX_SWEEP_ROWS}"
        )
    # Multiply rather than accumulate, so 0.1-metre steps do not drift.
    return [start + i * step for i in range(count)]


def _parse_frame(text: Optional[str], config: Config) -> SizeWH:
    if text is None:
        return config.camera.image_wh
    parts = text.lower().replace("×", "x").split("x")
    try:
        width_px, height_px = (int(p) for p in parts)
    except ValueError:
        width_px = height_px = 0
    if width_px <= 0 or height_px <= 0 or len(parts) != 2:
        raise OnboardError(f"onboard plan: --frame must be WIDTHxHEIGHT in pixels, got {text!r}")
    return (width_px, height_px)


def _plan_record(config: Config, frame_wh: SizeWH, altitude_agl_m: float) -> Dict[str, Any]:
    plan = plan_for_altitude(frame_wh, altitude_agl_m, config.camera, config.adaptive)
    gsd = ground_sample_distance(config.camera, altitude_agl_m, frame_wh)
    record = {"altitude_agl_m": altitude_agl_m, **resize_plan_record(plan)}
    record["gsd_native_xy_m_per_px"] = [gsd.x_m_per_px, gsd.y_m_per_px]
    record["reference_class"] = config.adaptive.reference_class
    record["reference_length_px"] = reference_length_px(plan, config.adaptive.reference_length_m)
    return record


def _wh(size: Sequence[int]) -> str:
    return f"{size[0]} × {size[1]}"


def _reference_line(config: Config) -> str:
    adaptive = config.adaptive
    length_px, width_px = reference_box_px(
        adaptive.reference_length_m, adaptive.reference_width_m, adaptive.reference_area_px2
    )
    return (
        f"{adaptive.reference_class} {adaptive.reference_length_m:g} × "
        f"{adaptive.reference_width_m:g} m covering {adaptive.reference_area_px2:g} px² "
        f"({length_px:.1f} × {width_px:.1f} px)"
    )


def _print_one(record: Dict[str, Any], config: Config, source: str, out: IO[str]) -> None:
    clamp = record["clamp"]
    bucket = record["bucket_px"]
    gsd_x, gsd_y = record["gsd_native_xy_m_per_px"]
    rows = [
        ("frame", f"{_wh(record['native_wh'])} px"),
        (
            "native GSD",
            f"{100 * record['gsd_native_m_per_px']:.2f} cm/px "
            f"(x {100 * gsd_x:.2f}, y {100 * gsd_y:.2f})",
        ),
        (
            "target GSD",
            f"{100 * record['gsd_target_m_per_px']:.2f} cm/px: {_reference_line(config)}",
        ),
        (
            "scale",
            f"{record['scale']:.4f}"
            + (f" (clamped by {clamp}; ideal {record['ideal_scale']:.4f})" if clamp else ""),
        ),
        ("resized", f"{_wh(record['resized_wh'])} px"),
        (
            "model input",
            f"{_wh(record['input_wh'])} px"
            + (f", bucket {bucket}" if bucket is not None else "")
            + f", {100 * record['padding_fraction']:.1f} % padding",
        ),
        (
            f"{record['reference_class']} length",
            f"{record['reference_length_px']:.1f} px in the model input",
        ),
        ("interpolation", record["interpolation"]),
    ]
    print(f"Resize plan at {record['altitude_agl_m']:g} m above ground ({source})", file=out)
    for name, value in rows:
        print(f"  {name:<16} {value}", file=out)


def _print_sweep(
    records: List[Dict[str, Any]], config: Config, source: str, frame_wh: SizeWH, out: IO[str]
) -> None:
    camera = config.camera
    reference = config.adaptive.reference_class
    print(
        f"Resize plans for a {_wh(frame_wh)} px frame, sensor {camera.sensor_width_mm:g} × "
        f"{camera.sensor_height_mm:g} mm, f = {camera.focal_length_mm:g} mm ({source})",
        file=out,
    )
    target_cm_per_px = 100 * records[0]["gsd_target_m_per_px"]
    print(f"Target GSD {target_cm_per_px:.2f} cm/px: {_reference_line(config)}", file=out)
    header = (
        f"{'alt_m':>7} {'gsd_cm/px':>9} {'scale':>7} {'clamp':<11} {'resized':>11} "
        f"{'input':>11} {'pad_%':>6} {reference + '_px':>8}"
    )
    print(header, file=out)
    for r in records:
        print(
            f"{r['altitude_agl_m']:>7g} {100 * r['gsd_native_m_per_px']:>9.2f} "
            f"{r['scale']:>7.4f} {r['clamp'] or '-':<11} {_wh(r['resized_wh']):>11} "
            f"{_wh(r['input_wh']):>11} {100 * r['padding_fraction']:>6.1f} "
            f"{r['reference_length_px']:>8.1f}",
            file=out,
        )
    used = {tuple(r["input_wh"]) for r in records}
    shapes = bucket_shapes(frame_wh, config.adaptive)
    if shapes:
        print(
            f"Input shapes to build and warm up: {len(shapes)} buckets, {len(used)} of them "
            "used over this sweep (*):",
            file=out,
        )
        print(
            "  " + "  ".join(f"{w}×{h}" + ("*" if (w, h) in used else "") for w, h in shapes),
            file=out,
        )
    else:
        print(f"No buckets: {len(used)} distinct input shapes over this sweep.", file=out)


def _cmd_plan(args: argparse.Namespace, out: IO[str]) -> int:
    config, source = _load(args.config)
    frame_wh = _parse_frame(args.frame, config)
    if args.sweep is None:
        if not (math.isfinite(args.altitude_m) and args.altitude_m > 0):
            raise OnboardError(
                f"onboard plan: --altitude-m must be > 0 m above ground, got {args.altitude_m:g}"
            )
        record = _plan_record(config, frame_wh, args.altitude_m)
        if args.json:
            print(json.dumps(record), file=out)
        else:
            _print_one(record, config, source, out)
        return 0
    records = [_plan_record(config, frame_wh, a) for a in _parse_sweep(args.sweep)]
    if args.json:
        print(json.dumps(records), file=out)
    else:
        _print_sweep(records, config, source, frame_wh, out)
    return 0


def _cmd_config_check(args: argparse.Namespace, out: IO[str]) -> int:
    config, source = _load(args.config)
    camera = config.camera
    print(
        f"{source}: valid; camera {camera.image_width_px}×{camera.image_height_px} px, "
        f"{camera.mount} mount; reference {_reference_line(config)}",
        file=out,
    )
    return 0


def _cmd_config_example(args: argparse.Namespace, out: IO[str]) -> int:
    out.write(render_example())
    return 0


def _cmd_sim_autopilot(args: argparse.Namespace, out: IO[str]) -> int:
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


def _cmd_telemetry(args: argparse.Namespace, out: IO[str]) -> int:
    import asyncio
    import dataclasses

    from onboard.telemetry_view import watch

    config, _ = _load(args.config)
    overrides = {}
    if args.mavlink is not None:
        overrides["connection"] = args.mavlink
    if args.backend is not None:
        overrides["backend"] = args.backend
    if overrides:
        config = dataclasses.replace(
            config, telemetry=dataclasses.replace(config.telemetry, **overrides)
        )
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise OnboardError(f"onboard telemetry: --duration must be > 0 s, got {args.duration:g}")
    try:
        return asyncio.run(watch(config, args.duration, args.json, args.rate_hz, out))
    except KeyboardInterrupt:
        return 0


def _detect_expert(args: argparse.Namespace, config: Any) -> Tuple[str, str]:
    """The expert ``onboard detect`` uses, and why (auto: the service's own choice)."""
    from onboard.core.experts import choose_expert

    if args.expert != "auto":
        return args.expert, "--expert"
    choice = choose_expert(args.off_nadir_deg, args.altitude_m is not None, None, config.experts)
    return choice.expert, choice.reason


def _cmd_detect(args: argparse.Namespace, out: IO[str]) -> int:
    import cv2

    from onboard.pipeline import detect_frame, detection_records, open_expert

    config, _ = _load(args.config)
    if args.altitude_m is not None and not (math.isfinite(args.altitude_m) and args.altitude_m > 0):
        raise OnboardError(
            f"onboard detect: --altitude-m must be > 0 m above ground, got {args.altitude_m:g}"
        )
    if not (math.isfinite(args.off_nadir_deg) and 0 <= args.off_nadir_deg <= 180):
        raise OnboardError(
            f"onboard detect: --off-nadir-deg must be within [0, 180], got {args.off_nadir_deg:g}"
        )
    if args.draw is not None and len(args.images) != 1:
        raise OnboardError("onboard detect: --draw takes one image, got "
                           f"{len(args.images)}")  # fmt: skip
    expert, reason = _detect_expert(args, config)
    detector = open_expert(expert, config, args.model, args.layout)
    if detector.spec.fixed_input_wh is None and args.altitude_m is None:
        raise OnboardError(
            f"onboard detect: {detector.path} resizes by altitude: give --altitude-m "
            "(or --expert baseline)"
        )
    results = []
    for name in args.images:
        image = cv2.imread(name, cv2.IMREAD_COLOR)
        if image is None:
            raise OnboardError(f"{name}: not a readable image")
        frame = detect_frame(detector, image, args.altitude_m, config)
        records = [{"image": name, "expert": expert, **r}
                   for r in detection_records(detector, frame.detections)]  # fmt: skip
        results += records
        if args.draw is not None:
            for record in records:
                x0, y0, x1, y1 = (int(v) for v in record["box_xyxy"])
                cv2.rectangle(image, (x0, y0), (x1, y1), (0, 0, 255), 2)
                cv2.putText(image, record["class"], (x0, max(0, y0 - 4)),
                            cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1)  # fmt: skip
            if not cv2.imwrite(args.draw, image):
                raise OnboardError(f"{args.draw}: cannot write the image")
        if not args.json:
            print(f"{name}: {len(records)} detections by {expert} ({reason}): "
                  f"{detector.spec.name}, model input {_wh(frame.plan.input_wh)}, "
                  f"{frame.times.total_ns / 1e6:.1f} ms on {detector.providers[0]}",
                  file=out)  # fmt: skip
            for record in records:
                x0, y0, x1, y1 = record["box_xyxy"]
                print(f"  {record['class']:<10} {record['score']:.2f}  "
                      f"[{x0:.1f}, {y0:.1f}, {x1:.1f}, {y1:.1f}]", file=out)  # fmt: skip
    if args.json:
        print(json.dumps(results), file=out)
    return 0


def _cmd_bench(args: argparse.Namespace, out: IO[str]) -> int:
    from onboard.bench import bench_main

    config, _ = _load(args.config)
    if args.frames < 2:
        raise OnboardError(f"onboard bench: --frames must be at least 2, got {args.frames}")
    return bench_main(config, args.frames, args.json, out)


def _positive_duration(command: str, value: Optional[float]) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        raise OnboardError(f"onboard {command}: --duration must be > 0 s, got {value:g}")


def _print_lines(lines: Sequence[str], out: IO[str]) -> None:
    for line in lines:
        print(line, file=out, flush=True)


def _cmd_run(args: argparse.Namespace, out: IO[str]) -> int:
    import asyncio
    import logging

    from onboard.adapters.camera import CameraCapture, CaptureOptions
    from onboard.adapters.telemetry_source import open_link
    from onboard.adapters.zenoh_bus import ZenohBus
    from onboard.runtime import install_stop_signals
    from onboard.service import BusSink, Service, ServiceSources
    from onboard.service_view import LiveSummary, summary_lines

    config, name = _load(args.config)
    _positive_duration("run", args.duration)
    capture = config.capture
    if capture.source == "sim":
        raise OnboardError(
            f'{name}: capture.source "sim" is the synthetic camera of `onboard sim`; '
            "set a camera (an index, a device, a URL, a GStreamer pipeline or folder:DIR) "
            "for onboard run"
        )
    logging.basicConfig(level=logging.INFO, format="onboard: %(message)s")
    options = CaptureOptions(
        int(capture.exposure_latency_ms * 1e6), capture.reopen_initial_s, capture.reopen_max_s
    )
    sources = ServiceSources(
        open_link=lambda telemetry: open_link(config.telemetry, telemetry),
        open_camera=lambda slot: CameraCapture(capture.source, slot, options),
        describe={"camera": capture.source, "autopilot": config.telemetry.connection},
    )
    print(f"onboard run: {name}; camera {capture.source}, autopilot "
          f"{config.telemetry.backend} on {config.telemetry.connection}, Zenoh "
          f"{config.zenoh.mode} {list(config.zenoh.listen) + list(config.zenoh.connect)} as "
          f"onboard/{config.zenoh.vehicle_id}/; warming up the models", file=out,
          flush=True)  # fmt: skip
    service = Service(config, sources, [])
    service.sinks = [BusSink(ZenohBus(config.zenoh, info=lambda: service.info)),
                     LiveSummary(out, args.summary_every_s)]  # fmt: skip
    from onboard.adapters.recorder import attach_recorder

    attach_recorder(config, service, out)
    service.warm_up()
    print("onboard run: running; SIGINT or SIGTERM stops", file=out, flush=True)

    async def main() -> Any:
        stop = asyncio.Event()
        restore = install_stop_signals(stop)
        timer = None
        if args.duration is not None:
            timer = asyncio.get_event_loop().call_later(args.duration, stop.set)
        try:
            return await service.run(stop)
        finally:
            restore()
            if timer is not None:
                timer.cancel()

    report = asyncio.run(main())
    lines = summary_lines(report)
    _print_lines(lines, out)
    return 0


def _cmd_sim(args: argparse.Namespace, out: IO[str]) -> int:
    import asyncio
    import dataclasses

    from onboard.service_view import LiveSummary, summary_lines
    from onboard.sim.flight import build_sim, fly, score_lines

    config, name = _load(args.config)
    _positive_duration("sim", args.duration)
    if config.capture.source != "sim":
        config = dataclasses.replace(
            config, capture=dataclasses.replace(config.capture, source="sim")
        )
    endpoints = list(config.zenoh.listen) + list(config.zenoh.connect)
    run = build_sim(config, args.seed, args.start_at_s,
                    [LiveSummary(out, args.summary_every_s)], out=out)  # fmt: skip
    print(
        f"onboard sim: {name}; simulated autopilot on {config.telemetry.connection} "
        f"(seed {args.seed}, from flight time {args.start_at_s:g} s), synthetic camera at "
        f"{config.capture.rate_hz:g} Hz, bundled models, Zenoh on {', '.join(endpoints)} as "
        f"onboard/{config.zenoh.vehicle_id}/; warming up the models",
        file=out,
        flush=True,
    )
    run.service.warm_up()
    print(f"onboard sim: flying for {args.duration:g} s; in another terminal: onboard gcs "
          f"--connect {endpoints[0] if endpoints else 'tcp/127.0.0.1:7447'}", file=out,
          flush=True)  # fmt: skip
    report = asyncio.run(fly(run, args.duration))
    _print_lines(summary_lines(report, score_lines(run.score.score)), out)
    if args.json:
        recall, precision = run.score.score.rates()
        print(json.dumps({
            "frames_processed": report.frames_processed, "frames_captured": report.frames_captured,
            "frames_dropped": report.frames_dropped, "detections": report.detections,
            "fps": report.frames_processed / report.wall_s if report.wall_s else 0.0,
            "by_expert": report.by_expert, "published": report.published,
            "recall": recall, "precision": precision, "stop_s": report.stop_s,
        }), file=out, flush=True)  # fmt: skip
    return 0


def _cmd_gcs(args: argparse.Namespace, out: IO[str]) -> int:
    from onboard.gcs import watch

    if args.count is not None and args.count < 1:
        raise OnboardError(f"onboard gcs: --count must be at least 1, got {args.count}")
    _positive_duration("gcs", args.duration)
    vehicle = args.vehicle
    if vehicle != "*" and not all(c.isalnum() or c in "-_" for c in vehicle):
        raise OnboardError(
            f"onboard gcs: --vehicle must be * or letters, digits, '-' and '_', got {vehicle!r}"
        )
    status, seen = watch(args.connect or ["tcp/127.0.0.1:7447"], vehicle, args.json, args.count,
                         out, args.duration)  # fmt: skip
    if args.count is not None and args.duration is not None and seen["detections"] < args.count:
        raise OnboardError(
            f"onboard gcs: {seen['detections']} of {args.count} detections messages arrived "
            f"within {args.duration:g} s"
        )
    return status


def _cmd_replay(args: argparse.Namespace, out: IO[str]) -> int:
    import asyncio

    from onboard.adapters.recorder import FlightRecorder, flight_metadata
    from onboard.adapters.zenoh_bus import ZenohBus
    from onboard.replay import compare, flight_messages, read_log, replay
    from onboard.service import BusSink, Service, ServiceSources

    config, name = _load(args.config)
    log = read_log(args.log)
    other = read_log(args.compare) if args.compare else None
    if log.truncated:
        print(f"onboard replay: warning: {args.log} is cut short ({log.truncated}); "
              "replaying what can be read", file=sys.stderr)  # fmt: skip
    if not log.frames:
        raise OnboardError(f"{args.log}: no frames to replay (/camera/image is empty)")
    service = Service(config, ServiceSources(lambda t: None, lambda s: None,
                                             {"replay": args.log}), [])  # fmt: skip
    sinks: List[Any] = []
    if args.publish:
        sinks.append(BusSink(ZenohBus(config.zenoh, info=lambda: service.info)))
    if args.out:
        metadata = {**flight_metadata(config, service), "replay_of": args.log}
        sinks.append(FlightRecorder(config.recorder, metadata, path=args.out))
    print(f"onboard replay: {args.log}: {len(log.frames)} frames, {len(log.mavlink)} MAVLink "
          f"packets; {name}; speed {args.speed}"
          + (f"; publishing as onboard/{config.zenoh.vehicle_id}/" if args.publish else "")
          + (f"; writing {args.out}" if args.out else ""), file=out, flush=True)  # fmt: skip
    report = asyncio.run(replay(log, config, args.speed, sinks, out, service))
    fps = report.frames / report.wall_s if report.wall_s else 0.0
    print(f"replayed {report.frames} frames in {report.wall_s:.1f} s ({fps:.2f} fps): "
          f"{report.detections} detections; experts "
          + ", ".join(f"{k} {v}" for k, v in sorted(report.by_expert.items()))
          + f"; MAVLink {report.mavlink_messages} messages, {report.mavlink_bad} bad",
          file=out)  # fmt: skip
    if args.json:
        for message in report.messages:
            print(json.dumps(message, separators=(",", ":")), file=out)
    if other is not None:
        old = flight_messages(other)
        print(f"against {args.compare} ({len(old)} frames):", file=out)
        compare(report.messages, old, out)
    return 0


def _cmd_log_recover(args: argparse.Namespace, out: IO[str]) -> int:
    from onboard.logs import read_summary, recover

    source, written = recover(args.file, args.out)
    state = f"cut short ({source.truncated})" if source.truncated else "whole already"
    print(f"{args.file}: {state}; wrote {written} messages to {args.out}", file=out)
    recovered = read_summary(args.out)
    print(f"{args.out}: {recovered.messages} messages over {recovered.duration_s:.1f} s, "
          f"readable to the end", file=out)  # fmt: skip
    return 0


def _cmd_log_info(args: argparse.Namespace, out: IO[str]) -> int:
    from onboard.logs import print_info, read_summary

    print_info(read_summary(args.file), args.json, out)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="onboard",
        description="Altitude-aware object detection on a drone's companion computer.",
    )
    parser.add_argument("--version", action="version", version=f"onboard-detector {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND")
    commands.required = True

    plan = commands.add_parser(
        "plan",
        help="print the adaptive resize plan for an altitude, or a table over altitudes",
        description="Print how the Adaptive Resizer sizes a nadir frame for the model: "
        "the ground sample distance, the scale, the resized size and the model input.",
    )
    which = plan.add_mutually_exclusive_group(required=True)
    which.add_argument(
        "--altitude-m", type=float, metavar="A", help="altitude above the ground in metres"
    )
    which.add_argument(
        "--sweep", metavar="START:STOP:STEP", help="a table over altitudes, e.g. 5:120:5"
    )
    plan.add_argument("--config", metavar="F", help="TOML configuration (default: built-in)")
    plan.add_argument(
        "--frame", metavar="WxH", help="frame size in pixels (default: the camera's image size)"
    )
    plan.add_argument("--json", action="store_true", help="print JSON instead of text")
    plan.set_defaults(handler=_cmd_plan)

    config = commands.add_parser("config", help="check a configuration, or print the example")
    config_commands = config.add_subparsers(dest="config_command", metavar="ACTION")
    config_commands.required = True
    check = config_commands.add_parser("check", help="validate a configuration file")
    check.add_argument("config", metavar="F", help="TOML configuration")
    check.set_defaults(handler=_cmd_config_check)
    example = config_commands.add_parser(
        "example", help="print a configuration with every key, its unit and default"
    )
    example.set_defaults(handler=_cmd_config_example)

    sim = commands.add_parser(
        "sim-autopilot",
        help="a simulated ArduPilot/PX4 flying the survey mission over real MAVLink",
        description="Fly the scripted survey and stream it as an ArduPilot or PX4 flight "
        "controller does, on real MAVLink; answers TIMESYNC and SET_MESSAGE_INTERVAL.",
    )
    sim.add_argument(
        "--mavlink",
        default="udpout:127.0.0.1:14550",
        metavar="URL",
        help="pymavlink connection string (default: udpout:127.0.0.1:14550)",
    )
    sim.add_argument("--profile", choices=["ardupilot", "px4"], default="ardupilot")
    sim.add_argument(
        "--gimbal",
        choices=["v2", "legacy", "fixed"],
        default="v2",
        help="v2: GIMBAL_DEVICE_ATTITUDE_STATUS; legacy: MOUNT_ORIENTATION and "
        "MOUNT_STATUS; fixed: no gimbal messages",
    )
    sim.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--system-id", type=int, default=1)
    sim.add_argument("--mavlink1", action="store_true", help="send MAVLink 1 frames")
    sim.add_argument("--clock-drift-ppm", type=float, default=0.0)
    sim.add_argument(
        "--boot-age-s",
        type=float,
        default=123.456,
        help="how long the autopilot has been up at the start: its clock offset",
    )
    sim.add_argument("--jitter-ms", type=float, default=0.0, help="latency jitter, uniform")
    sim.add_argument("--loss", type=float, default=0.0, help="fraction of packets dropped")
    sim.add_argument(
        "--garbage-every-s",
        type=float,
        default=0.0,
        help="send random bytes and a CRC-bad frame this often",
    )
    sim.add_argument(
        "--reboot-at-s",
        type=float,
        metavar="T",
        help="reboot at flight time T (2 s down, clock from zero)",
    )
    sim.add_argument("--silence-at-s", type=float, metavar="T", help="fall silent at T")
    sim.add_argument("--silence-s", type=float, default=10.0, help="for this long")
    sim.add_argument("--start-at-s", type=float, default=0.0, help="flight time to start at")
    sim.add_argument(
        "--announce",
        action="store_true",
        help="first print the clocks as one JSON line (for benchmarks)",
    )
    sim.set_defaults(handler=_cmd_sim_autopilot)

    telemetry = commands.add_parser(
        "telemetry",
        help="live view of the vehicle state and the link",
        description="Connect to the autopilot and print, per tick, the altitude above "
        "ground with its source, the gimbal, the camera's off-nadir angle, the clock offset "
        "and the link's health.",
    )
    telemetry.add_argument(
        "--mavlink", metavar="URL", help="connection string (default: telemetry.connection)"
    )
    telemetry.add_argument("--backend", choices=["pymavlink", "mavsdk"])
    telemetry.add_argument("--config", metavar="F")
    telemetry.add_argument("--duration", type=float, metavar="S")
    telemetry.add_argument("--rate-hz", type=float, default=2.0)
    telemetry.add_argument("--json", action="store_true", help="one JSON object per line")
    telemetry.set_defaults(handler=_cmd_telemetry)

    detect = commands.add_parser(
        "detect",
        help="run images through the detector path and print the boxes",
        description="Resize each image for its altitude (or letterbox it into a fixed-size "
        "model), run the ONNX model, decode, NMS, and print boxes in native pixels.",
    )
    detect.add_argument("images", nargs="+", metavar="IMAGE")
    detect.add_argument(
        "--altitude-m",
        type=float,
        metavar="A",
        help="altitude above ground of the images (the BEV expert needs it)",
    )
    detect.add_argument(
        "--expert",
        choices=["auto", *EXPERTS],
        default="auto",
        help="auto (default): the service's choice from --off-nadir-deg and the altitude",
    )
    detect.add_argument(
        "--off-nadir-deg",
        type=float,
        default=0.0,
        metavar="D",
        help="camera axis from straight down, for --expert auto (default 0)",
    )
    detect.add_argument(
        "--model",
        metavar="F",
        help="an ONNX model of your own in place of the expert's bundled one",
    )
    detect.add_argument(
        "--layout",
        choices=list(LAYOUTS),
        help="output layout when the model's metadata does not say",
    )
    detect.add_argument("--config", metavar="F")
    detect.add_argument(
        "--json", action="store_true", help="a list of {image, expert, class, score, box_xyxy}"
    )
    detect.add_argument("--draw", metavar="OUT.png", help="write the image with its boxes")
    detect.set_defaults(handler=_cmd_detect)

    bench = commands.add_parser(
        "bench",
        help="both experts over the same simulated nadir survey: FPS, speedup, stages, memory",
        description="Render FRAMES nadir frames from 10 to 120 m, run the BEV adaptive and "
        "the baseline expert over them, and print each one's FPS, their ratio, the time of "
        "each stage, peak RSS, and recall/precision against the truth.",
    )
    bench.add_argument("--frames", type=int, default=60)
    bench.add_argument("--config", metavar="F")
    bench.add_argument(
        "--json",
        action="store_true",
        help="one JSON object (fps_adaptive, fps_baseline, speedup, ...)",
    )
    bench.set_defaults(handler=_cmd_bench)

    run = commands.add_parser(
        "run",
        help="the onboard service: camera and autopilot in, detections out over Zenoh",
        description="Run the service until SIGINT or SIGTERM (or --duration): frames from "
        "[capture], the vehicle state from [telemetry], both experts, detections and status "
        "on Zenoh under onboard/<vehicle_id>/.",
    )
    run.add_argument("--config", metavar="F", help="TOML configuration (default: built-in)")
    run.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    run.add_argument("--summary-every-s", type=float, default=10.0, metavar="S",
                     help="print a status line this often (default 10)")  # fmt: skip
    run.set_defaults(handler=_cmd_run)

    sim = commands.add_parser(
        "sim",
        help="the main job on one machine: simulated autopilot and camera, the service, Zenoh",
        description="Fly the simulated survey: the simulated autopilot on real MAVLink over "
        "loopback UDP, the synthetic camera rendering the world at its pose, and the service "
        "(the code of onboard run) with the bundled models publishing on Zenoh. Prints a live "
        "summary and, at the end, frames, detections, FPS, expert share and recall/precision "
        "against the world's truth.",
    )
    sim.add_argument("--duration", type=float, default=60.0, metavar="S",
                     help="seconds to fly (default 60)")  # fmt: skip
    sim.add_argument("--config", metavar="F", help="TOML configuration (default: built-in)")
    sim.add_argument("--seed", type=int, default=0, help="the world and the flight")
    sim.add_argument("--start-at-s", type=float, default=80.0, metavar="T",
                     help="flight time to start at (default 80: the 70 m leg's end, the climb, "
                     "the oblique sweep)")  # fmt: skip
    sim.add_argument("--summary-every-s", type=float, default=5.0, metavar="S")
    sim.add_argument("--json", action="store_true", help="also print the summary as JSON")
    sim.set_defaults(handler=_cmd_sim)

    gcs = commands.add_parser(
        "gcs",
        help="a ground station: every vehicle's detections and status, live",
        description="Connect to vehicles over Zenoh and print their detections, status and "
        "presence; --json prints each message as one line.",
    )
    gcs.add_argument("--connect", action="append", metavar="ENDPOINT",
                     help="Zenoh endpoint, repeatable (default tcp/127.0.0.1:7447)")  # fmt: skip
    gcs.add_argument("--vehicle", default="*", metavar="ID", help="a vehicle id, or * (all)")
    gcs.add_argument("--json", action="store_true", help="one message per line")
    gcs.add_argument("--count", type=int, metavar="N", help="exit after N detections messages")
    gcs.add_argument("--duration", type=float, metavar="S", help="exit after S seconds")
    gcs.set_defaults(handler=_cmd_gcs)

    log = commands.add_parser("log", help="flight logs (MCAP): what they hold")
    log_commands = log.add_subparsers(dest="log_command", required=True, metavar="COMMAND")
    info = log_commands.add_parser(
        "info", help="channels, message counts, duration and gaps of a flight log"
    )
    info.add_argument("file", metavar="FILE")
    info.add_argument("--json", action="store_true")
    info.set_defaults(handler=_cmd_log_info)
    recover = log_commands.add_parser(
        "recover", help="rewrite a log cut short (a crash) as a whole file with its summary"
    )
    recover.add_argument("file", metavar="FILE")
    recover.add_argument("out", metavar="OUT")
    recover.set_defaults(handler=_cmd_log_recover)

    replay = commands.add_parser(
        "replay",
        help="a flight log through the same pipeline (software in the loop)",
        description="Feed a log's raw MAVLink and frames, in log order, through the expert "
        "choice, detection and georeferencing of the service; publish on Zenoh, write a new "
        "log, and compare with another run.",
    )
    replay.add_argument("log", metavar="LOG.mcap")
    replay.add_argument("--speed", choices=["1", "2", "max"], default="max",
                        help="times real time, or as fast as it goes (default)")  # fmt: skip
    replay.add_argument("--out", metavar="NEW.mcap", help="write the replay as a new log")
    replay.add_argument("--publish", action="store_true", help="publish on Zenoh ([zenoh])")
    replay.add_argument("--config", metavar="F", help="TOML configuration (default: built-in)")
    replay.add_argument("--compare", metavar="OLD.mcap",
                        help="per-frame differences and agreement with the detections of "
                        "another log (the flight's own, or an earlier replay)")  # fmt: skip
    replay.add_argument("--json", action="store_true",
                        help="also print every detections message, one per line")  # fmt: skip
    replay.set_defaults(handler=_cmd_replay)
    return parser


def main(argv: Optional[Sequence[str]] = None, out: Optional[IO[str]] = None) -> int:
    """Run one command; returns the exit status (0, or 2 for a user error)."""
    args = build_parser().parse_args(argv)
    stream = sys.stdout if out is None else out
    try:
        status: int = args.handler(args, stream)
        return status
    except OnboardError as error:
        print(error, file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        # `onboard plan --sweep ... | head` closes the pipe early: not an error.
        return 0
    except KeyboardInterrupt:
        return 130
