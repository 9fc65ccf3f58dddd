"""Helpers for the tests: the real `onboard` command, run as a user runs it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Optional

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE_CONFIG = ROOT / "deploy" / "onboard.example.toml"


def run_onboard(*args: str, cwd: Optional[Path] = None) -> subprocess.CompletedProcess:
    """Run ``python -m onboard ARGS`` in a subprocess, from this interpreter."""
    return subprocess.run(
        [sys.executable, "-m", "onboard", *args],
        capture_output=True,
        text=True,
        cwd=str(cwd or ROOT),
        timeout=120,
        check=False,
    )


def assert_one_line_error(done: subprocess.CompletedProcess, *fragments: str) -> str:
    """Exit status 2, nothing on stdout, one line on stderr holding every fragment."""
    assert done.returncode == 2, (done.returncode, done.stdout, done.stderr)
    assert done.stdout == ""
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    assert "Traceback" not in done.stderr
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]
