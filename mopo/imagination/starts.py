"""Start spans of the imagination: which real histories an imagined episode may start from, and the data's range.

A start is a real span of ``history`` rows inside one segment of the start split whose last row is not terminal
(:func:`start_rows`); the range guard of the imagination uses the training states' per-dim bounds
(:func:`data_state_bounds`) and the worst per-step reward the data shows (:func:`data_reward_floor`, the reward of
a rejected step); :class:`StartSampler` draws the spans.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from worldmodel.base.errors import ConfigError
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.windows import Batch, WindowData


def data_state_bounds(
    dataset: TrajectoryDataset, segment_ids: np.ndarray, chunk_rows: int = 262144
) -> tuple[np.ndarray, np.ndarray]:
    """Per-dim min and max of the raw states of ``segment_ids`` (streamed in chunks).

    Returns:
        (low, high), each (D,) float64.
    """
    low = np.full(dataset.meta.state_dim, np.inf)
    high = np.full(dataset.meta.state_dim, -np.inf)
    for segment in np.asarray(segment_ids, dtype=np.int64):
        begin, length = int(dataset.segment_starts[segment]), int(dataset.segment_lengths[segment])
        for start in range(begin, begin + length, chunk_rows):
            rows = np.asarray(dataset.states[start : min(start + chunk_rows, begin + length)])
            low = np.minimum(low, rows.min(axis=0))
            high = np.maximum(high, rows.max(axis=0))
    return low, high


def segment_step_rewards(dataset: TrajectoryDataset, segment_ids: np.ndarray) -> np.ndarray | None:
    """The simulator's per-step rewards of ``segment_ids`` (float64), each segment's last row left out (it has no
    step); None when the dataset stores no rewards (format 1)."""
    if dataset.rewards is None:
        return None
    ids = np.asarray(segment_ids, dtype=np.int64)
    starts = dataset.segment_starts[ids]
    steps = dataset.segment_lengths[ids].astype(np.int64) - 1
    rows = np.repeat(starts, steps) + (np.arange(steps.sum()) - np.repeat(np.cumsum(steps) - steps, steps))
    return np.asarray(dataset.rewards[rows], dtype=np.float64)


def data_reward_floor(dataset: TrajectoryDataset, segment_ids: np.ndarray) -> float | None:
    """The lowest per-step reward the simulator recorded over ``segment_ids``: what a rejected imagined step earns
    (``mopo/imagination/step.py``); None when the dataset stores no rewards or no steps."""
    rewards = segment_step_rewards(dataset, segment_ids)
    if rewards is None or rewards.size == 0 or not np.isfinite(rewards).any():
        return None
    return float(np.nanmin(np.where(np.isfinite(rewards), rewards, np.nan)))


def start_rows(dataset: TrajectoryDataset, segment_ids: np.ndarray, history: int) -> np.ndarray:
    """Every global row r such that rows ``r .. r + history - 1`` lie in one of ``segment_ids`` and row
    ``r + history - 1`` is not a terminal state. Returns (K,) int64 (possibly empty)."""
    ids = np.asarray(segment_ids, dtype=np.int64)
    lengths = dataset.segment_lengths[ids].astype(np.int64)
    ends = dataset.segment_starts[ids] + lengths
    if dataset.terminated is not None:
        lengths = lengths - np.asarray(dataset.terminated[ends - 1], dtype=np.int64)
    counts = np.maximum(lengths - history + 1, 0)
    first = np.repeat(dataset.segment_starts[ids].astype(np.int64), counts)
    offsets = np.arange(int(counts.sum()), dtype=np.int64) - np.repeat(np.cumsum(counts) - counts, counts)
    return first + offsets


def draw_starts(
    windows: WindowData, history: int, count: int, seed: int, where: str, remedy: str
) -> tuple[np.ndarray, Batch]:
    """``count`` distinct start rows drawn from every span of a split (:func:`start_rows`), sorted, and their
    histories: the fixed starts of an evaluation.

    Returns:
        starts (K,) int64 with K = min(count, spans), and their normalized histories (K, history, ...).

    Raises:
        ConfigError: Naming ``where`` and ``remedy`` if the split has no span of ``history`` rows.
    """
    candidates = start_rows(windows.dataset, windows.segment_ids, history)
    if candidates.size == 0:
        raise ConfigError(
            f"{where} of {windows.dataset.path} has no span of {history} rows with a non-terminal last row; {remedy}"
        )
    rng = np.random.default_rng(seed)
    starts = np.sort(rng.choice(candidates, size=min(count, candidates.size), replace=False))
    return starts, windows.rows(starts, history)


class StartSampler:
    """Draws start histories uniformly from every span of ``history`` rows of a split (:func:`start_rows`).

    Args:
        windows: Windows of the start split (their dataset, segments and normalizer).
        history: Rows per span.
        seed: Seeds the NumPy draws.

    Raises:
        ConfigError: If no segment of the split has a span of ``history`` rows with a non-terminal last row.
    """

    def __init__(self, windows: WindowData, history: int, seed: int) -> None:
        self.windows, self.history = windows, history
        self.rows = start_rows(windows.dataset, windows.segment_ids, history)
        if self.rows.size == 0:
            raise ConfigError(
                f"imagination: no segment of the start split has {history} rows (non-terminal last row); "
                "lower imagination.history or use a dataset with longer segments"
            )
        self.reseed(seed)

    def reseed(self, seed: int) -> None:
        self._rng = np.random.default_rng(seed)

    def generator_state(self) -> dict[str, Any]:
        """The NumPy generator's state as plain data (its bit generator's ``state`` dict: names and ints)."""
        return self._rng.bit_generator.state

    def set_generator_state(self, state: dict[str, Any]) -> None:
        """Continues the draws from a :meth:`generator_state`."""
        self._rng.bit_generator.state = state

    def sample(self, count: int) -> Batch:
        """``count`` spans drawn uniformly (normalized, on the windows' device), ``index`` = their start rows."""
        return self.windows.rows(self.rows[self._rng.integers(self.rows.size, size=count)], self.history)

    def check(self, histories: Batch, count: int, state_dim: int, action_dim: int) -> None:
        """Raises ValueError unless ``histories`` holds ``count`` spans of ``history`` rows."""
        states, actions = (count, self.history, state_dim), (count, self.history, action_dim)
        if tuple(histories.states.shape) != states or tuple(histories.actions.shape) != actions:
            raise ValueError(
                f"ImaginationEnv.reset: histories must have states {states} and actions {actions}, got "
                f"{tuple(histories.states.shape)} and {tuple(histories.actions.shape)}"
            )
