"""Per-dimension z-scoring of states and actions, fitted on the training segments (paper, Sec. "Dataset").

The statistics stream through the memory-mapped rows in chunks (float64 sums merged chunk by chunk), so a
dataset larger than RAM is fitted without loading it; they are stored with the model (:meth:`Normalizer.state_dict`).
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
import torch

from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.format import DatasetError

ConstantDims = Literal["error", "passthrough"]


class _Moments:
    """Per-dim count, mean and sum of squared deviations in float64, merged chunk by chunk (Chan et al.)."""

    def __init__(self, dim: int) -> None:
        self.count = 0
        self.mean = np.zeros(dim, dtype=np.float64)
        self.m2 = np.zeros(dim, dtype=np.float64)

    def add(self, x: np.ndarray) -> None:
        if not len(x):
            return
        x = x.astype(np.float64, copy=False)
        count, mean = len(x), x.mean(axis=0)
        m2 = ((x - mean) ** 2).sum(axis=0)
        total = self.count + count
        delta = mean - self.mean
        self.mean += delta * count / total
        self.m2 += m2 + delta**2 * self.count * count / total
        self.count = total

    def std(self) -> np.ndarray:
        return np.sqrt(self.m2 / max(self.count, 1))


def _training_moments(
    dataset: TrajectoryDataset, segment_ids: np.ndarray, chunk_rows: int
) -> tuple[_Moments, _Moments]:
    """Moments of the states (every row) and actions (all but each segment's last row) of the segments
    ``segment_ids`` (K,) int64, read ``chunk_rows`` rows at a time."""
    selected = np.zeros(dataset.num_segments, dtype=bool)
    selected[segment_ids] = True
    starts, lengths = dataset.segment_starts, dataset.segment_lengths
    states, actions = _Moments(dataset.meta.state_dim), _Moments(dataset.meta.action_dim)
    for begin in range(0, dataset.num_rows, chunk_rows):
        rows = np.arange(begin, min(begin + chunk_rows, dataset.num_rows))
        segment = np.searchsorted(starts, rows, side="right") - 1
        keep = selected[segment]
        if not keep.any():
            continue
        states.add(np.asarray(dataset.states[rows[0] : rows[-1] + 1])[keep])
        not_last = rows != starts[segment] + lengths[segment] - 1
        actions.add(np.asarray(dataset.actions[rows[0] : rows[-1] + 1])[keep & not_last])
    return states, actions


class Normalizer:
    """Per-dimension z-score of states and actions, fitted on training segments only (paper, Sec. "Dataset").

    Attributes:
        state_mean, state_std: (D,) float32 tensors. action_mean, action_std: (A,) float32 tensors.
        constant_state_dims, constant_action_dims: dims whose training std was below ``min_std`` (std := 1).
    """

    def __init__(
        self,
        state_mean: torch.Tensor,
        state_std: torch.Tensor,
        action_mean: torch.Tensor,
        action_std: torch.Tensor,
        constant_state_dims: list[int] | None = None,
        constant_action_dims: list[int] | None = None,
    ) -> None:
        if state_mean.shape != state_std.shape or action_mean.shape != action_std.shape:
            raise ValueError(
                f"Normalizer: mean/std shapes differ: states {tuple(state_mean.shape)} vs {tuple(state_std.shape)}, "
                f"actions {tuple(action_mean.shape)} vs {tuple(action_std.shape)}"
            )
        self.state_mean, self.state_std = state_mean.float(), state_std.float()
        self.action_mean, self.action_std = action_mean.float(), action_std.float()
        self.constant_state_dims = list(constant_state_dims or [])
        self.constant_action_dims = list(constant_action_dims or [])

    @classmethod
    def fit(
        cls,
        dataset: TrajectoryDataset,
        segment_ids: np.ndarray,
        constant_dims: ConstantDims = "error",
        chunk_rows: int = 65536,
        min_std: float = 1e-6,
    ) -> Normalizer:
        """Streams the rows of ``segment_ids`` in chunks (float64 sums; never the whole memmap in RAM).

        States use every row; actions skip each segment's last row (zero padding, never a model input).

        Args:
            dataset: The dataset.
            segment_ids: (K,) int the training segments.
            constant_dims: What to do with a dim of std < ``min_std``: "error" or "passthrough" (std := 1).
            chunk_rows: Rows read per chunk.
            min_std: Std below which a dim counts as constant.

        Raises:
            DatasetError: With no segments, or on constant dims with ``constant_dims="error"``.
        """
        ids = np.asarray(segment_ids, dtype=np.int64)
        if ids.size == 0:
            raise DatasetError(f"{dataset.path}: cannot fit the normalizer on zero segments")
        states, actions = _training_moments(dataset, ids, chunk_rows)
        state_std, action_std = states.std(), actions.std()
        constant_states = np.flatnonzero(state_std < min_std).tolist()
        constant_actions = np.flatnonzero(action_std < min_std).tolist()
        if (constant_states or constant_actions) and constant_dims == "error":
            names = [dataset.meta.state_dim_name(i) for i in constant_states]
            names += [f"action[{i}]" for i in constant_actions]
            raise DatasetError(
                f"{dataset.path}: {len(names)} dims have zero std in the training segments: {', '.join(names)}. "
                "Set data.constant_dims=passthrough to normalize them with std = 1 (they stay constant)"
            )
        state_std[constant_states] = 1.0
        action_std[constant_actions] = 1.0
        return cls(
            torch.from_numpy(states.mean).float(),
            torch.from_numpy(state_std).float(),
            torch.from_numpy(actions.mean).float(),
            torch.from_numpy(action_std).float(),
            constant_states,
            constant_actions,
        )

    @staticmethod
    def _check(x: torch.Tensor, mean: torch.Tensor, what: str) -> None:
        if x.shape[-1:] != mean.shape:
            raise ValueError(f"Normalizer: {what} should have shape (..., {mean.shape[0]}), got {tuple(x.shape)}")

    def normalize_states(self, x: torch.Tensor) -> torch.Tensor:
        """(..., D) raw -> (..., D) z-scored."""
        self._check(x, self.state_mean, "states")
        return (x - self.state_mean) / self.state_std

    def denormalize_states(self, x: torch.Tensor) -> torch.Tensor:
        """(..., D) z-scored -> (..., D) raw."""
        self._check(x, self.state_mean, "states")
        return x * self.state_std + self.state_mean

    def normalize_actions(self, a: torch.Tensor) -> torch.Tensor:
        """(..., A) raw -> (..., A) z-scored."""
        self._check(a, self.action_mean, "actions")
        return (a - self.action_mean) / self.action_std

    def denormalize_actions(self, a: torch.Tensor) -> torch.Tensor:
        """(..., A) z-scored -> (..., A) raw."""
        self._check(a, self.action_mean, "actions")
        return a * self.action_std + self.action_mean

    def to(self, device: torch.device | str) -> Normalizer:
        """A copy with the statistics on ``device``."""
        moved = [t.to(device) for t in (self.state_mean, self.state_std, self.action_mean, self.action_std)]
        return Normalizer(*moved, self.constant_state_dims, self.constant_action_dims)

    def state_dict(self) -> dict[str, Any]:
        """Plain data to store with a model checkpoint (tensors on CPU)."""
        return {
            "state_mean": self.state_mean.cpu(),
            "state_std": self.state_std.cpu(),
            "action_mean": self.action_mean.cpu(),
            "action_std": self.action_std.cpu(),
            "constant_state_dims": list(self.constant_state_dims),
            "constant_action_dims": list(self.constant_action_dims),
        }

    @classmethod
    def from_state_dict(cls, state: dict[str, Any]) -> Normalizer:
        """Inverse of :meth:`state_dict`.

        Raises:
            ValueError: If a key is missing.
        """
        missing = sorted({"state_mean", "state_std", "action_mean", "action_std"} - set(state))
        if missing:
            raise ValueError(f"Normalizer.from_state_dict: missing keys {missing}")
        tensors = [torch.as_tensor(state[k]) for k in ("state_mean", "state_std", "action_mean", "action_std")]
        return cls(*tensors, state.get("constant_state_dims"), state.get("constant_action_dims"))
