"""Writer of a trajectory dataset: appends validated segments and commits them durably.

The format is in :mod:`worldmodel.data.format`. One writer at a time per dataset: a
:class:`~worldmodel.base.lock.FolderLock` on ``.<name>.lock`` beside the folder, taken before anything on disk is
touched. An ``"overwrite"`` writes ``.<name>.partial`` and swaps it in with two renames (old -> ``.<name>.replaced``,
partial -> name); the next writer finishes a swap cut short between them.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any, Literal

import numpy as np

from worldmodel.data.format import (
    END_REASONS_FILE,
    FORMAT_NAME,
    LENGTHS_FILE,
    META_FILE,
    DatasetError,
    DatasetMeta,
    EndReason,
    check_size,
    read_index,
    read_meta,
    row_bytes,
    row_columns,
    segment_columns,
    write_index,
)
from worldmodel.base.io import atomic_write_json
from worldmodel.base.lock import FolderLock, FolderLockedError

_LEGACY_LOCK_FILE = ".writer.lock"  # written inside the folder by format-1 writers; ignored
WriteMode = Literal["new", "append", "overwrite"]


class DatasetWriter:
    """Appends segments to a dataset folder; a context manager. The format is in :mod:`worldmodel.data.format`.

    Modes (``mode``; ``overwrite=True`` is shorthand for ``mode="overwrite"``):

    - ``"new"``: the folder must not exist or be empty; refuses an existing dataset.
    - ``"append"``: adds segments to an existing dataset whose meta (all but provenance) equals ``meta``;
      uncommitted bytes of an interrupted writer are cut off first; the new provenance is added to
      ``meta.json`` under ``provenance["appends"]``. A missing or empty folder is created as with ``"new"``.
    - ``"overwrite"``: writes into a sibling staging folder ``.<name>.partial`` and replaces ``path`` with it
      only on a clean :meth:`close`; until then (and if the writer fails) the old dataset stays untouched.

    One writer at a time per folder (a :class:`~worldmodel.base.lock.FolderLock` beside it, released when the process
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
        self._columns = row_columns(self.meta)
        self._segment_columns = segment_columns(self.meta)
        if existing:
            self.num_segments, self.num_rows = self._prepare_append()
        else:
            atomic_write_json(self.folder / META_FILE, {"format": FORMAT_NAME, **self.meta.to_dict()})
            self.num_segments, self.num_rows = 0, 0
            for file_name in [spec[0] for spec in self._columns.values()] + [f for f, _ in self._segment_columns]:
                (self.folder / file_name).write_bytes(b"")
        write_index(self.folder, self.num_segments, self.num_rows, closed=False)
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
        old = read_meta(self.folder)
        if old.structure() != self.meta.structure():
            diff = sorted(k for k, v in old.structure().items() if self.meta.structure()[k] != v)
            raise DatasetError(
                f"{self.folder / META_FILE}: cannot append, the existing dataset differs in {diff} "
                f"(existing {[old.structure()[k] for k in diff]}, new {[self.meta.structure()[k] for k in diff]})"
            )
        num_segments, num_rows, _ = read_index(self.folder)
        specs = [(*spec, num_rows) for spec in self._columns.values()]
        specs += [(file_name, dtype, 0, num_segments) for file_name, dtype in self._segment_columns]
        for file_name, dtype, width, rows in specs:
            file = self.folder / file_name
            check_size(file, rows, dtype, width, closed=False, what=f"{rows} committed rows")
            os.truncate(file, rows * row_bytes(dtype, width))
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
        rows = self._segment_rows(states, actions, terminated, contacts, rewards, end_reason)
        length = rows["states"].shape[0]
        per_segment = {LENGTHS_FILE: length}
        if end_reason is not None:
            per_segment[END_REASONS_FILE] = _check_end_reason(end_reason, terminated)
        self._write(rows, per_segment)
        self.num_segments += 1
        self.num_rows += length
        self._since_flush += 1
        if self.flush_every and self._since_flush >= self.flush_every:
            self.flush()

    def _segment_rows(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        terminated: np.ndarray | None,
        contacts: np.ndarray | None,
        rewards: np.ndarray | None,
        end_reason: EndReason | int | None,
    ) -> dict[str, np.ndarray]:
        """The validated rows of one segment as stored, column name -> (L, width) or (L,) array."""
        meta = self.meta
        states = _float_rows("states", states, None, meta.state_dim, "state_dim")
        length = states.shape[0]
        if length < 2:
            raise DatasetError(f"append_segment: a segment needs at least 2 rows (one transition), got {length}")
        actions = _float_rows("actions", actions, length, meta.action_dim, "action_dim").copy()
        actions[-1] = 0.0
        self._check_declared(terminated=terminated, contacts=contacts, rewards=rewards, end_reason=end_reason)
        rows = {"states": states, "actions": actions}
        if terminated is not None:
            rows["terminated"] = _termination_rows(terminated, length)
        if contacts is not None:
            rows["contacts"] = _float_rows("contacts", contacts, length, meta.contact_dim, "contact_dim")
        if rewards is not None:
            rows["rewards"] = _reward_rows(rewards, length)
        return rows

    def _check_declared(self, **values: Any) -> None:
        """Raises unless each optional field (name -> value or None) is given exactly when the meta declares it."""
        meta = self.meta
        wanted = {
            "terminated": meta.has_termination,
            "contacts": meta.contact_dim > 0,
            "rewards": meta.has_rewards,
            "end_reason": meta.has_end_reasons,
        }
        for name, value in values.items():
            if wanted[name] and value is None:
                raise DatasetError(f"append_segment: {name} is required, meta.json of {self.path} says the task has it")
            if not wanted[name] and value is not None:
                raise DatasetError(f"append_segment: {name} was given but the dataset meta does not declare it")

    def _write(self, rows: dict[str, np.ndarray], per_segment: dict[str, int]) -> None:
        """Appends the rows of one segment to the column files and its scalars to the per-segment files."""
        try:
            for name, file in self._files.items():
                file.write(np.ascontiguousarray(rows[name], dtype=self._columns[name][1]).tobytes())
            for file_name, dtype in self._segment_columns:
                self._per_segment[file_name].write(np.asarray([per_segment[file_name]], dtype=dtype).tobytes())
        except BaseException:  # a partial segment may be on disk: only a reopen (mode="append") cuts it off
            self._broken = True
            raise

    def flush(self) -> None:
        """Makes every appended segment durable and readable: fsync the columns, then rewrite the index."""
        self._commit(closed=False)

    def _commit(self, closed: bool) -> None:
        for file in [*self._files.values(), *self._per_segment.values()]:
            file.flush()
            os.fsync(file.fileno())
        write_index(self.folder, self.num_segments, self.num_rows, closed=closed)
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
        return read_index(folder)[2]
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


def _termination_rows(terminated: np.ndarray, length: int) -> np.ndarray:
    """(L,) uint8 column of a segment's termination flags: 0/1, and 1 only on the last row."""
    flags = np.asarray(terminated)
    if flags.shape != (length,) or not np.isin(flags, (0, 1)).all():
        raise DatasetError(f"append_segment: terminated should be ({length},) bool, got {flags.shape} {flags.dtype}")
    if flags[:-1].any():
        raise DatasetError(f"append_segment: terminated is True at row {int(np.argmax(flags))} before the last")
    return flags.astype(np.uint8)


def _reward_rows(rewards: np.ndarray, length: int) -> np.ndarray:
    """(L,) float32 column of a segment's rewards, finite; the last entry (no step from it) is stored as 0."""
    if np.shape(rewards) != (length,):
        raise DatasetError(f"append_segment: rewards should have shape ({length},), got {np.shape(rewards)}")
    column = _float_rows("rewards", np.reshape(rewards, (length, 1)), length, 1, "rewards")[:, 0].copy()
    column[-1] = 0.0
    return column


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
