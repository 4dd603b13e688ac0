"""Reader of a trajectory dataset: a folder opened read-only as memory-mapped columns, validated on open.

The format is in :mod:`worldmodel.data.format`; the writer is :class:`~worldmodel.data.writer.DatasetWriter`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from worldmodel.data.format import (
    END_REASONS_FILE,
    INDEX_FILE,
    LENGTHS_FILE,
    DatasetError,
    DatasetMeta,
    EndReason,
    check_size,
    read_index,
    read_meta,
    row_columns,
)

_SCAN_BYTES = 64 * 2**20


def windows_per_segment(segment_lengths: np.ndarray, window: int, stride: int) -> np.ndarray:
    """Number of windows of ``window`` rows at starts 0, stride, 2*stride, ... with start + window <= L.

    Args:
        segment_lengths: (S,) int segment lengths L.

    Returns:
        (S,) int64 counts; 0 for segments shorter than ``window``.
    """
    lengths = np.asarray(segment_lengths, dtype=np.int64)
    return np.where(lengths >= window, (lengths - window) // stride + 1, 0).astype(np.int64)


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
        meta = read_meta(path)
        num_segments, num_rows, closed = read_index(path)
        lengths_file = path / LENGTHS_FILE
        check_size(lengths_file, num_segments, np.dtype("<i8"), 0, closed, f"{num_segments} segments")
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
            check_size(end_file, num_segments, np.dtype("u1"), 0, closed, f"{num_segments} segment end reasons")
            end_reasons = np.fromfile(end_file, dtype="u1", count=num_segments)
        arrays: dict[str, np.ndarray | None] = {}
        for name, (file_name, dtype, width) in row_columns(meta).items():
            file = path / file_name
            check_size(file, num_rows, dtype, width, closed, f"{num_rows} rows of {name}")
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
        files = {name: self.path / spec[0] for name, spec in row_columns(self.meta).items()}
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
        return {name: getattr(self, name)[rows] for name in row_columns(self.meta)}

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
