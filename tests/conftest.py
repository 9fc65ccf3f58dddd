"""Shared fixtures, and the Hypothesis profiles."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Callable, Iterator, Union

import pytest
from hypothesis import HealthCheck, settings

# First, before any test module imports cv2: the package sets OpenCV's decoding limit,
# which OpenCV reads once, when it loads (onboard/images.py).
import onboard  # noqa: F401
from tests.helpers import mcap_check_missing, mcap_library, second_reader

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


@pytest.fixture(scope="session", autouse=True)
def every_recording_reads_in_the_second_reader(
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[None]:
    """After the last test: every MCAP file the service wrote during the session (its
    Header names onboard-detector; the files tests forge with other writers are left out)
    goes through tools/mcap_check — Foxglove's own TypeScript reader and schemas — in
    strict log-time order, with 0 errors and 0 warnings. A file a test cut short (a
    SIGKILL, a truncation) is checked as far as it goes."""
    yield
    if mcap_check_missing() is not None and not os.environ.get("CI"):
        return  # outside `tools/dev.py check`, without Node.js: the per-test checks skip too
    base = tmp_path_factory.getbasetemp()
    ours = sorted(
        p for p in base.rglob("*.mcap") if (mcap_library(p) or "").startswith("onboard-detector")
    )
    bad = [r for r in second_reader(ours, allow_truncated=True) if r["errors"] or r["warnings"]]
    if bad:
        shown = "; ".join(
            f"{Path(r['file']).relative_to(base)}: {(r['errors'] + r['warnings'])[:3]}"
            for r in bad[:5]
        )
        pytest.fail(f"{len(bad)} of {len(ours)} recordings fail the second reader: {shown}")
