"""The documentation: the README is the front door, and every link in it and in docs/ leads
to a file of this repository (and a heading there, where it names one)."""

from __future__ import annotations

import re
from pathlib import Path
from typing import List, Set, Tuple

import pytest

from tests.helpers import ROOT

PAGES = sorted(
    [
        ROOT / "README.md",
        *(ROOT / "docs").glob("*.md"),
        ROOT / "deploy" / "README.md",
        ROOT / "systemd" / "README.md",
        ROOT / "onboard" / "models" / "README.md",
    ]
)
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^(```|~~~)")


def prose(page: Path) -> List[str]:
    """The page's lines outside code blocks."""
    lines, inside = [], False
    for line in page.read_text(encoding="utf-8").splitlines():
        if FENCE.match(line):
            inside = not inside
        elif not inside:
            lines.append(line)
    return lines


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to '-'."""
    text = heading.strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def anchors(page: Path) -> Set[str]:
    return {slug(line.lstrip("#")) for line in prose(page) if line.startswith("#")}


def links(page: Path) -> List[Tuple[str, str]]:
    """(target, anchor) of every relative link on the page."""
    found = []
    for line in prose(page):
        for target in LINK.findall(line):
            if re.match(r"^[a-z]+:", target):
                continue  # http(s), mailto: not files of the repository
            path, _, anchor = target.partition("#")
            found.append((path, anchor))
    return found


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_every_link_resolves_to_a_file_of_the_repository(page: Path) -> None:
    assert page.is_file()
    for path, anchor in links(page):
        target = (page.parent / path).resolve() if path else page
        assert target.exists(), f"{page.relative_to(ROOT)}: {path} does not exist"
        assert ROOT in target.parents or target == ROOT, f"{path} leaves the repository"
        if anchor and target.suffix == ".md":
            assert anchor in anchors(target), f"{page.relative_to(ROOT)}: no #{anchor} in {path}"


def test_the_docs_are_linked_from_the_readme() -> None:
    linked = {(ROOT / path).resolve() for path, _ in links(ROOT / "README.md")}
    for page in (ROOT / "docs").glob("*.md"):
        assert page.resolve() in linked, f"README.md does not link {page.name}"


def test_the_readme_is_a_front_door() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) < 250
    # The two commands of a fresh machine, in this order.
    first = text.index("python3 tools/dev.py onboard sim")
    assert first < text.index("python3 tools/dev.py check")


@pytest.mark.parametrize("page", PAGES, ids=lambda p: str(p.relative_to(ROOT)))
def test_no_page_names_a_path_of_the_machine_that_wrote_it(page: Path) -> None:
    text = page.read_text(encoding="utf-8")
    assert not re.search(r"(^|[\s`(\"'=])/(work|farm|root|home)/", text), page.name
