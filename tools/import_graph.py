"""The package's import graph by floors: every module of ``onboard/`` on its floor, its
imports as arrows, and the two things the house does not allow — an arrow that runs up
(a module importing one on a floor above it) and a circle (modules importing each other,
directly or round about).

    python -m tools.import_graph            the floors, their modules and arrows; exit 1
                                            on an arrow up, a circle or an unplaced module
    python -m tools.import_graph --dot      the same as Graphviz (dot -Tpng ...)

The imports are read from the source (``ast``), every one of them: at a module's top,
inside functions (the lazy ones), and under ``if TYPE_CHECKING:``. An arrow is an import of
another module of the package (``from onboard.x import y`` is an arrow to ``onboard.x``,
or to ``onboard.x.y`` where that is a module). A package's ``__init__`` being imported
along with its modules is Python's doing, not an arrow. ``tests/test_layers.py`` holds
the package to no arrow up and no circle.
"""

from __future__ import annotations

import argparse
import ast
import fnmatch
import sys
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Set, Tuple

from tools import ROOT

PACKAGE = ROOT / "onboard"

#: The floors, bottom first: a module may import its own floor and those below. Each is
#: (name, the module patterns on it).
FLOORS: Tuple[Tuple[str, Tuple[str, ...]], ...] = (
    ("values", ("onboard.errors", "onboard.settings", "onboard.types", "onboard.version")),
    ("configuration's sections", ("onboard.sections",)),
    ("core: mathematics and decisions", ("onboard.core", "onboard.core.*")),
    (
        "configuration, files, images, model inputs, bundled models",
        (
            "onboard.config",
            "onboard.files",
            "onboard.images",
            "onboard.preprocess",
            "onboard.models",
        ),
    ),
    ("plumbing and the ports", ("onboard.runtime", "onboard.ports")),
    ("adapters: one resource each", ("onboard.adapters", "onboard.adapters.*")),
    (
        "the frame's path, logs, MAVLink out",
        ("onboard.pipeline", "onboard.logs", "onboard.mavlink_targets"),
    ),
    ("engines before take-off", ("onboard.engines",)),
    ("the service", ("onboard.service",)),
    (
        "the wiring, and what the commands print",
        (
            "onboard.app",
            "onboard.preflight",
            "onboard.service_view",
            "onboard.telemetry_view",
            "onboard.gcs",
        ),
    ),
    (
        "the sources: a log, the simulated world, an import, the bench",
        (
            "onboard.replay",
            "onboard.sim",
            "onboard.sim.*",
            "onboard.importer",
            "onboard.bench",
            "onboard.log_truth",
        ),
    ),
    ("the commands", ("onboard.commands", "onboard.commands.*")),
    ("the command line, the package's face", ("onboard.cli", "onboard.__main__", "onboard")),
)


def module_name(path: Path) -> str:
    """``onboard/core/gsd.py`` → ``onboard.core.gsd``; a package's ``__init__`` is the
    package."""
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def modules() -> Dict[str, Path]:
    """Every module of the package, by name."""
    return {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def _imported(node: ast.AST, importer: str, known: Set[str]) -> List[str]:
    """The package's modules one import statement names."""
    if isinstance(node, ast.Import):
        candidates = [alias.name for alias in node.names]
    elif isinstance(node, ast.ImportFrom):
        if node.level:  # relative: not used in this package, resolved all the same
            base = importer.split(".")[: -node.level]
            module = ".".join([*base, *([node.module] if node.module else [])])
        else:
            module = node.module or ""
        candidates = [f"{module}.{alias.name}" for alias in node.names]
        candidates = [c if c in known else module for c in candidates]
    else:
        return []
    found = []
    for name in candidates:
        # The longest prefix that is a module of the package (import a.b.c → a.b.c or a.b).
        while name and name not in known:
            name = name.rpartition(".")[0]
        if name and name != importer:
            found.append(name)
    return found


def graph() -> Dict[str, Set[str]]:
    """Each module of the package → the package's modules it imports."""
    known = modules()
    arrows: Dict[str, Set[str]] = {}
    for name, path in known.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        targets: Set[str] = set()
        for node in ast.walk(tree):
            targets.update(_imported(node, name, set(known)))
        arrows[name] = targets
    return arrows


def floor_of(module: str) -> Optional[int]:
    """The floor (0 at the bottom) of a module, None where no floor names it."""
    for index, (_, patterns) in enumerate(FLOORS):
        if any(fnmatch.fnmatchcase(module, pattern) for pattern in patterns):
            return index
    return None


def unplaced(arrows: Dict[str, Set[str]]) -> List[str]:
    """The modules no floor names."""
    return sorted(m for m in arrows if floor_of(m) is None)


def arrows_up(arrows: Dict[str, Set[str]]) -> List[Tuple[str, str]]:
    """(importer, imported) where the imported module is on a floor above the importer's."""
    up = []
    for source, targets in sorted(arrows.items()):
        low = floor_of(source)
        for target in sorted(targets):
            high = floor_of(target)
            if low is not None and high is not None and high > low:
                up.append((source, target))
    return up


def circles(arrows: Dict[str, Set[str]]) -> List[List[str]]:
    """The strongly connected components of more than one module (Tarjan's), each sorted:
    modules that import each other, directly or round about."""
    index: Dict[str, int] = {}
    low: Dict[str, int] = {}
    stack: List[str] = []
    on_stack: Set[str] = set()
    found: List[List[str]] = []

    def visit(node: str) -> None:
        index[node] = low[node] = len(index)
        stack.append(node)
        on_stack.add(node)
        for target in sorted(arrows.get(node, ())):
            if target not in index:
                visit(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    limit = sys.getrecursionlimit()
    sys.setrecursionlimit(max(limit, 10 * len(arrows) + 100))
    try:
        for node in sorted(arrows):
            if node not in index:
                visit(node)
    finally:
        sys.setrecursionlimit(limit)
    return sorted(found)


def report(arrows: Dict[str, Set[str]]) -> List[str]:
    """The floors from the top down, each module with the arrows it sends, then the
    verdicts."""
    lines = []
    for number in range(len(FLOORS) - 1, -1, -1):
        name, _ = FLOORS[number]
        members = sorted(m for m in arrows if floor_of(m) == number)
        count = f"{len(members)} module{'' if len(members) == 1 else 's'}"
        lines.append(f"floor {number:2d}  {name} ({count})")
        for module in members:
            targets = ", ".join(sorted(arrows[module])) or "-"
            lines.append(f"    {module} -> {targets}")
    up, rounds, loose = arrows_up(arrows), circles(arrows), unplaced(arrows)
    total = sum(len(t) for t in arrows.values())
    lines.append(f"{len(arrows)} modules, {total} arrows")
    lines.append(f"arrows up: {len(up)}" + "".join(f"\n    {a} -> {b}" for a, b in up))
    lines.append(f"circles: {len(rounds)}" + "".join(f"\n    {' <-> '.join(c)}" for c in rounds))
    lines.append(f"modules on no floor: {len(loose)}" + "".join(f"\n    {m}" for m in loose))
    return lines


def dot(arrows: Dict[str, Set[str]]) -> str:
    """The graph in Graphviz's language, one rank a floor."""
    out = ["digraph onboard {", "  rankdir=BT; node [shape=box, fontsize=10];"]
    for number, (name, _) in enumerate(FLOORS):
        members = sorted(m for m in arrows if floor_of(m) == number)
        quoted = " ".join(f'"{m}";' for m in members)
        out.append(f'  subgraph "cluster_{number}" {{ label="{number}: {name}"; {quoted} }}')
    for source, targets in sorted(arrows.items()):
        for target in sorted(targets):
            out.append(f'  "{source}" -> "{target}";')
    out.append("}")
    return "\n".join(out)


def main(argv: Optional[Sequence[str]] = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tools.import_graph", description=__doc__)
    parser.add_argument("--dot", action="store_true", help="print the graph as Graphviz")
    args = parser.parse_args(argv)
    arrows = graph()
    print(dot(arrows) if args.dot else "\n".join(report(arrows)))
    return 1 if arrows_up(arrows) or circles(arrows) or unplaced(arrows) else 0


if __name__ == "__main__":
    sys.exit(main())
