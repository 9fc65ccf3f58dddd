"""What the commands share: the parent parsers of repeated flags, loading the
configuration, checks of numbers given on the command line."""

from __future__ import annotations

import argparse
import math
from typing import IO, Optional, Sequence, Tuple

from onboard.config import Config, default_config, load_config
from onboard.core.gsd import reference_box_px
from onboard.errors import OnboardError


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


def load(path: Optional[str]) -> Tuple[Config, str]:
    """The configuration and the name to show for it."""
    if path is None:
        return default_config(), "built-in defaults"
    return load_config(path), path


def positive(command: str, flag: str, value: Optional[float], unit: str = "s") -> None:
    """A one-line error unless ``value`` is unset or a finite number > 0."""
    if value is not None and not (math.isfinite(value) and value > 0):
        raise OnboardError(f"onboard {command}: {flag} must be > 0 {unit}, got {value:g}")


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
