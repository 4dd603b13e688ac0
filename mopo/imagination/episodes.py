"""Bookkeeping of the imagined episodes: per-env running sums and the ended episodes by cause.

Every ended imagined episode counts under exactly one cause of :data:`END_CAUSES` (first that applies), so the
counts add up to the number of episodes and their mean length is the mean over all of them.
"""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

END_CAUSES = (
    "nonfinite_terminations",
    "out_of_range_terminations",
    "task_terminations",
    "learned_terminations",
    "uncertainty_time_outs",
    "horizon_time_outs",
)
"""Why an imagined episode ended, in order of precedence: the range guard (non-finite, then out of range), the
task's termination, the learned termination, the uncertainty time-out (``u > kappa * u_ref``), the horizon."""


class EpisodeBook:
    """Running return, penalty and length of N episodes, and the counts of ended ones by cause.

    Args:
        num_envs: N.
        device: Where the counters live (read on the host only in :meth:`summary`).
    """

    def __init__(self, num_envs: int, device: torch.device) -> None:
        self.steps = torch.zeros(num_envs, dtype=torch.long, device=device)
        self.raw_return = torch.zeros(num_envs, device=device)
        self.penalty = torch.zeros(num_envs, device=device)
        self.counts = torch.zeros(len(END_CAUSES), dtype=torch.long, device=device)
        self.ended_length_sum = torch.zeros((), dtype=torch.long, device=device)

    def add_step(self, raw_reward: Tensor, penalty: Tensor, causes: Tensor) -> Tensor:
        """Adds one step of every env (N,) and its ended episodes by cause (len(END_CAUSES), N) bool.

        Returns:
            This step's counts by cause (len(END_CAUSES),) int64.
        """
        self.steps = self.steps + 1
        self.raw_return = self.raw_return + raw_reward
        self.penalty = self.penalty + penalty
        step_counts = causes.sum(dim=1)
        self.counts = self.counts + step_counts
        return step_counts

    def end(self, env_ids: Tensor) -> dict[str, Tensor]:
        """``episode_length``, ``episode_raw_return``, ``episode_penalty`` (K,) of the ended ``env_ids`` (K,)."""
        lengths = self.steps[env_ids]
        self.ended_length_sum = self.ended_length_sum + lengths.sum()
        return {
            "episode_length": lengths.float(),
            "episode_raw_return": self.raw_return[env_ids],
            "episode_penalty": self.penalty[env_ids],
        }

    def restart(self, env_ids: Tensor) -> None:
        """Zeroes the running sums of ``env_ids`` (K,)."""
        self.steps = self.steps.index_fill(0, env_ids, 0)
        self.raw_return = self.raw_return.index_fill(0, env_ids, 0.0)
        self.penalty = self.penalty.index_fill(0, env_ids, 0.0)

    def termination_counts(self) -> dict[str, int]:
        """Ended episodes by cause since construction."""
        return dict(zip(END_CAUSES, (int(c) for c in self.counts.cpu()), strict=True))

    def summary(self) -> dict[str, Any]:
        """``episodes``, ``episode_length_mean`` (NaN before the first) and the counts by cause."""
        counts = self.termination_counts()
        episodes = sum(counts.values())
        mean = float(self.ended_length_sum) / episodes if episodes else float("nan")
        return {"episodes": episodes, "episode_length_mean": mean, **counts}
