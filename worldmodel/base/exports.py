"""Public names of a package, imported on first use (PEP 562), so that ``import mopo`` stays cheap and ``from mopo
import ImaginationEnv`` still works: each package's ``__init__`` maps its public names to the modules that define
them and takes :func:`lazy_exports`' ``__getattr__``."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def lazy_exports(package: str, namespace: dict[str, Any], exports: dict[str, str]) -> Callable[[str], Any]:
    """A module ``__getattr__`` for ``package`` that imports ``name`` from ``exports[name]`` on first access and keeps
    it in ``namespace`` (the package's globals), so later accesses cost nothing."""

    def __getattr__(name: str) -> Any:
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(exports[name]), name)
        namespace[name] = value
        return value

    return __getattr__
