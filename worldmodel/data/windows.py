"""Training data from a :class:`~worldmodel.data.dataset.TrajectoryDataset`: split, windows and batches.

Paper, Sec. "Dataset": segments are split into train and validation (fraction 0.1, fixed seed, whole segments
only); windows of 32 history + 32 forecast rows are cut at stride 32 without crossing a segment boundary
(segments shorter than one window give none); states and actions are z-scored per dimension with statistics
from the training segments only, applied to both splits (:class:`~worldmodel.data.normalizer.Normalizer`).

Windows are never copied: :class:`WindowData` keeps an int64 array of window start rows and a batch gathers
its rows with one fancy index ``starts[ids, None] + arange(W)`` into a (B, W, D) array, from the memory-mapped
columns (normalized on the device) or, with ``device_cache``, from normalized columns held on the device.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from worldmodel.data.dataset import TrajectoryDataset, windows_per_segment
from worldmodel.data.format import DatasetError
from worldmodel.base.errors import ConfigError
from worldmodel.base.io import resolve_device
from worldmodel.data.normalizer import ConstantDims, Normalizer
from worldmodel.base.ranges import bounded, check_ranges


@dataclass
class DataConfig:
    """Where the dataset is and how it is cut into training windows (``data.*`` in the YAML configs)."""

    path: str = ""
    """Dataset folder (written by ``mopo collect``)."""
    val_fraction: float = bounded(0.1, 0, 1, open_low=True, open_high=True)
    """Fraction of segments held out for validation, 0 < f < 1 (paper: 0.1)."""
    split_seed: int = bounded(0, low=0)
    """Seed of the segment permutation that makes the split; the same seed gives the same split."""
    history: int = bounded(32, low=1)
    """Teacher-forced rows at the start of a window."""
    forecast: int = bounded(32, low=1)
    """Autoregressive forecast rows after the history; a window has history + forecast rows."""
    stride: int = bounded(32, low=1)
    """Rows between the starts of consecutive windows of a segment."""
    constant_dims: ConstantDims = "error"
    """Zero-std dims in the training data: "error" names them; "passthrough" uses std = 1 for them (Ant-v5
    has 24 always-zero contact-force dims)."""
    device_cache: bool = False
    """Copy the whole normalized columns to the training device and gather batches there (GPU scale)."""
    verify: bool = True
    """Scan every value of the dataset on open (finite, termination flags); False skips the full read."""

    def __post_init__(self) -> None:
        check_ranges(self, "data")
        if self.constant_dims not in ("error", "passthrough"):
            raise ConfigError(f"data.constant_dims: expected 'error' or 'passthrough', got {self.constant_dims!r}")

    @property
    def window(self) -> int:
        """W = history + forecast rows per window."""
        return self.history + self.forecast


def split_segments(num_segments: int, val_fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Deterministic, disjoint segment-level split.

    ``round(val_fraction * S)`` segments (at least 1, at most S - 1, when S >= 2) drawn by a seeded permutation.

    Returns:
        (train_ids, val_ids), sorted int64 segment indices that together cover ``range(num_segments)``.

    Raises:
        DatasetError: If there are fewer than 2 segments.
    """
    if num_segments < 2:
        raise DatasetError(f"a train/validation split needs at least 2 segments, the dataset has {num_segments}")
    num_val = min(max(1, math.floor(val_fraction * num_segments + 0.5)), num_segments - 1)
    order = np.random.default_rng(seed).permutation(num_segments)
    return np.sort(order[num_val:]).astype(np.int64), np.sort(order[:num_val]).astype(np.int64)


def window_starts(
    segment_starts: np.ndarray, segment_lengths: np.ndarray, segment_ids: np.ndarray, window: int, stride: int
) -> np.ndarray:
    """Global row index of every window of the given segments (starts 0, stride, ... while start + window <= L).

    Args:
        segment_starts: (S,) int first row of each segment.
        segment_lengths: (S,) int rows of each segment.
        segment_ids: (K,) int the segments to cut, in the order the windows are listed.

    Returns:
        (num_windows,) int64, grouped by segment in ``segment_ids`` order, ascending within a segment.
    """
    ids = np.asarray(segment_ids, dtype=np.int64)
    counts = windows_per_segment(np.asarray(segment_lengths)[ids], window, stride)
    first = np.repeat(np.asarray(segment_starts, dtype=np.int64)[ids], counts)
    offsets = np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(np.cumsum(counts) - counts, counts)
    return first + offsets * stride


def _require_windows(dataset: TrajectoryDataset, segment_ids: np.ndarray, starts: np.ndarray, window: int) -> None:
    if starts.size:
        return
    lengths = dataset.segment_lengths[np.asarray(segment_ids, dtype=np.int64)]
    longest = int(lengths.max()) if lengths.size else 0
    raise DatasetError(
        f"{dataset.path}: no window of {window} rows in the {lengths.size} segments given (the longest has "
        f"{longest} rows); windows need segments of at least {window} rows (history + forecast). Collect longer "
        "segments or lower data.history / data.forecast"
    )


@dataclass
class Batch:
    """Rows of B windows, normalized, on the training device.

    Attributes:
        states: (B, W, D) float32 z-scored states.
        actions: (B, W, A) float32 z-scored actions (the last row of a segment is padding).
        terminated: (B, W) bool, or None when the dataset has no termination flags.
        contacts: (B, W, C) float32 raw contact targets, or None.
        index: (B,) int64 window ids (for :meth:`WindowData.rows`: the start rows).
    """

    states: torch.Tensor
    actions: torch.Tensor
    terminated: torch.Tensor | None
    contacts: torch.Tensor | None
    index: torch.Tensor


class DeviceArrays:
    """All rows of a dataset, normalized, as tensors on one device (``data.device_cache``); shared by splits.

    Attributes:
        states: (N_rows, D) float32. actions: (N_rows, A) float32. terminated: (N_rows,) bool | None.
        contacts: (N_rows, C) float32 | None.
    """

    def __init__(
        self, dataset: TrajectoryDataset, normalizer: Normalizer, device: torch.device, chunk_rows: int = 262144
    ) -> None:
        normalizer = normalizer.to(device)
        self.states = self._copy(dataset.states, device, chunk_rows, normalizer.normalize_states)
        self.actions = self._copy(dataset.actions, device, chunk_rows, normalizer.normalize_actions)
        self.terminated = None if dataset.terminated is None else self._copy(dataset.terminated, device, chunk_rows)
        self.contacts = None if dataset.contacts is None else self._copy(dataset.contacts, device, chunk_rows)

    @staticmethod
    def _copy(array: np.ndarray, device: torch.device, chunk_rows: int, transform: Any = None) -> torch.Tensor:
        out = torch.empty(array.shape, dtype=torch.from_numpy(array[:0].copy()).dtype, device=device)
        for begin in range(0, len(array), chunk_rows):
            chunk = torch.from_numpy(np.array(array[begin : begin + chunk_rows])).to(device)
            out[begin : begin + len(chunk)] = chunk if transform is None else transform(chunk)
        return out


class WindowData:
    """The windows of one split; a batch is gathered from start rows, never a per-window copy.

    Args:
        dataset: The dataset.
        segment_ids: (K,) int the segments of this split.
        normalizer: Fitted on the training segments.
        history, forecast: Rows per window W = history + forecast.
        stride: Rows between window starts in a segment.
        device: Where batches go.
        cache: Normalized rows already on ``device`` (shared by both splits); None reads the memmaps.

    Raises:
        DatasetError: If no segment is long enough for one window (names the longest and the need).
    """

    def __init__(
        self,
        dataset: TrajectoryDataset,
        segment_ids: np.ndarray,
        normalizer: Normalizer,
        history: int,
        forecast: int,
        stride: int,
        device: torch.device | str,
        cache: DeviceArrays | None = None,
    ) -> None:
        self.dataset = dataset
        self.segment_ids = np.asarray(segment_ids, dtype=np.int64)
        self.history, self.forecast, self.stride = history, forecast, stride
        self.window = history + forecast
        self.device = torch.device(device)
        self.normalizer = normalizer.to(self.device)
        self.cache = cache
        lengths = dataset.segment_lengths
        self.starts = window_starts(dataset.segment_starts, lengths, self.segment_ids, self.window, stride)
        _require_windows(dataset, self.segment_ids, self.starts, self.window)
        self._in_split = np.zeros(dataset.num_segments, dtype=bool)
        self._in_split[self.segment_ids] = True
        self._starts_device = torch.from_numpy(self.starts).to(self.device)

    @property
    def num_windows(self) -> int:
        return int(self.starts.size)

    def batch(self, window_ids: np.ndarray | torch.Tensor) -> Batch:
        """Gathers windows ``window_ids`` (B,) in [0, num_windows) into a :class:`Batch` of W rows each."""
        if isinstance(window_ids, torch.Tensor):
            ids = window_ids.to(device=self.device, dtype=torch.int64)
        else:
            ids = torch.from_numpy(np.asarray(window_ids, dtype=np.int64)).to(self.device)
        if ids.numel() and (int(ids.min()) < 0 or int(ids.max()) >= self.num_windows):
            raise IndexError(f"window ids in [{int(ids.min())}, {int(ids.max())}] are outside [0, {self.num_windows})")
        starts = self._starts_device[ids] if self.cache is not None else self.starts[ids.cpu().numpy()]
        return self._gather(starts, self.window, ids)

    def long_horizon_starts(self, history: int, horizon: int) -> np.ndarray:
        """Start rows of windows of ``history + horizon`` rows at stride ``history + horizon`` (long evaluation)."""
        length = history + horizon
        dataset = self.dataset
        return window_starts(dataset.segment_starts, dataset.segment_lengths, self.segment_ids, length, length)

    def rows(self, starts: np.ndarray, length: int) -> Batch:
        """Gathers spans of ``length`` rows from global start rows ``starts`` (B,), each inside one segment of
        this split (for evaluation and imagination start states).

        Raises:
            ValueError: If a span leaves its segment or its segment is not in this split.
        """
        starts = np.asarray(starts, dtype=np.int64)
        if starts.size and (starts.min() < 0 or starts.max() >= self.dataset.num_rows):
            num_rows = self.dataset.num_rows
            raise ValueError(f"rows: starts must be in [0, {num_rows}), got [{starts.min()}, {starts.max()}]")
        segment = np.searchsorted(self.dataset.segment_starts, starts, side="right") - 1
        end = self.dataset.segment_starts[segment] + self.dataset.segment_lengths[segment]
        bad = (starts + length > end) | ~self._in_split[segment]
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(
                f"rows: span [{starts[i]}, {starts[i] + length}) is not inside one segment of this split "
                f"(segment {segment[i]} ends at row {end[i]}, in split: {bool(self._in_split[segment[i]])})"
            )
        index = torch.from_numpy(starts).to(self.device)
        return self._gather(index if self.cache is not None else starts, length, index)

    def _gather(self, starts: np.ndarray | torch.Tensor, length: int, index: torch.Tensor) -> Batch:
        """One fancy index (B, length) of rows; normalized on the device."""
        if self.cache is not None:
            rows = starts[:, None] + torch.arange(length, device=self.device)
            cache = self.cache
            return Batch(
                states=cache.states[rows],
                actions=cache.actions[rows],
                terminated=None if cache.terminated is None else cache.terminated[rows],
                contacts=None if cache.contacts is None else cache.contacts[rows],
                index=index,
            )
        rows = starts[:, None] + np.arange(length)
        dataset = self.dataset

        def load(array: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.asarray(array[rows])).to(self.device)

        return Batch(
            states=self.normalizer.normalize_states(load(dataset.states)),
            actions=self.normalizer.normalize_actions(load(dataset.actions)),
            terminated=None if dataset.terminated is None else load(dataset.terminated),
            contacts=None if dataset.contacts is None else load(dataset.contacts),
            index=index,
        )


def load_splits(
    config: DataConfig, device: torch.device | str, normalizer: Normalizer | None = None
) -> tuple[TrajectoryDataset, Normalizer, WindowData, WindowData]:
    """Opens ``config.path``, splits by segment, fits the normalizer on train, builds both window sets.

    Args:
        config: The data config.
        device: Where batches go ("auto" picks CUDA where present).
        normalizer: A normalizer saved with a trained model; when given it is used instead of a new fit.

    Returns:
        (dataset, normalizer, train windows, validation windows).

    Raises:
        DatasetError: On a bad dataset, too few segments, no window long enough, or constant dims ("error").
    """
    if not config.path:
        raise DatasetError("data.path is empty; set data.path=<dataset folder> (written by `mopo collect`)")
    device = resolve_device(device) if isinstance(device, str) else device
    dataset = TrajectoryDataset.open(Path(config.path), verify=config.verify)
    train_ids, val_ids = split_segments(dataset.num_segments, config.val_fraction, config.split_seed)
    for ids, name in ((train_ids, "training"), (val_ids, "validation")):
        starts = window_starts(dataset.segment_starts, dataset.segment_lengths, ids, config.window, config.stride)
        try:
            _require_windows(dataset, ids, starts, config.window)
        except DatasetError as error:
            raise DatasetError(f"{name} split: {error}") from error
    if normalizer is None:
        normalizer = Normalizer.fit(dataset, train_ids, config.constant_dims)
    normalizer = normalizer.to(device)
    cache = DeviceArrays(dataset, normalizer, device) if config.device_cache else None
    windows = [
        WindowData(dataset, ids, normalizer, config.history, config.forecast, config.stride, device, cache)
        for ids in (train_ids, val_ids)
    ]
    return dataset, normalizer, windows[0], windows[1]


def chunked(window_ids: np.ndarray, chunk: int) -> Iterable[np.ndarray]:
    """Splits window ids into consecutive chunks of at most ``chunk``."""
    for begin in range(0, len(window_ids), chunk):
        yield window_ids[begin : begin + chunk]
