"""The layers stay apart: adapters own resources and never reach up into the service; the
commands are reached only through the CLI's registry; one module wires the service."""

from __future__ import annotations

import ast
from pathlib import Path
from typing import List, Set

import pytest

from tests.helpers import ROOT

PACKAGE = ROOT / "onboard"
#: What an adapter may not import: the layers above it.
ABOVE_ADAPTERS = (
    "onboard.service",
    "onboard.app",
    "onboard.pipeline",
    "onboard.commands",
    "onboard.cli",
    "onboard.replay",
    "onboard.sim",
)


def imports(path: Path) -> Set[str]:
    names: Set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return names


def modules(folder: Path) -> List[Path]:
    return sorted(p for p in folder.rglob("*.py"))


@pytest.mark.parametrize("path", modules(PACKAGE / "adapters"), ids=lambda p: p.name)
def test_adapters_never_import_the_layers_above(path: Path) -> None:
    above = {n for n in imports(path) if n.startswith(ABOVE_ADAPTERS)}
    assert not above, f"{path.name} imports {sorted(above)}"


def test_only_the_cli_imports_the_commands() -> None:
    for path in modules(PACKAGE):
        if path.parent.name == "commands" or path.name == "cli.py":
            continue
        found = {n for n in imports(path) if n.startswith("onboard.commands")}
        assert not found, f"{path.relative_to(ROOT)} imports {sorted(found)}"


def test_one_module_builds_the_service() -> None:
    builders = [
        path.relative_to(ROOT).as_posix()
        for path in modules(PACKAGE)
        if path.name != "service.py" and "Service(" in path.read_text(encoding="utf-8")
    ]
    assert builders == ["onboard/app.py"]


def test_the_frame_path_is_called_only_by_the_service() -> None:
    callers = [
        path.relative_to(ROOT).as_posix()
        for path in modules(PACKAGE)
        if path.name != "pipeline.py"
        and "process(" in path.read_text(encoding="utf-8")
        and "onboard.pipeline" in " ".join(imports(path))
    ]
    assert callers == ["onboard/service.py"]
