"""The documents cite files that exist: every repository path in backticks in README.md, DESIGN.md and
configs/README.md names a file or folder of this repository (as of the checkout the test runs in)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = ("README.md", "DESIGN.md", "configs/README.md")
PATH = re.compile(r"^[\w.\-]+(?:/[\w.\-]+)+/?$")
"""A path of at least two parts, without placeholders (``<robot>``), globs or options."""
SOURCE_SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".xml", ".tex", ".urdf", ".txt", ".sh", ".cfg"}
"""What a file of the repository is named (outputs such as ``report.md`` under ``runs/`` are not cited as files)."""
OUTPUTS = ("runs/",)
"""Where commands write: paths there are what a run makes, not files of the repository."""


def cited_paths(document: Path) -> list[str]:
    """The repository paths a document writes in backticks (the words of a backticked command included): two or
    more parts, and a source file's suffix or a folder of the repository as the first part. ``key=value`` words are
    option values (run folders, dataset ids), not citations."""
    top = {entry.name for entry in ROOT.iterdir()}
    paths = []
    for quoted in re.findall(r"`([^`\n]+)`", document.read_text()):
        for word in quoted.split():
            word = word.strip("(),;:'\"").split("::")[0]
            if "=" in word or not PATH.match(word) or word.startswith(OUTPUTS):
                continue
            if Path(word).suffix in SOURCE_SUFFIXES or word.split("/")[0] in top:
                paths.append(word)
    return sorted(set(paths))


@pytest.mark.parametrize("document", DOCUMENTS)
def test_every_cited_repository_path_exists(document: str) -> None:
    path = ROOT / document
    cited = cited_paths(path)
    assert cited, f"{document} cites no path: the pattern no longer matches how it cites files"
    # A path is relative to the repository root, or (configs/README.md) to the document's own folder.
    missing = [p for p in cited if not (ROOT / p).exists() and not (path.parent / p).exists()]
    assert not missing, f"{document} cites files that are not in the repository: {missing}"
