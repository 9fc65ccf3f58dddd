"""What the commands share: the parent parsers of repeated flags, loading the
configuration, checks of numbers given on the command line."""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
from pathlib import Path
from typing import IO, Optional, Sequence, Tuple

from onboard.config import Config, default_config, load_config
from onboard.core.gsd import reference_box_px
from onboard.errors import OnboardError
from onboard.settings import mavlink_connection, video_url


def config_flag(
    help_text: str = "TOML configuration (default: built-in)",
) -> argparse.ArgumentParser:
    """``--config F``."""
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument("--config", metavar="F", help=help_text)
    return parent


def json_flag(help_text: str = "print JSON instead of text") -> argparse.ArgumentParser:
    """``--json``."""
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument("--json", action="store_true", help=help_text)
    return parent


def duration_flag(
    default: Optional[float] = None, help_text: str = "stop after S seconds"
) -> argparse.ArgumentParser:
    """``--duration S``."""
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument("--duration", type=float, default=default, metavar="S", help=help_text)
    return parent


def video_out_flag() -> argparse.ArgumentParser:
    """``--video-out udp://HOST:PORT``."""
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument(
        "--video-out",
        metavar="URL",
        help="send the annotated video, H.264 over RTP, to udp://HOST:PORT (a ground "
        "station's video input: QGroundControl listens on port 5600); [video_out] sets "
        "the rest",
    )
    return parent


def radio_flag() -> argparse.ArgumentParser:
    """``--radio ENDPOINT``: the simulated autopilot's second MAVLink port."""
    parent = argparse.ArgumentParser(add_help=False)
    parent.add_argument(
        "--radio",
        metavar="ENDPOINT",
        help="the simulated autopilot's second MAVLink port, its telemetry radio, for MAVProxy "
        "or QGroundControl: udpout:HOST:PORT (sends to a ground station listening there), "
        "udpin:HOST:PORT, tcp:HOST:PORT or a serial device such as /dev/ttyUSB0,57600",
    )
    return parent


def radio_endpoint(command: str, endpoint: Optional[str]) -> Optional[str]:
    """``--radio ENDPOINT`` as given (None without it); a one-line error for an endpoint
    pymavlink cannot open."""
    if endpoint is not None:
        wrong = mavlink_connection(endpoint)
        if wrong is not None:
            raise OnboardError(f"onboard {command}: --radio {endpoint!r} {wrong}")
    return endpoint


def with_video_out(command: str, config: Config, url: Optional[str]) -> Config:
    """The configuration with ``--video-out URL`` on (unchanged without it); a one-line
    error for a URL the stream cannot be sent to."""
    if url is None:
        return config
    wrong = video_url(url)
    if wrong is not None:
        raise OnboardError(f"onboard {command}: --video-out {url!r} {wrong}")
    return dataclasses.replace(
        config, video_out=dataclasses.replace(config.video_out, enabled=True, url=url)
    )


def load(path: Optional[str]) -> Tuple[Config, str]:
    """The configuration and the name to show for it."""
    if path is None:
        return default_config(), "built-in defaults"
    return load_config(path), path


def positive(command: str, flag: str, value: Optional[float], unit: str = "s") -> None:
    """A one-line error unless ``value`` is unset or a finite number > 0."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise OnboardError(f"onboard {command}: {flag} must be > 0 {unit}, got {value:g}")


def above_zero_up_to(
    command: str, flag: str, value: Optional[float], most: float, unit: str, why: str = ""
) -> None:
    """A one-line error unless ``value`` is unset or a finite number in (0, ``most``]
    (``why`` names where the bound comes from)."""
    if value is not None and not (math.isfinite(value) and 0 < value <= most):
        bound = f" ({why})" if why else ""
        raise OnboardError(
            f"onboard {command}: {flag} must be within (0, {most:g}] {unit}{bound}, got {value:g}"
        )


def within(
    command: str,
    flag: str,
    value: Optional[float],
    low: float,
    high: float,
    unit: str,
    why: str = "",
) -> None:
    """A one-line error unless ``value`` is unset or a finite number in [``low``, ``high``]
    (``why`` names where the bounds come from)."""
    if value is not None and not (math.isfinite(value) and low <= value <= high):
        bound = "".join(f" {part}" for part in (unit, f"({why})" if why else "") if part)
        raise OnboardError(
            f"onboard {command}: {flag} must be within [{low:g}, {high:g}]{bound}, got {value:g}"
        )


def flight_times(command: str, seed: int, **flags: Optional[float]) -> None:
    """A one-line error unless each flight time (``start_at_s=...``: the flag's name) lies
    within the simulated survey of ``seed``."""
    from onboard.sim.world import Flight  # lazy: only the simulating commands need it

    flight_s = Flight(seed).duration_s
    for name, value in flags.items():
        flag = "--" + name.replace("_", "-")
        within(command, flag, value, 0.0, flight_s, "s", f"the survey of seed {seed}")


def new_output_file(command: str, flag: str, path: str) -> None:
    """A one-line error unless ``path`` can be created as a new file: never an existing
    file (a log already written is never overwritten, the input of the command least of
    all), and in a folder that exists and can be written."""
    target = Path(path)
    if target.exists() or target.is_symlink():
        raise OnboardError(f"onboard {command}: {flag} {path} exists; give a new file")
    folder = target.parent
    if not folder.is_dir():
        raise OnboardError(f"onboard {command}: {flag} {path}: no folder {folder}")
    try:  # the only test of "can be created" that holds for /proc, read-only mounts, quotas
        os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644))
        os.unlink(path)
    except OSError as error:
        raise OnboardError(
            f"onboard {command}: {flag} {path} cannot be created: {error.strerror}"
        ) from None


def print_lines(lines: Sequence[str], out: IO[str]) -> None:
    for line in lines:
        print(line, file=out, flush=True)


def wh(size: Sequence[int]) -> str:
    """A size as ``W × H``."""
    return f"{size[0]} × {size[1]}"


def reference_line(config: Config) -> str:
    """The reference object and the box it covers, as the plan and the check print it."""
    adaptive = config.adaptive
    length_px, width_px = reference_box_px(
        adaptive.reference_length_m, adaptive.reference_width_m, adaptive.reference_area_px2
    )
    return (
        f"{adaptive.reference_class} {adaptive.reference_length_m:g} × "
        f"{adaptive.reference_width_m:g} m covering {adaptive.reference_area_px2:g} px² "
        f"({length_px:.1f} × {width_px:.1f} px)"
    )
