"""On-disk format of a trajectory dataset: the files, their metadata and the checks that read them back.

A dataset is one folder (paper, Sec. "Dataset")::

    meta.json             task, dims, state layout, aux fields, provenance (config, versions, seed); atomic
    index.json            {"format_version", "num_segments": S, "num_rows": N, "closed"}; atomic, source of truth
    segment_lengths.i64   (S,)   int64 little-endian, length L of each segment in storage order
    segment_end.u8        (S,)   uint8 :class:`EndReason` of each segment, only where ``meta.has_end_reasons``
    states.f32            (N, D) float32 little-endian, row-major
    actions.f32           (N, A) float32; the last row of every segment is zero padding
    terminated.u8         (N,)   uint8 0/1, only where ``meta.has_termination``
    contacts.f32          (N, C) float32, only where ``meta.contact_dim > 0``
    rewards.f32           (N,)   float32 simulator reward r_t of the step from row t; last row of a segment is 0;
                                 only where ``meta.has_rewards``

Format version 2 added the optional reward and end-reason columns; version-1 datasets (without them) open
unchanged, with ``has_rewards`` and ``has_end_reasons`` false.

Column files are raw binary appended in place; segment ``i`` occupies rows
``segment_starts[i] : segment_starts[i] + segment_lengths[i]`` with ``segment_starts = cumsum`` of the lengths.
:meth:`~worldmodel.data.writer.DatasetWriter.flush` fsyncs the columns and then atomically rewrites
``index.json``, so a collection stopped at any moment (even SIGKILL) leaves every flushed segment readable: bytes
past the committed rows are ignored on read and cut off when a writer reopens the folder with ``mode="append"``.
``closed`` is true only after a clean :meth:`~worldmodel.data.writer.DatasetWriter.close`; a closed dataset must
have exactly the committed bytes, which is how a wrong dim or dtype in ``meta.json`` (file size not a multiple of
the row size) is told apart from a crash tail.

The writer is :class:`~worldmodel.data.writer.DatasetWriter`, the reader
:class:`~worldmodel.data.dataset.TrajectoryDataset`.
"""

from __future__ import annotations

import dataclasses
import enum
import json
from pathlib import Path
from typing import Any

import numpy as np

from worldmodel.base.io import atomic_write_json

FORMAT_NAME = "worldmodel-trajectories"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
META_FILE = "meta.json"
INDEX_FILE = "index.json"
LENGTHS_FILE = "segment_lengths.i64"
END_REASONS_FILE = "segment_end.u8"


class DatasetError(ValueError):
    """A dataset on disk, or data given to the writer, is missing, damaged or not what was expected."""


class EndReason(enum.IntEnum):
    """Why a segment ends (``segment_end.u8``); 0 is not a reason (interchange formats use it for "continues")."""

    TERMINATED = 1
    """The last state is terminal (the task's termination)."""
    TIME_OUT = 2
    """The episode reached the simulator's time limit; the last state is not terminal."""
    SEGMENT_CAP = 3
    """The segment reached the collector's ``max_segment_length``; the episode goes on in a later segment."""
    COLLECTION_END = 4
    """The collection stopped while the episode was running."""


@dataclasses.dataclass(frozen=True)
class DatasetMeta:
    """What a dataset holds; stored as ``meta.json`` beside the column files."""

    task: str
    """Task name (``envs.make_task`` key), e.g. ``"ant"``."""
    state_dim: int
    """D, the width of a state row."""
    action_dim: int
    """A, the width of an action row."""
    layout: dict[str, tuple[int, int]]
    """Named slices of the state, name -> (start, stop); used to name dims in messages."""
    contact_dim: int = 0
    """C, the width of a contacts row; 0 when the task has none."""
    has_termination: bool = False
    """Whether a per-row termination flag is stored."""
    has_rewards: bool = False
    """Whether the simulator's per-step reward is stored (``rewards.f32``)."""
    has_end_reasons: bool = False
    """Whether each segment's :class:`EndReason` is stored (``segment_end.u8``)."""
    provenance: dict[str, Any] = dataclasses.field(default_factory=dict)
    """``worldmodel.base.io.provenance(...)``: config, seed, versions and time of the collection."""

    def __post_init__(self) -> None:
        kinds = {"task": str, "layout": dict, "provenance": dict}
        kinds.update(dict.fromkeys(("has_termination", "has_rewards", "has_end_reasons"), bool))
        for name, kind in kinds.items():
            if not isinstance(getattr(self, name), kind):
                raise DatasetError(f"field {name!r} should be {kind.__name__}, got {getattr(self, name)!r}")
        for name, low in (("state_dim", 1), ("action_dim", 1), ("contact_dim", 0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise DatasetError(f"field {name!r} should be an int >= {low}, got {value!r}")
        for name, span in self.layout.items():
            if not (isinstance(span, tuple) and len(span) == 2 and 0 <= span[0] < span[1] <= self.state_dim):
                raise DatasetError(
                    f"field 'layout' entry {name!r} = {span!r}: expected (start, stop) with 0 <= start < stop <= "
                    f"state_dim={self.state_dim}"
                )

    def state_dim_name(self, index: int) -> str:
        """Human name of state dim ``index`` via the layout, e.g. ``'contact_forces[3]'``, else ``'state[i]'``."""
        for name, (start, stop) in self.layout.items():
            if start <= index < stop:
                return f"{name}[{index - start}]"
        return f"state[{index}]"

    def structure(self) -> dict[str, Any]:
        """Everything but the provenance: what must agree for two writers to append to one dataset."""
        return {k: v for k, v in self.to_dict().items() if k != "provenance"}

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-safe data (layout slices become lists when written)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any, where: str) -> DatasetMeta:
        """Builds the meta from JSON data, naming ``where`` (the file) and the field on any mismatch."""
        if not isinstance(data, dict):
            raise DatasetError(f"{where}: expected a JSON object, got {type(data).__name__}")
        missing = [key for key in ("task", "state_dim", "action_dim", "layout") if key not in data]
        if missing:
            raise DatasetError(f"{where}: missing field(s) {missing}")
        names = {f.name for f in dataclasses.fields(cls)}
        fields = {key: value for key, value in data.items() if key in names}
        if isinstance(fields["layout"], dict):
            fields["layout"] = {k: tuple(v) if isinstance(v, list) else v for k, v in fields["layout"].items()}
        try:
            return cls(**fields)
        except DatasetError as error:
            raise DatasetError(f"{where}: {error}") from error


def row_columns(meta: DatasetMeta) -> dict[str, tuple[str, np.dtype, int]]:
    """Column name -> (file name, on-disk dtype, values per row; 0 for a scalar per row)."""
    columns = {
        "states": ("states.f32", np.dtype("<f4"), meta.state_dim),
        "actions": ("actions.f32", np.dtype("<f4"), meta.action_dim),
    }
    if meta.has_termination:
        columns["terminated"] = ("terminated.u8", np.dtype("u1"), 0)
    if meta.contact_dim:
        columns["contacts"] = ("contacts.f32", np.dtype("<f4"), meta.contact_dim)
    if meta.has_rewards:
        columns["rewards"] = ("rewards.f32", np.dtype("<f4"), 0)
    return columns


def segment_columns(meta: DatasetMeta) -> list[tuple[str, np.dtype]]:
    """(file name, dtype) of the per-segment columns, one scalar per segment."""
    columns = [(LENGTHS_FILE, np.dtype("<i8"))]
    if meta.has_end_reasons:
        columns.append((END_REASONS_FILE, np.dtype("u1")))
    return columns


def row_bytes(dtype: np.dtype, width: int) -> int:
    """Bytes of one row of ``width`` values of ``dtype`` (``width`` 0: one scalar per row)."""
    return dtype.itemsize * max(width, 1)


def _read_json(file: Path, what: str) -> Any:
    if not file.is_file():
        raise DatasetError(f"{file} is missing: a dataset folder needs {what}; is {file.parent} a dataset?")
    try:
        return json.loads(file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DatasetError(f"{file} is not valid JSON ({error}); the file is damaged") from error


def read_index(folder: Path) -> tuple[int, int, bool]:
    """(num_segments, num_rows, closed) committed in ``folder/index.json``, validated."""
    file = folder / INDEX_FILE
    index = _read_json(file, "index.json (segments and rows committed)")
    if not isinstance(index, dict):
        raise DatasetError(f"{file}: expected a JSON object, got {type(index).__name__}")
    for key in ("num_segments", "num_rows"):
        value = index.get(key)
        if type(value) is not int or value < 0:
            raise DatasetError(f"{file}: field {key!r} should be a non-negative integer, got {value!r}")
    if index.get("format_version") not in READABLE_VERSIONS:
        raise DatasetError(
            f"{file}: field 'format_version' is {index.get('format_version')!r}; this code reads "
            f"{list(READABLE_VERSIONS)}; upgrade mopo-wm to read it"
        )
    return index["num_segments"], index["num_rows"], bool(index.get("closed", False))


def write_index(folder: Path, num_segments: int, num_rows: int, closed: bool) -> None:
    """Atomically commits ``num_segments`` segments of ``num_rows`` rows in ``folder/index.json``."""
    index = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, "num_segments": num_segments}
    atomic_write_json(folder / INDEX_FILE, {**index, "num_rows": num_rows, "closed": closed})


def read_meta(folder: Path) -> DatasetMeta:
    """The validated :class:`DatasetMeta` of ``folder/meta.json``."""
    file = folder / META_FILE
    return DatasetMeta.from_dict(_read_json(file, "meta.json (task, dims, layout)"), str(file))


def check_size(file: Path, rows: int, dtype: np.dtype, width: int, closed: bool, what: str) -> None:
    """Raises unless ``file`` holds at least (exactly, when ``closed``) ``rows`` rows of ``width`` x ``dtype``."""
    if not file.is_file():
        raise DatasetError(f"{file} is missing: meta.json / index.json say the dataset has {what}")
    size, row = file.stat().st_size, row_bytes(dtype, width)
    expected = f"{rows} rows x {max(width, 1)} x {dtype.itemsize} bytes = {rows * row} bytes ({what})"
    if size < rows * row:
        raise DatasetError(
            f"{file} is truncated: {size} bytes, index.json commits {expected}; the file was cut after writing"
        )
    if closed and size != rows * row:
        if size % row:
            raise DatasetError(
                f"{file}: {size} bytes is not a multiple of the row size {row} bytes; expected {expected}. "
                "The dim or dtype in meta.json does not match the file"
            )
        raise DatasetError(
            f"{file} holds {size // row} rows but index.json commits {rows}: the columns disagree in length "
            f"(expected {expected})"
        )
