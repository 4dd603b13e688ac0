"""The behaviour policy that collected the data, as a yardstick for an evaluated policy (``behaviour`` of a report).

Two views, both recorded by :class:`~mopo.sim_evaluator.SimEvaluator` in every evaluation:

- :func:`behaviour_summary`: its training curve, ``behaviour.jsonl`` beside the dataset folder (``envs.collect``,
  one row per PPO iteration): last and best mean episode return and mean reward per step. Its episodes run up to
  the simulator's time-out (Ant: 1000 steps) while an evaluation runs ``horizon`` steps, so compare **per step**:
  the evaluation's ``reward_per_step`` against ``*_mean_step_reward``; ``*_return_at_horizon`` is that per-step
  reward times ``horizon``.
- :func:`behaviour_at_starts`: its own continuation in the data from the evaluation's start states.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from envs.task import Task
from worldmodel.dataset import TrajectoryDataset
from worldmodel.metrics import read_jsonl


def behaviour_record(
    dataset: TrajectoryDataset, starts: np.ndarray, history: int, horizon: int, task: Task
) -> dict[str, Any]:
    """:func:`behaviour_summary` of the dataset's ``behaviour.jsonl`` (empty when missing) with
    :func:`behaviour_at_starts` under ``at_starts``."""
    record = behaviour_summary(Path(dataset.path).parent / "behaviour.jsonl", horizon, task) or {}
    record["at_starts"] = behaviour_at_starts(dataset, starts, history, horizon)
    return record


def behaviour_at_starts(dataset: TrajectoryDataset, starts: np.ndarray, history: int, horizon: int) -> dict[str, Any]:
    """The behaviour policy's own continuation from the evaluation's starts, read from the recorded rewards.

    A rollout from start row r begins at row ``r + history - 1`` (the last history row); the behaviour policy's
    return from there is the sum of the dataset's rewards over the next ``horizon`` recorded steps. It is
    complete where the segment holds ``horizon`` steps after the start or ends in a termination within them (a
    segment cut at its cap or at a time-out would understate it, so those starts are left out of the return).

    Args:
        dataset: The dataset of the starts (format 2: ``rewards`` stored).
        starts: (K,) global start rows of the histories.
        history: Rows per history.
        horizon: Steps per rollout.

    Returns:
        ``return_at_starts`` (mean over the complete starts, None when none is), ``complete_starts``, ``starts``,
        ``reward_per_step_at_starts`` (over every recorded step within the horizon), ``horizon``, and per start
        ``returns`` (K,) (the sum over its recorded steps, complete or not) and ``complete`` (K,) bools; or
        ``{"missing": ...}`` for a dataset without rewards.
    """
    if dataset.rewards is None:
        return {"missing": f"{dataset.path} stores no rewards (dataset format 1); recollect to compare from the starts"}
    first = np.asarray(starts, dtype=np.int64) + history - 1
    segment = np.searchsorted(dataset.segment_starts, first, side="right") - 1
    last = dataset.segment_starts[segment].astype(np.int64) + dataset.segment_lengths[segment] - 1
    steps = np.minimum(last - first, horizon)  # (K,) recorded transitions after each start
    offsets = np.arange(horizon)
    mask = offsets[None, :] < steps[:, None]
    rows = np.minimum(first[:, None] + offsets[None, :], len(dataset.rewards) - 1)
    rewards = np.where(mask, np.asarray(dataset.rewards[rows.reshape(-1)]).reshape(rows.shape), 0.0)
    terminated = np.zeros_like(mask[:, 0]) if dataset.terminated is None else np.asarray(dataset.terminated[last]) > 0
    complete = (steps >= horizon) | (terminated & (last - first <= horizon))
    returns = rewards.sum(axis=1)
    return {
        "return_at_starts": float(returns[complete].mean()) if complete.any() else None,
        "complete_starts": int(complete.sum()),
        "starts": int(first.size),
        "reward_per_step_at_starts": float(rewards.sum() / max(int(steps.sum()), 1)),
        "horizon": horizon,
        "returns": returns.tolist(),
        "complete": complete.tolist(),
    }


def behaviour_summary(path: Path, horizon: int, task: Task) -> dict[str, Any] | None:
    """The behaviour policy's returns from ``behaviour.jsonl`` (``envs.collect``), or None when it is missing.

    Returns:
        ``iterations``, ``last_mean_return`` / ``best_mean_return`` (episode returns, episodes of up to
        ``task.episode_length`` steps), ``last_mean_step_reward`` / ``best_mean_step_reward`` (reward per
        simulator step over a PPO rollout) and ``*_return_at_horizon`` (per-step reward x ``horizon``).
    """
    if not path.is_file():
        return None
    rows = read_jsonl(path)
    returns = [row["mean_return"] for row in rows if row.get("mean_return") is not None]
    step_rewards = [row["mean_step_reward"] for row in rows if row.get("mean_step_reward") is not None]
    if not step_rewards:
        return None
    return {
        "path": str(path),
        "iterations": len(rows),
        "episode_length_limit": task.episode_length,
        "last_mean_return": returns[-1] if returns else None,
        "best_mean_return": max(returns) if returns else None,
        "last_mean_step_reward": step_rewards[-1],
        "best_mean_step_reward": max(step_rewards),
        "last_return_at_horizon": step_rewards[-1] * horizon,
        "best_return_at_horizon": max(step_rewards) * horizon,
        "note": f"episode returns cover up to {task.episode_length} steps; compare per step (reward_per_step)",
    }
