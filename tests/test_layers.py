"""The layers stay apart: adapters own resources and never reach up into the service; the
commands are reached only through the CLI's registry; one module wires the service; no
import runs up a floor or closes a circle (tools/import_graph.py draws the floors); no
adapter holds decoding; imports sit at the tops of modules unless a comment says why one
is lazy, and the command line loads none of the service's heavy libraries."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path
from typing import Dict, List, Set

import pytest

from tests.helpers import ROOT
from tools import import_graph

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
    "onboard.importer",
    "onboard.engines",
    "onboard.bench",
    "onboard.logs",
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


def test_the_service_calls_the_frame_path_once() -> None:
    # Live or replayed, the frame takes the one call; only the timing differs.
    tree = ast.parse((PACKAGE / "service.py").read_text(encoding="utf-8"))
    calls = [
        node
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        if node.func.id == "process"
    ]
    assert len(calls) == 1


# -- the floors: no arrow up, no circle --------------------------------------------------


def test_the_graph_is_read_whole() -> None:
    arrows = import_graph.graph()
    assert set(arrows) == {import_graph.module_name(p) for p in modules(PACKAGE)}
    # Arrows from each kind of import: a module's top, a function's (lazy), TYPE_CHECKING.
    assert "onboard.adapters.detector" in arrows["onboard.pipeline"]
    assert "onboard.bench" in arrows["onboard.commands.bench"]
    assert "onboard.pipeline" in arrows["onboard.commands.plan"]
    assert "onboard.core.decode" in arrows["onboard.core.messages"]


def test_every_module_stands_on_a_floor_and_no_import_runs_up() -> None:
    arrows = import_graph.graph()
    assert import_graph.unplaced(arrows) == []
    assert import_graph.arrows_up(arrows) == []


def test_no_modules_import_each_other_even_round_about() -> None:
    assert import_graph.circles(import_graph.graph()) == []


def test_the_checks_see_what_they_forbid() -> None:
    made_up: Dict[str, Set[str]] = {
        "onboard.core.gsd": {"onboard.pipeline"},
        "onboard.pipeline": {"onboard.service"},
        "onboard.service": {"onboard.pipeline"},
    }
    assert import_graph.arrows_up(made_up) == [
        ("onboard.core.gsd", "onboard.pipeline"),
        ("onboard.pipeline", "onboard.service"),
    ]
    assert import_graph.circles(made_up) == [["onboard.pipeline", "onboard.service"]]
    assert import_graph.unplaced({"onboard.nowhere": set()}) == ["onboard.nowhere"]


# -- what lives where -----------------------------------------------------------------------


@pytest.mark.parametrize("path", modules(PACKAGE / "adapters"), ids=lambda p: p.name)
def test_no_adapter_holds_decoding(path: Path) -> None:
    # The runtime says what a model is (its signature) and runs it; what its outputs
    # mean is the core's.
    names = imports(path)
    decoding = {n for n in names if n.startswith("onboard.core.decode.")}
    assert decoding <= {"onboard.core.decode.ModelSignature"}, path.name
    assert not {n for n in names if n.startswith("onboard.core.boxes")}, path.name
    tree = ast.parse(path.read_text(encoding="utf-8"))
    defined = {
        node.name for node in ast.walk(tree) if isinstance(node, (ast.FunctionDef, ast.ClassDef))
    }
    assert not {d for d in defined if d.lstrip("_").startswith(("decode", "nms"))}, path.name


def test_the_latest_frame_slot_is_plumbing_not_an_adapter() -> None:
    assert not (PACKAGE / "adapters" / "frame_slot.py").exists()
    for path in modules(PACKAGE):
        assert not {n for n in imports(path) if n.startswith("onboard.adapters.frame_slot")}
    runtime = ast.parse((PACKAGE / "runtime.py").read_text(encoding="utf-8"))
    assert "LatestFrameSlot" in {n.name for n in runtime.body if isinstance(n, ast.ClassDef)}


def _lazy_groups(path: Path) -> List[List[ast.stmt]]:
    """The runs of consecutive import statements inside functions of a module."""
    groups: List[List[ast.stmt]] = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            continue
        for holder in ast.walk(node):
            for field in ("body", "orelse", "finalbody", "handlers"):
                statements = getattr(holder, field, None)
                if not isinstance(statements, list):
                    continue
                run: List[ast.stmt] = []
                for statement in statements:
                    if isinstance(statement, (ast.Import, ast.ImportFrom)):
                        run.append(statement)
                    elif run:
                        groups.append(run)
                        run = []
                if run:
                    groups.append(run)
    return groups


@pytest.mark.parametrize("path", modules(PACKAGE), ids=lambda p: p.relative_to(PACKAGE).as_posix())
def test_an_import_in_a_function_says_why_it_is_lazy(path: Path) -> None:
    lines = path.read_text(encoding="utf-8").splitlines()
    for group in _lazy_groups(path):
        first, last = group[0].lineno, group[-1].end_lineno or group[-1].lineno
        above = first - 2
        comments = []
        while above >= 0 and lines[above].strip().startswith("#"):
            comments.append(lines[above])
            above -= 1
        said = " ".join(comments + lines[first - 1 : last]).lower()
        assert "# lazy" in said, f"{path.relative_to(ROOT)}:{first}: an import in a function"


def test_the_command_line_loads_no_heavy_library() -> None:
    # Every command module is imported to build `onboard --help` (the registry): what
    # their runs need waits for them (onboard.commands).
    heavy = ("onnxruntime", "cv2", "zenoh", "scipy", "mcap", "pymavlink", "mavsdk", "pyulog")
    code = f"import sys, onboard.cli; print(' '.join(m for m in {heavy!r} if m in sys.modules))"
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=60
    )
    assert done.stdout.split() == []
