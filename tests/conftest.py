"""Shared fixtures, and the Hypothesis profiles."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Union

import pytest
from hypothesis import HealthCheck, settings

# First, before any test module imports cv2: the package sets OpenCV's decoding limit,
# which OpenCV reads once, when it loads (onboard/images.py).
import onboard  # noqa: F401

# CI runs a fixed, derandomised set of examples so that a red build can be
# reproduced; locally Hypothesis explores anew each run.
settings.register_profile(
    "ci",
    derandomize=True,
    max_examples=300,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", max_examples=200, deadline=None)
# A long hunt before a release: HYPOTHESIS_PROFILE=thorough.
settings.register_profile("thorough", max_examples=5000, deadline=None)
_default_profile = "ci" if os.environ.get("CI") else "dev"
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or _default_profile)

WriteToml = Callable[..., Path]


@pytest.fixture
def write_toml(tmp_path: Path) -> WriteToml:
    """Write a TOML text (or raw bytes) to a file in a fresh folder; returns its path."""

    def write(text: Union[str, bytes], name: str = "onboard.toml") -> Path:
        path = tmp_path / name
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8")
        return path

    return write
