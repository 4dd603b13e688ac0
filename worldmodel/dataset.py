"""Trajectory dataset on disk: segments of (state, action[, termination, contacts, reward]), appendable, memory-mapped.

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
:meth:`DatasetWriter.flush` fsyncs the columns and then atomically rewrites ``index.json``, so a collection
stopped at any moment (even SIGKILL) leaves every flushed segment readable: bytes past the committed rows are
ignored on read and cut off when a writer reopens the folder with ``mode="append"``. ``closed`` is true only
after a clean :meth:`DatasetWriter.close`; a closed dataset must have exactly the committed bytes, which is how
a wrong dim or dtype in ``meta.json`` (file size not a multiple of the row size) is told apart from a crash tail.

One writer at a time per dataset: a :class:`~worldmodel.lock.FolderLock` on ``.<name>.lock`` beside the folder,
taken before anything on disk is touched. An ``"overwrite"`` writes ``.<name>.partial`` and swaps it in with two
renames (old -> ``.<name>.replaced``, partial -> name); the next writer finishes a swap cut short between them.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import os
import shutil
from pathlib import Path
from typing import Any, Literal

import numpy as np

from worldmodel.io import atomic_write_json
from worldmodel.lock import FolderLock, FolderLockedError

FORMAT_NAME = "worldmodel-trajectories"
FORMAT_VERSION = 2
READABLE_VERSIONS = (1, 2)
META_FILE = "meta.json"
INDEX_FILE = "index.json"
LENGTHS_FILE = "segment_lengths.i64"
END_REASONS_FILE = "segment_end.u8"
_LEGACY_LOCK_FILE = ".writer.lock"  # written inside the folder by format-1 writers; ignored
_SCAN_BYTES = 64 * 2**20
WriteMode = Literal["new", "append", "overwrite"]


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
    """``worldmodel.io.provenance(...)``: config, seed, versions and time of the collection."""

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


def _columns(meta: DatasetMeta) -> dict[str, tuple[str, np.dtype, int]]:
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


def _segment_columns(meta: DatasetMeta) -> list[tuple[str, np.dtype]]:
    """(file name, dtype) of the per-segment columns, one scalar per segment."""
    columns = [(LENGTHS_FILE, np.dtype("<i8"))]
    if meta.has_end_reasons:
        columns.append((END_REASONS_FILE, np.dtype("u1")))
    return columns


def _row_bytes(dtype: np.dtype, width: int) -> int:
    return dtype.itemsize * max(width, 1)


def _read_json(file: Path, what: str) -> Any:
    if not file.is_file():
        raise DatasetError(f"{file} is missing: a dataset folder needs {what}; is {file.parent} a dataset?")
    try:
        return json.loads(file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise DatasetError(f"{file} is not valid JSON ({error}); the file is damaged") from error


def _read_index(folder: Path) -> tuple[int, int, bool]:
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


def _write_index(folder: Path, num_segments: int, num_rows: int, closed: bool) -> None:
    index = {"format": FORMAT_NAME, "format_version": FORMAT_VERSION, "num_segments": num_segments}
    atomic_write_json(folder / INDEX_FILE, {**index, "num_rows": num_rows, "closed": closed})


def _read_meta(folder: Path) -> DatasetMeta:
    file = folder / META_FILE
    return DatasetMeta.from_dict(_read_json(file, "meta.json (task, dims, layout)"), str(file))


def _check_size(file: Path, rows: int, dtype: np.dtype, width: int, closed: bool, what: str) -> None:
    """Raises unless ``file`` holds at least (exactly, when ``closed``) ``rows`` rows of ``width`` x ``dtype``."""
    if not file.is_file():
        raise DatasetError(f"{file} is missing: meta.json / index.json say the dataset has {what}")
    size, row = file.stat().st_size, _row_bytes(dtype, width)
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


def windows_per_segment(segment_lengths: np.ndarray, window: int, stride: int) -> np.ndarray:
    """Number of windows of ``window`` rows at starts 0, stride, 2*stride, ... with start + window <= L.

    Args:
        segment_lengths: (S,) int segment lengths L.

    Returns:
        (S,) int64 counts; 0 for segments shorter than ``window``.
    """
    lengths = np.asarray(segment_lengths, dtype=np.int64)
    return np.where(lengths >= window, (lengths - window) // stride + 1, 0).astype(np.int64)


class DatasetWriter:
    """Appends segments to a dataset folder; a context manager. See the module docstring for the format.

    Modes (``mode``; ``overwrite=True`` is shorthand for ``mode="overwrite"``):

    - ``"new"``: the folder must not exist or be empty; refuses an existing dataset.
    - ``"append"``: adds segments to an existing dataset whose meta (all but provenance) equals ``meta``;
      uncommitted bytes of an interrupted writer are cut off first; the new provenance is added to
      ``meta.json`` under ``provenance["appends"]``. A missing or empty folder is created as with ``"new"``.
    - ``"overwrite"``: writes into a sibling staging folder ``.<name>.partial`` and replaces ``path`` with it
      only on a clean :meth:`close`; until then (and if the writer fails) the old dataset stays untouched.

    One writer at a time per folder (a :class:`~worldmodel.lock.FolderLock` beside it, released when the process
    dies), taken before anything is cleared; a swap cut short by a crash is finished first (:meth:`_recover_swap`).

    Args:
        path: Dataset folder.
        meta: What the segments hold.
        overwrite: Same as ``mode="overwrite"``.
        mode: See above; default ``"overwrite"`` if ``overwrite`` else ``"new"``.
        flush_every: Flush after this many appended segments (1: every segment is committed when
            :meth:`append_segment` returns); 0: only on explicit :meth:`flush` / :meth:`close`.

    Raises:
        DatasetError: On a bad mode, a folder in the way, a dataset that differs from ``meta`` (append), or a
            folder already open in another writer (the message names its PID).
    """

    def __init__(
        self,
        path: str | Path,
        meta: DatasetMeta,
        overwrite: bool = False,
        *,
        mode: WriteMode | None = None,
        flush_every: int = 1,
    ) -> None:
        if mode is None:
            mode = "overwrite" if overwrite else "new"
        if mode not in ("new", "append", "overwrite") or (overwrite and mode != "overwrite"):
            raise DatasetError(f"DatasetWriter: mode must be 'new', 'append' or 'overwrite' (got {mode!r})")
        if flush_every < 0:
            raise DatasetError(f"DatasetWriter: flush_every must be >= 0, got {flush_every}")
        self.path = Path(path)
        self.meta = meta
        self.mode: WriteMode = mode
        self.flush_every = flush_every
        self.staging = self.path.parent / f".{self.path.name}.partial"
        self.replaced = self.path.parent / f".{self.path.name}.replaced"
        self.folder = self.staging if mode == "overwrite" else self.path
        if self.path.exists() and not self.path.is_dir():
            raise DatasetError(f"{self.path} exists and is not a folder; a dataset is a folder")
        self._lock = FolderLock(self.path.parent, "DatasetWriter", name=f".{self.path.name}.lock")
        try:
            self._lock.acquire()
        except FolderLockedError as error:
            holder = f"process {error.pid}" if error.pid is not None else "another process"
            raise DatasetError(
                f"{self.path} is open in another DatasetWriter ({holder}); close that one first"
            ) from None
        try:
            self._open()
        except BaseException:
            self._lock.release()
            raise

    def _open(self) -> None:
        self._recover_swap()
        occupied = self.path.is_dir() and any(p.name != _LEGACY_LOCK_FILE for p in self.path.iterdir())
        if self.mode == "overwrite" and occupied and not (self.path / META_FILE).is_file():
            raise DatasetError(f"{self.path} holds files but is not a dataset (no {META_FILE}); refusing to replace it")
        if self.mode == "overwrite" and self.staging.exists():
            if not (self.staging / META_FILE).is_file() and any(self.staging.iterdir()):
                raise DatasetError(f"{self.staging} is in the way of the staging folder and is not a dataset")
            shutil.rmtree(self.staging)  # an unfinished overwrite (_recover_swap committed a finished one)
        existing = self.folder.is_dir() and any(p.name != _LEGACY_LOCK_FILE for p in self.folder.iterdir())
        if existing and self.mode == "new":
            raise DatasetError(
                f"{self.path} already holds files; refusing to write a new dataset there. Pass mode='append' to "
                "add segments, overwrite=True to replace it, or choose another path"
            )
        self.folder.mkdir(parents=True, exist_ok=True)
        self._columns = _columns(self.meta)
        self._segment_columns = _segment_columns(self.meta)
        if existing:
            self.num_segments, self.num_rows = self._prepare_append()
        else:
            atomic_write_json(self.folder / META_FILE, {"format": FORMAT_NAME, **self.meta.to_dict()})
            self.num_segments, self.num_rows = 0, 0
            for file_name in [spec[0] for spec in self._columns.values()] + [f for f, _ in self._segment_columns]:
                (self.folder / file_name).write_bytes(b"")
        _write_index(self.folder, self.num_segments, self.num_rows, closed=False)
        self._files = {name: (self.folder / spec[0]).open("ab") for name, spec in self._columns.items()}
        self._per_segment = {file_name: (self.folder / file_name).open("ab") for file_name, _ in self._segment_columns}
        self._since_flush = 0
        self._broken = False
        self._closed = False

    def _recover_swap(self) -> None:
        """Finishes an overwrite swap that a crash cut short, so that neither copy is lost.

        States, after ``close`` marked the staging folder closed (renames: path -> replaced, staging -> path):
        ``replaced`` and ``staging`` without ``path``: between the renames, do the second;
        ``replaced`` beside ``path``: both renames done, remove ``replaced``;
        a closed ``staging`` beside ``path``: closed but not swapped, swap it in (it is the newer copy).
        """
        if self.replaced.exists() and not self.path.exists():
            if self.staging.is_dir() and _is_closed(self.staging):
                os.replace(self.staging, self.path)
            else:  # not a state the writer leaves; keep the old copy
                os.replace(self.replaced, self.path)
        if self.staging.is_dir() and _is_closed(self.staging):
            if self.path.exists():
                os.replace(self.path, self.replaced)
            os.replace(self.staging, self.path)
        if self.replaced.exists() and self.path.exists():
            shutil.rmtree(self.replaced)

    def _prepare_append(self) -> tuple[int, int]:
        """Checks the existing dataset against ``meta``, cuts uncommitted tails; returns (segments, rows)."""
        old = _read_meta(self.folder)
        if old.structure() != self.meta.structure():
            diff = sorted(k for k, v in old.structure().items() if self.meta.structure()[k] != v)
            raise DatasetError(
                f"{self.folder / META_FILE}: cannot append, the existing dataset differs in {diff} "
                f"(existing {[old.structure()[k] for k in diff]}, new {[self.meta.structure()[k] for k in diff]})"
            )
        num_segments, num_rows, _ = _read_index(self.folder)
        specs = [(*spec, num_rows) for spec in self._columns.values()]
        specs += [(file_name, dtype, 0, num_segments) for file_name, dtype in self._segment_columns]
        for file_name, dtype, width, rows in specs:
            file = self.folder / file_name
            _check_size(file, rows, dtype, width, closed=False, what=f"{rows} committed rows")
            os.truncate(file, rows * _row_bytes(dtype, width))
        provenance = {**old.provenance, "appends": [*old.provenance.get("appends", []), self.meta.provenance]}
        meta = {"format": FORMAT_NAME, **old.to_dict(), "provenance": provenance}
        atomic_write_json(self.folder / META_FILE, meta)
        return num_segments, num_rows

    def append_segment(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        terminated: np.ndarray | None = None,
        contacts: np.ndarray | None = None,
        rewards: np.ndarray | None = None,
        end_reason: EndReason | int | None = None,
    ) -> None:
        """Validates and appends one segment of L >= 2 rows (committed per ``flush_every``).

        Args:
            states: (L, D) float, finite.
            actions: (L, A) float, finite; the last row is stored as zeros (no successor state).
            terminated: (L,) bool, required iff ``meta.has_termination``; only the last row may be True.
            contacts: (L, C) float, finite, required iff ``meta.contact_dim > 0``.
            rewards: (L,) float, finite, required iff ``meta.has_rewards``; ``rewards[t]`` is the reward of the
                step from row t to t + 1; the last entry is stored as 0.
            end_reason: Why the segment ends, required iff ``meta.has_end_reasons``; ``TERMINATED`` exactly when
                ``terminated[-1]`` where termination flags are stored.

        Raises:
            DatasetError: On a wrong shape, a non-finite value, a missing or unexpected aux field.
        """
        if self._closed or self._broken:
            raise DatasetError(f"{self.path}: the writer is {'closed' if self._closed else 'broken by a failed write'}")
        meta = self.meta
        states = _float_rows("states", states, None, meta.state_dim, "state_dim")
        length = states.shape[0]
        if length < 2:
            raise DatasetError(f"append_segment: a segment needs at least 2 rows (one transition), got {length}")
        actions = _float_rows("actions", actions, length, meta.action_dim, "action_dim").copy()
        actions[-1] = 0.0
        rows = {"states": states, "actions": actions}
        for name, value, wanted in (
            ("terminated", terminated, meta.has_termination),
            ("contacts", contacts, meta.contact_dim > 0),
            ("rewards", rewards, meta.has_rewards),
            ("end_reason", end_reason, meta.has_end_reasons),
        ):
            if wanted and value is None:
                raise DatasetError(f"append_segment: {name} is required, meta.json of {self.path} says the task has it")
            if not wanted and value is not None:
                raise DatasetError(f"append_segment: {name} was given but the dataset meta does not declare it")
        if terminated is not None:
            flags = np.asarray(terminated)
            if flags.shape != (length,) or not np.isin(flags, (0, 1)).all():
                raise DatasetError(
                    f"append_segment: terminated should be ({length},) bool, got {flags.shape} {flags.dtype}"
                )
            if flags[:-1].any():
                raise DatasetError(f"append_segment: terminated is True at row {int(np.argmax(flags))} before the last")
            rows["terminated"] = flags.astype(np.uint8)
        if contacts is not None:
            rows["contacts"] = _float_rows("contacts", contacts, length, meta.contact_dim, "contact_dim")
        if rewards is not None:
            if np.shape(rewards) != (length,):
                raise DatasetError(f"append_segment: rewards should have shape ({length},), got {np.shape(rewards)}")
            column = _float_rows("rewards", np.reshape(rewards, (length, 1)), length, 1, "rewards")
            rows["rewards"] = column[:, 0].copy()
            rows["rewards"][-1] = 0.0
        per_segment = {LENGTHS_FILE: length}
        if end_reason is not None:
            per_segment[END_REASONS_FILE] = _check_end_reason(end_reason, terminated)
        try:
            for name, file in self._files.items():
                file.write(np.ascontiguousarray(rows[name], dtype=self._columns[name][1]).tobytes())
            for file_name, dtype in self._segment_columns:
                self._per_segment[file_name].write(np.asarray([per_segment[file_name]], dtype=dtype).tobytes())
        except BaseException:  # a partial segment may be on disk: only a reopen (mode="append") cuts it off
            self._broken = True
            raise
        self.num_segments += 1
        self.num_rows += length
        self._since_flush += 1
        if self.flush_every and self._since_flush >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        """Makes every appended segment durable and readable: fsync the columns, then rewrite the index."""
        self._commit(closed=False)

    def _commit(self, closed: bool) -> None:
        for file in [*self._files.values(), *self._per_segment.values()]:
            file.flush()
            os.fsync(file.fileno())
        _write_index(self.folder, self.num_segments, self.num_rows, closed=closed)
        self._since_flush = 0

    def close(self) -> None:
        """Flushes, marks the dataset closed and, in ``"overwrite"`` mode, moves it into place. Idempotent."""
        self._finish(clean=True)

    def _finish(self, clean: bool) -> None:
        if self._closed:
            return
        try:
            if not self._broken:
                self._commit(closed=clean)
            for file in [*self._files.values(), *self._per_segment.values()]:
                file.close()
            if clean and self.mode == "overwrite":
                self._recover_swap()  # the staging folder is closed now: this is the swap
        finally:
            self._closed = True
            self._lock.release()

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, traceback: Any) -> None:
        """On an exception the completed segments are committed, the dataset is not marked closed, and an
        ``"overwrite"`` leaves the old dataset in place (the new one stays in the staging folder)."""
        self._finish(clean=exc_type is None)


def _is_closed(folder: Path) -> bool:
    """Whether ``folder`` holds a cleanly closed dataset index (False for a missing or damaged one)."""
    try:
        return _read_index(folder)[2]
    except DatasetError:
        return False


def _check_end_reason(end_reason: EndReason | int, terminated: np.ndarray | None) -> int:
    valid = {int(reason) for reason in EndReason}
    if isinstance(end_reason, bool) or not isinstance(end_reason, int | np.integer) or int(end_reason) not in valid:
        raise DatasetError(f"append_segment: end_reason should be an EndReason {sorted(valid)}, got {end_reason!r}")
    if terminated is not None and bool(np.asarray(terminated)[-1]) != (end_reason == EndReason.TERMINATED):
        raise DatasetError(
            f"append_segment: end_reason {EndReason(end_reason).name} disagrees with terminated[-1]="
            f"{bool(np.asarray(terminated)[-1])}; a segment ends TERMINATED exactly when its last row is terminal"
        )
    return int(end_reason)


def _float_rows(name: str, value: Any, length: int | None, width: int, dim_field: str) -> np.ndarray:
    array = np.asarray(value)
    if array.ndim != 2 or array.shape[1] != width or (length is not None and array.shape[0] != length):
        rows = "L" if length is None else str(length)
        raise DatasetError(
            f"append_segment: {name} should have shape ({rows}, {width}) (meta.{dim_field}={width}), got {array.shape}"
        )
    if not np.issubdtype(array.dtype, np.number) or np.issubdtype(array.dtype, np.complexfloating):
        raise DatasetError(f"append_segment: {name} should be real numbers, got dtype {array.dtype}")
    array = array.astype(np.float32, copy=False)
    if not np.isfinite(array).all():
        row, dim = np.argwhere(~np.isfinite(array))[0]
        raise DatasetError(f"append_segment: {name} has a non-finite value {array[row, dim]} at row {row}, dim {dim}")
    return array


class TrajectoryDataset:
    """A dataset folder opened read-only; every column is a ``np.memmap`` (nothing is loaded into RAM).

    Attributes:
        meta: The :class:`DatasetMeta` from ``meta.json``.
        states: (N_rows, D) float32. actions: (N_rows, A) float32 (last row of each segment is zero padding).
        terminated: (N_rows,) bool or None. contacts: (N_rows, C) float32 or None.
        rewards: (N_rows,) float32 or None (last row of each segment is zero padding).
        segment_starts, segment_lengths: (S,) int64.
        segment_end_reasons: (S,) uint8 :class:`EndReason` values, or None where the dataset has none.
        complete: Whether the writer closed cleanly (False: interrupted or still writing; the committed
            segments are all valid either way).
    """

    def __init__(
        self,
        path: Path,
        meta: DatasetMeta,
        arrays: dict[str, np.ndarray | None],
        lengths: np.ndarray,
        complete: bool,
        end_reasons: np.ndarray | None = None,
    ) -> None:
        self.path = path
        self.meta = meta
        self.states: np.ndarray = arrays["states"]
        self.actions: np.ndarray = arrays["actions"]
        self.terminated: np.ndarray | None = arrays.get("terminated")
        self.contacts: np.ndarray | None = arrays.get("contacts")
        self.rewards: np.ndarray | None = arrays.get("rewards")
        self.segment_end_reasons = end_reasons
        self.segment_lengths = lengths
        self.segment_starts = (np.cumsum(lengths) - lengths).astype(np.int64)
        self.complete = complete
        self.num_segments = int(lengths.size)
        self.num_rows = int(lengths.sum())
        self.num_transitions = self.num_rows - self.num_segments

    @classmethod
    def open(cls, path: str | Path, verify: bool = True) -> TrajectoryDataset:
        """Opens and validates a dataset folder.

        Args:
            path: The dataset folder.
            verify: Also scan every value (chunked): finite floats, 0/1 termination only on last rows.
                Reads the whole dataset once; pass False to skip on a dataset already checked.

        Raises:
            DatasetError: Naming the file, the field and what was expected.
        """
        path = Path(path)
        if not path.is_dir():
            raise DatasetError(f"dataset folder {path} does not exist; run `mopo collect` or fix data.path")
        meta = _read_meta(path)
        num_segments, num_rows, closed = _read_index(path)
        lengths_file = path / LENGTHS_FILE
        _check_size(lengths_file, num_segments, np.dtype("<i8"), 0, closed, f"{num_segments} segments")
        lengths = np.fromfile(lengths_file, dtype="<i8", count=num_segments).astype(np.int64)
        if lengths.size and lengths.min() < 2:
            bad = int(np.argmin(lengths))
            raise DatasetError(f"{lengths_file}: segment {bad} has length {lengths[bad]}; expected >= 2 rows")
        if int(lengths.sum()) != num_rows:
            raise DatasetError(
                f"{path / INDEX_FILE}: field 'num_rows' is {num_rows} but the {num_segments} lengths in "
                f"{LENGTHS_FILE} sum to {int(lengths.sum())}; the index is damaged"
            )
        end_reasons = None
        if meta.has_end_reasons:
            end_file = path / END_REASONS_FILE
            _check_size(end_file, num_segments, np.dtype("u1"), 0, closed, f"{num_segments} segment end reasons")
            end_reasons = np.fromfile(end_file, dtype="u1", count=num_segments)
        arrays: dict[str, np.ndarray | None] = {}
        for name, (file_name, dtype, width) in _columns(meta).items():
            file = path / file_name
            _check_size(file, num_rows, dtype, width, closed, f"{num_rows} rows of {name}")
            shape = (num_rows, width) if width else (num_rows,)
            read_dtype = np.dtype(bool) if name == "terminated" else dtype
            if num_rows == 0:
                array = np.empty(shape, dtype=read_dtype)
                array.flags.writeable = False
            else:
                array = np.memmap(file, dtype=read_dtype, mode="r", shape=shape)
            arrays[name] = array
        dataset = cls(path, meta, arrays, lengths, complete=closed, end_reasons=end_reasons)
        if verify:
            dataset.verify()
        return dataset

    def verify(self) -> None:
        """Scans every value in chunks: floats finite, termination 0/1 and only on a segment's last row, end reasons
        valid and TERMINATED exactly where the last row is terminal.

        Raises:
            DatasetError: Naming the file, row (segment, step) and dim of the first bad value.
        """
        files = {name: self.path / spec[0] for name, spec in _columns(self.meta).items()}
        for name in ("states", "actions", "contacts", "rewards"):
            array = getattr(self, name)
            if array is None:
                continue
            array = array[:, None] if array.ndim == 1 else array
            chunk = max(1, _SCAN_BYTES // (4 * array.shape[1]))
            for begin in range(0, self.num_rows, chunk):
                block = np.asarray(array[begin : begin + chunk])
                bad = ~np.isfinite(block)
                if bad.any():
                    row, dim = np.argwhere(bad)[0]
                    dim_name = self.meta.state_dim_name(int(dim)) if name == "states" else f"{name}[{dim}]"
                    raise DatasetError(
                        f"{files[name]}: non-finite value {block[row, dim]} at {self._where(begin + int(row))}, "
                        f"dim {dim_name}; the data is damaged or the collector logged a diverged simulation"
                    )
        if self.terminated is not None:
            raw = np.memmap(files["terminated"], dtype="u1", mode="r", shape=(self.num_rows,))
            last = np.zeros(self.num_rows, dtype=bool)
            last[self.segment_starts + self.segment_lengths - 1] = True
            for begin in range(0, self.num_rows, _SCAN_BYTES):
                block = np.asarray(raw[begin : begin + _SCAN_BYTES])
                bad = (block > 1) | ((block == 1) & ~last[begin : begin + _SCAN_BYTES])
                if bad.any():
                    row = begin + int(np.argmax(bad))
                    raise DatasetError(
                        f"{files['terminated']}: value {raw[row]} at {self._where(row)}; expected 0/1, and 1 only "
                        "on the last row of a segment"
                    )
        if self.segment_end_reasons is not None:
            self._verify_end_reasons()

    def _verify_end_reasons(self) -> None:
        file, reasons = self.path / END_REASONS_FILE, self.segment_end_reasons
        bad = ~np.isin(reasons, [int(reason) for reason in EndReason])
        if bad.any():
            segment = int(np.argmax(bad))
            raise DatasetError(
                f"{file}: value {reasons[segment]} for segment {segment}; expected an EndReason "
                f"{[f'{r.value}={r.name}' for r in EndReason]}"
            )
        if self.terminated is not None and self.num_segments:
            terminal = np.asarray(self.terminated[self.segment_starts + self.segment_lengths - 1])
            disagree = terminal != (reasons == EndReason.TERMINATED)
            if disagree.any():
                segment = int(np.argmax(disagree))
                raise DatasetError(
                    f"{file}: segment {segment} ends {EndReason(reasons[segment]).name} but its last row has "
                    f"terminated={bool(terminal[segment])}; the two columns disagree"
                )

    def missing_fields(self) -> list[str]:
        """Optional columns this dataset lacks, of ``"rewards"`` and ``"end_reasons"`` (format 1 has neither)."""
        return [
            name
            for name, has in (("rewards", self.meta.has_rewards), ("end_reasons", self.meta.has_end_reasons))
            if not has
        ]

    def _where(self, row: int) -> str:
        segment = int(np.searchsorted(self.segment_starts, row, side="right") - 1)
        return f"row {row} (segment {segment}, step {row - int(self.segment_starts[segment])})"

    def segment(self, i: int) -> dict[str, np.ndarray]:
        """Read-only views of segment ``i``: "states" (L, D), "actions" (L, A), optional "terminated" (L,),
        "contacts" (L, C), "rewards" (L,)."""
        if not 0 <= i < self.num_segments:
            raise IndexError(f"segment {i} is out of range; {self.path} has {self.num_segments} segments")
        rows = slice(int(self.segment_starts[i]), int(self.segment_starts[i] + self.segment_lengths[i]))
        return {name: getattr(self, name)[rows] for name in _columns(self.meta)}

    def summary(self, window: int = 64, stride: int = 32) -> dict[str, Any]:
        """Counts for the CLI to print: segments, transitions, rows, length min/mean/max, dims, task, and the
        number of windows of ``window`` rows at ``stride`` (64/32: history 32 + forecast 32)."""
        lengths = self.segment_lengths if self.num_segments else np.zeros(1, dtype=np.int64)
        return {
            "path": str(self.path),
            "task": self.meta.task,
            "complete": self.complete,
            "segments": self.num_segments,
            "transitions": self.num_transitions,
            "rows": self.num_rows,
            "length_min": int(lengths.min()),
            "length_mean": float(lengths.mean()),
            "length_max": int(lengths.max()),
            "state_dim": self.meta.state_dim,
            "action_dim": self.meta.action_dim,
            "contact_dim": self.meta.contact_dim,
            "has_termination": self.meta.has_termination,
            "has_rewards": self.meta.has_rewards,
            "end_reasons": None
            if self.segment_end_reasons is None
            else {reason.name.lower(): int((self.segment_end_reasons == reason).sum()) for reason in EndReason},
            "window": window,
            "stride": stride,
            "windows": int(windows_per_segment(self.segment_lengths, window, stride).sum()),
        }
