"""Two output folders of one command compared: an uninterrupted run's and one that was killed and rerun
(:mod:`tests.reliability.kill_harness`).

Both runs write into the same folder path (the uninterrupted one is moved aside before the killed one starts), so
the paths recorded inside the artifacts are the same and :func:`differences` compares them as they are: tensors of
``torch.save`` files bit for bit, JSON, JSONL, CSV and Markdown as parsed values, anything else (TorchScript, ONNX,
datasets, figures) byte for byte, with the wall-clock values (timings, creation times) left out by name
(:data:`WALL_CLOCK_KEYS`, :data:`WALL_CLOCK_COLUMNS`) and what a command's :class:`Rules` leave out, each with its
reason.
"""

from __future__ import annotations

import csv
import io
import json
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from worldmodel.base.safe_load import load_weights_only

WALL_CLOCK_KEYS = re.compile(r"^(created|timings)$|(_time_s|_seconds|(^|_)wall_s)$")
"""Keys (JSON, JSONL, CSV columns, plain data in ``torch.save`` files) whose values are wall-clock readings: when a
file was made (``provenance.created``), how long an iteration, a run or the stages took (``policy/update_time_s``,
``counters.elapsed_seconds``, a comparison cell's ``wall_s`` and ``reach_wall_s``, the pipeline summary's
``timings``). Two uninterrupted runs differ in these and nowhere else."""
WALL_CLOCK_COLUMNS = re.compile(r"\bwall\b|\bseconds\b")
"""Headers of Markdown table columns that hold wall-clock readings (``total wall [s]``, the pipeline report's
``seconds`` per stage)."""
UNCOMPARED = (".lock",)
"""Files that are no artifact: the lock file of a run that holds the folder."""


@dataclass(frozen=True)
class Rules:
    """What :func:`differences` leaves out beside :data:`WALL_CLOCK_KEYS` and :data:`WALL_CLOCK_COLUMNS`, each entry
    with the reason why.

    Attributes:
        files: Patterns (``Path.match``, from the right: a name matches at any depth) of files compared by neither
            content nor presence, with the reason.
        lines: Regexes of Markdown lines left out (a creation time), with the reason.
        keys: Regexes of keys left out of JSON, JSONL, CSV and ``torch.save`` files, with the reason.
    """

    files: dict[str, str] = field(default_factory=dict)
    lines: dict[str, str] = field(default_factory=dict)
    keys: dict[str, str] = field(default_factory=dict)


def differences(reference: Path, folder: Path, rules: Rules) -> list[str]:
    """What differs between two output folders (module docstring), one line per difference; empty when they agree."""
    left, right = _files(reference, rules), _files(folder, rules)
    found = [f"only in the uninterrupted run: {name}" for name in sorted(left - right)]
    found += [f"only in the killed run: {name}" for name in sorted(right - left)]
    for name in sorted(left & right):
        found += [f"{name}: {line}" for line in _compare(reference / name, folder / name, rules)]
    return found


def _files(folder: Path, rules: Rules) -> set[str]:
    names = {str(path.relative_to(folder)) for path in folder.rglob("*") if path.is_file()}
    return {
        name
        for name in names
        if Path(name).name not in UNCOMPARED and not any(Path(name).match(glob) for glob in rules.files)
    }


def _compare(left: Path, right: Path, rules: Rules) -> list[str]:
    suffix = left.suffix
    if suffix == ".md":
        return _compare_values(*(_markdown(p.read_text(), rules) for p in (left, right)))
    if suffix in (".json", ".jsonl", ".csv") or (suffix == ".pt" and _is_pickle(left)):
        keys = re.compile("|".join([WALL_CLOCK_KEYS.pattern, *rules.keys]))
        return _compare_values(*(_without(_read(p), keys) for p in (left, right)))
    return [] if left.read_bytes() == right.read_bytes() else ["the bytes differ"]


def _read(path: Path) -> Any:
    """A JSON, JSONL (a list of rows), CSV (a list of rows) or ``torch.save`` file's content."""
    if path.suffix == ".json":
        return json.loads(path.read_text())
    if path.suffix == ".jsonl":
        return [json.loads(line) for line in path.read_text().splitlines()]
    if path.suffix == ".csv":
        return list(csv.DictReader(io.StringIO(path.read_text())))
    return load_weights_only(path, "artifact", "the command")


def _markdown(text: str, rules: Rules) -> list[str]:
    """The lines of a Markdown file without those of ``rules.lines``, table rows without their wall-clock columns
    (:data:`WALL_CLOCK_COLUMNS`, by the header of their table)."""
    kept: list[str] = []
    dropped: set[int] | None = None  # the columns dropped from the rows of the current table; None: not in one
    for line in text.splitlines():
        if any(re.search(pattern, line) for pattern in rules.lines):
            continue
        if not line.startswith("|"):
            kept.append(line)
            dropped = None
            continue
        cells = line.strip().strip("|").split("|")
        if dropped is None:  # the header row
            dropped = {i for i, cell in enumerate(cells) if WALL_CLOCK_COLUMNS.search(cell)}
        kept.append("|".join(cell for i, cell in enumerate(cells) if i not in dropped))
    return kept


def _is_pickle(path: Path) -> bool:
    """A ``torch.save`` file rather than a TorchScript archive (whose zip holds code/ and constants.pkl)."""
    with zipfile.ZipFile(path) as archive:
        return not any(name.endswith("constants.pkl") for name in archive.namelist())


def _without(value: Any, keys: re.Pattern[str]) -> Any:
    """``value`` (nested dicts and lists) without the entries whose key matches ``keys``."""
    if isinstance(value, dict):
        return {k: _without(v, keys) for k, v in value.items() if not keys.search(str(k))}
    if isinstance(value, list | tuple):
        return [_without(item, keys) for item in value]
    return value


def _compare_values(left: Any, right: Any, where: str = "") -> list[str]:
    """Where two nested values differ: tensors bit for bit (dtype and shape too), everything else by ``==``."""
    if isinstance(left, torch.Tensor) or isinstance(right, torch.Tensor):
        same = (
            isinstance(left, torch.Tensor)
            and isinstance(right, torch.Tensor)
            and left.dtype == right.dtype
            and left.shape == right.shape
            and torch.equal(_bits(left), _bits(right))
        )
        return [] if same else [f"{where or 'tensor'}: the tensors differ"]
    if isinstance(left, dict) and isinstance(right, dict):
        if left.keys() != right.keys():
            return [f"{where}: keys {sorted(map(str, left.keys() ^ right.keys()))} in one only"]
        return [line for key in left for line in _compare_values(left[key], right[key], f"{where}.{key}")]
    if isinstance(left, list) and isinstance(right, list):
        if len(left) != len(right):
            return [f"{where}: {len(left)} items against {len(right)}"]
        return [
            line
            for i, (a, b) in enumerate(zip(left, right, strict=True))
            for line in _compare_values(a, b, f"{where}[{i}]")
        ]
    return [] if _same(left, right) else [f"{where}: {_short(left)} against {_short(right)}"]


def _bits(tensor: torch.Tensor) -> torch.Tensor:
    """The tensor's bytes (NaN equals NaN of the same bits, -0.0 differs from 0.0)."""
    return tensor.detach().cpu().contiguous().reshape(-1).view(torch.uint8)


def _same(left: Any, right: Any) -> bool:
    if isinstance(left, float) and isinstance(right, float) and left != left and right != right:
        return True  # NaN written by both (an empty mean)
    return left == right


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) < 80 else text[:77] + "..."
