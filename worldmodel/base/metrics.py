"""One metrics logger with pluggable writers (TensorBoard, JSONL); library code never prints.

Metric names live in namespaces (``world_model/``, ``imagination/``, ``policy/``, ``sim/``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Protocol


class MetricWriter(Protocol):
    """Receives one row of scalar metrics at a step."""

    def write(self, step: int, metrics: dict[str, float]) -> None: ...

    def close(self) -> None: ...


class JsonlWriter:
    """Appends one JSON object per step (``{"step": ..., **metrics}``) to a file, flushed every row."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = self.path.open("a")

    def write(self, step: int, metrics: dict[str, float]) -> None:
        row = {"step": step, **{k: (None if not math.isfinite(v) else v) for k, v in metrics.items()}}
        self._file.write(json.dumps(row) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class TensorBoardWriter:
    """Writes scalars as TensorBoard events under ``log_dir``."""

    def __init__(self, log_dir: str | Path) -> None:
        from torch.utils.tensorboard import SummaryWriter

        self._writer = SummaryWriter(log_dir=str(log_dir))

    def write(self, step: int, metrics: dict[str, float]) -> None:
        for key, value in metrics.items():
            self._writer.add_scalar(key, value, step)
        self._writer.flush()

    def close(self) -> None:
        self._writer.close()


class MetricLogger:
    """Fans one row of metrics out to every writer."""

    def __init__(self, writers: list[MetricWriter]) -> None:
        self.writers = writers

    @classmethod
    def to_folder(cls, folder: str | Path, tensorboard: bool = True, jsonl_name: str = "metrics.jsonl") -> MetricLogger:
        """The usual pair: ``folder/metrics.jsonl`` and TensorBoard events in ``folder``."""
        writers: list[MetricWriter] = [JsonlWriter(Path(folder) / jsonl_name)]
        if tensorboard:
            writers.append(TensorBoardWriter(folder))
        return cls(writers)

    def log(self, step: int, metrics: dict[str, Any]) -> None:
        """Writes scalar metrics; tensors and numpy scalars are converted with ``float``."""
        row = {key: float(value) for key, value in metrics.items()}
        for writer in self.writers:
            writer.write(step, row)

    def close(self) -> None:
        for writer in self.writers:
            writer.close()

    def __enter__(self) -> MetricLogger:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_jsonl(path: str | Path) -> list[dict[str, Any]]:
    """Reads a metrics JSONL file; a torn last line (interrupted write) is skipped."""
    rows = []
    for line in Path(path).read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows


def drop_rows_after(path: str | Path, step: int) -> None:
    """Rewrites a metrics JSONL (atomically) without the rows logged after ``step``; a resumed run recomputes
    them. Torn lines are dropped too."""
    from worldmodel.base.io import atomic_write_text

    path = Path(path)
    if not path.exists():
        return
    kept = [row for row in read_jsonl(path) if row.get("step", 0) <= step]
    atomic_write_text(path, "".join(json.dumps(row) + "\n" for row in kept))
