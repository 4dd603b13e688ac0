"""Check that requirements/lock.txt pins every package installed in this environment.

A dependency added to pyproject.toml without refreshing the lock installs unpinned under `pip install -c`;
this finds it. torch and what it needs are left out: the lock leaves them to the user's torch.

Usage: python .ci/lock_covers.py requirements/lock.txt
"""

from __future__ import annotations

import re
import sys
from importlib.metadata import distribution, distributions
from pathlib import Path

from packaging.requirements import Requirement

IGNORED = {"mopo-wm", "pip", "setuptools", "wheel"}


def canonical(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def torch_closure() -> set[str]:
    """Names of torch and of every package it needs here, following installed metadata."""
    seen, todo = set(), ["torch"]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        for line in distribution(name).requires or []:
            requirement = Requirement(line)
            if requirement.marker is None or requirement.marker.evaluate({"extra": ""}):
                todo.append(canonical(requirement.name))
    return seen


def main(lock: str) -> int:
    pinned = {canonical(line.split("==")[0]) for line in Path(lock).read_text().splitlines() if "==" in line}
    installed = {canonical(d.metadata["Name"]) for d in distributions()}
    missing = sorted(installed - pinned - torch_closure() - IGNORED)
    if missing:
        print(f"{lock} lacks {missing}: refresh it as requirements/README.md says")
        return 1
    print(f"{lock} pins every installed package but torch and its dependencies")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
