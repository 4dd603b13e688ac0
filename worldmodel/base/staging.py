"""Replace a set of outputs in a folder all at once: write them into a staging folder, then swap, crash-safe.

A command that owns some names in ``folder`` (``collect``: ``dataset``, ``behaviour.jsonl``, ``ppo_final.pt``,
``ppo``) writes its whole new output into ``folder/.staging`` and calls :func:`commit` when it is complete.
:func:`commit` first writes ``.staging/COMPLETE.json`` (the commit point, an atomic write listing the staged
names), then moves every old owned name into ``folder/.replaced``, every staged name into ``folder``, and deletes
``.replaced`` and ``.staging``. The caller holds the folder's :class:`~worldmodel.base.lock.FolderLock` throughout.

:func:`recover` runs under the lock before a new run stages anything, and from any crash leaves one complete copy:

=====================  ==============================================  =========================================
state                  on disk                                          recovery
=====================  ==============================================  =========================================
``old_only``           owned names (or none); no ``.staging``           nothing (a leftover ``.replaced`` of a
                                                                        finished swap is deleted)
``incomplete_staging`` ``.staging`` without ``COMPLETE.json``           delete ``.staging``: the run that wrote it
                                                                        died before it was complete; the old
                                                                        outputs were never touched
``staged_complete``    ``.staging`` with ``COMPLETE.json``, no          roll forward: the swap
                       ``.replaced``
``half_swapped``       ``COMPLETE.json`` and ``.replaced``; some names  roll forward: finish the moves, then
                       old in ``.replaced``, some new in ``folder``     clean up
=====================  ==============================================  =========================================

Rolling forward is idempotent: a name still in ``.staging`` has not been moved in, so whatever holds its place
in ``folder`` is old and goes to ``.replaced``; a name not staged is old wherever it is.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

from worldmodel.base.io import atomic_write_json

STAGING = ".staging"
REPLACED = ".replaced"
MARKER = "COMPLETE.json"
RecoveredState = Literal["old_only", "incomplete_staging", "staged_complete", "half_swapped"]


def staging_folder(folder: str | Path) -> Path:
    """Where a run writes its outputs before :func:`commit`."""
    return Path(folder) / STAGING


def recover(folder: str | Path, owned: Sequence[str]) -> RecoveredState:
    """Brings ``folder`` back to one complete set of outputs after a crash at any point (module docstring).

    Args:
        folder: The output folder (the caller holds its lock).
        owned: Names in ``folder`` the command owns.

    Returns:
        The state found (after recovery the folder is always in ``old_only`` without ``.staging``).
    """
    folder = Path(folder)
    staging, replaced = folder / STAGING, folder / REPLACED
    marker = staging / MARKER
    if marker.is_file():
        state: RecoveredState = "half_swapped" if replaced.exists() else "staged_complete"
        _swap(folder, owned, json.loads(marker.read_text())["items"])
        return state
    if staging.exists():
        shutil.rmtree(staging)
        return "incomplete_staging"
    if replaced.exists():
        shutil.rmtree(replaced)
    return "old_only"


def commit(folder: str | Path, owned: Sequence[str]) -> list[str]:
    """Marks ``.staging`` complete and swaps it in; returns the staged names that are now in ``folder``.

    Raises:
        ValueError: If ``.staging`` holds a name outside ``owned`` (it would be lost in the swap).
    """
    folder = Path(folder)
    staging = folder / STAGING
    names = sorted(p.name for p in staging.iterdir() if not p.name.startswith("."))
    strays = [name for name in names if name not in owned]
    if strays:
        raise ValueError(f"{staging}: {strays} are not among the outputs {list(owned)} that a swap moves")
    atomic_write_json(staging / MARKER, {"items": names})
    _swap(folder, owned, names)
    return names


def _swap(folder: Path, owned: Sequence[str], staged: Sequence[str]) -> None:
    staging, replaced = folder / STAGING, folder / REPLACED
    replaced.mkdir(exist_ok=True)
    for name in owned:
        waiting = name in staged and (staging / name).exists()
        if (waiting or name not in staged) and (folder / name).exists():
            os.replace(folder / name, replaced / name)
        if waiting:
            os.replace(staging / name, folder / name)
    shutil.rmtree(replaced)
    (staging / MARKER).unlink()
    shutil.rmtree(staging)
