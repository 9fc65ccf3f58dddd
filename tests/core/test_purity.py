"""The core stays pure: numpy and side-effect-free standard modules only."""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Set

import pytest

from tests.helpers import ROOT

CORE = ROOT / "onboard" / "core"

# No sockets, files, clocks, processes or asyncio: time is an argument here.
ALLOWED_MODULES = {
    "__future__",
    "dataclasses",
    "math",
    "typing",
    "enum",
    "functools",
    "itertools",
    "collections",
    "bisect",
    # A photo's EXIF and XMP parsed from its bytes (onboard.core.photo_meta): no I/O.
    "re",
    "struct",
    # Ultralytics' class names, a Python dict literal (ast.literal_eval runs no code): no I/O.
    "ast",
    # Did-you-mean for class names: string matching, no I/O.
    "difflib",
    # Bytes to text for JSON (the flight log's images): no I/O.
    "base64",
    # JSON text of a map layer (foxglove.GeoJSON), and XML escaping (CoT): no I/O.
    "json",
    "xml.sax.saxutils",
    # A given UTC time as ISO 8601 (CoT); reading the clock is the adapter's.
    "datetime",
    # MAVLink 2 signatures checked from the frame's bytes (onboard.core.signing): no I/O.
    "hashlib",
    "hmac",
    "numpy",
    "numpy.typing",
    "onboard.types",
    # The configuration's declarations (frozen dataclasses; onboard.settings' checks): no I/O.
    "onboard.sections",
    # The one-line error type (a class): what a model that cannot be understood raises.
    "onboard.errors",
}
FORBIDDEN_CALLS = {"open", "print", "input", "exec", "eval"}


def imported_modules(path: Path) -> Set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: Set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def called_names(path: Path) -> Set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {
        node.func.id
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
    }


CORE_FILES = sorted(CORE.glob("*.py"))


@pytest.mark.parametrize("path", CORE_FILES, ids=lambda p: p.name)
def test_core_modules_import_nothing_with_side_effects(path: Path) -> None:
    foreign = {
        name
        for name in imported_modules(path)
        if name not in ALLOWED_MODULES and not name.startswith("onboard.core")
    }
    assert not foreign, f"{path.name} imports {sorted(foreign)}"


@pytest.mark.parametrize("path", CORE_FILES, ids=lambda p: p.name)
def test_core_modules_do_no_io(path: Path) -> None:
    assert not called_names(path) & FORBIDDEN_CALLS


def test_the_check_sees_the_core() -> None:
    assert {p.name for p in CORE_FILES} >= {"gsd.py", "resize.py", "messages.py"}
