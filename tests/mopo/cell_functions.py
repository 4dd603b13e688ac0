"""Cell functions of the cell engine's tests (:mod:`mopo.experiments.cells`), in a module of the standard library alone
(and torch, which the engine imports anyway), so that the process of a cell of the processes backend starts fast."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import torch


def marker_cell(folder: str, mode: str, progress=None) -> dict:
    """A cell that writes ``<folder>/cell.json``; ``flaky`` fails on its first run (a marker file remembers the
    run across processes), ``broken`` on every run, ``needs:<name>`` unless the sibling folder ``<name>`` holds its
    ``cell.json`` already."""
    path = Path(folder)
    path.mkdir(parents=True, exist_ok=True)
    if mode == "broken":
        raise ValueError(f"{path.name} always fails")
    if mode == "flaky" and not (path / "tried").exists():
        (path / "tried").write_text("")
        raise RuntimeError(f"{path.name} fails on its first run")
    if mode.startswith("needs:") and not (path.parent / mode.removeprefix("needs:") / "cell.json").is_file():
        raise RuntimeError(f"{path.name} started before {mode.removeprefix('needs:')} finished")
    (path / "cell.json").write_text(json.dumps({"mode": mode}))
    return {"mode": mode}


def sleepy_cell(folder: str, seconds: float, progress=None) -> dict:
    """A resumable cell: reads back its ``cell.json``, else appends its PID to ``runs`` (one line per run), sends
    one progress update, sleeps ``seconds`` and writes ``cell.json``."""
    path = Path(folder)
    if (path / "cell.json").is_file():
        return json.loads((path / "cell.json").read_text())
    path.mkdir(parents=True, exist_ok=True)
    with (path / "runs").open("a") as runs:
        runs.write(f"{os.getpid()}\n")
    if progress is not None:
        progress({"status": "sleeping"})
    time.sleep(seconds)
    record = {"slept": seconds}
    (path / "cell.json").write_text(json.dumps(record))
    return record


class TwoPartError(Exception):
    """An error whose constructor takes more than its ``args``: pickling keeps ``args`` only, so it cannot be
    rebuilt on the other side of a pipe (as :class:`worldmodel.base.lock.FolderLockedError`)."""

    def __init__(self, message: str, code: int) -> None:
        super().__init__(message)
        self.code = code


def troubled_cell(folder: str, trouble: str, progress=None) -> dict:
    """``exits``: its process ends at once with exit code 3 on the first run (a marker file remembers it), then the
    cell succeeds; ``odd``: raises a :class:`TwoPartError`; ``plain``: raises a ValueError."""
    path = Path(folder)
    path.mkdir(parents=True, exist_ok=True)
    if trouble == "exits" and not (path / "tried").exists():
        (path / "tried").write_text("")
        os._exit(3)
    if trouble == "odd":
        raise TwoPartError("the lock is held", 7)
    if trouble == "plain":
        raise ValueError("a plain error")
    return {"trouble": trouble}


def threads_cell(progress=None) -> dict:
    """The torch threads and working directory the cell runs with."""
    return {"threads": torch.get_num_threads(), "cwd": os.getcwd()}
