"""The project's tools, a package: run each as ``python -m tools.NAME`` from the checkout
(``python3 tools/dev.py tool NAME`` does that from .venv)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

ROOT = Path(__file__).resolve().parent.parent


def recorded_command(module: str, argv: Sequence[str]) -> str:
    """``python -m MODULE ARGS`` as a record to keep (a model's metadata, a results page):
    absolute paths made relative to the checkout, so that the record names no path of the
    machine that wrote it."""

    def portable(arg: str) -> str:
        flag, equals, value = arg.partition("=")
        if equals and os.path.isabs(value):
            return f"{flag}={os.path.relpath(value, ROOT)}"
        return os.path.relpath(arg, ROOT) if os.path.isabs(arg) else arg

    return " ".join([f"python -m {module}", *(portable(a) for a in argv)])
