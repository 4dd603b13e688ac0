"""The task reward recomputed from a dataset's own rows, against the reward the simulator recorded for them.

Every transition (rows t, t + 1 of a segment; a segment's last row holds none) is rewarded with
``task.reward(s_t, a_t, s_{t+1}, context=..., contacts=c_{t+1})`` in float64, as the simulator computed it
(:func:`envs.sim.batched_sim.advance`), with the context the simulator had: it starts at an episode's first row as the
simulator's reset starts it (``task.initial_context``: ANYmal's previous action and feet air time zero) and moves on
with the data's actions and contacts (``task.advance_context``). An episode longer than the collector's
``max_segment_length`` is stored as consecutive segments that end ``SEGMENT_CAP``, the next one starting with the
last one's final state and contacts (:class:`envs.collection.recording.SegmentRecorder`); :func:`episode_chains` joins
them back by that shared row, so the context carries on across the cut.

What a dataset cannot give: the part of the context a task draws at random (``task.drawn_context``, ANYmal's
velocity command) is not recorded. It is drawn here as the imagination draws it (seeded), and the terms that read it
(``task.drawn_context_terms``), hence the total, are not compared with the simulator's: they are "not replayable".

The references:

- the recorded reward (``rewards.f32``), row by row (:class:`~mopo.diagnostics.paired_sums.PairedSums`: correlation,
  relative error, means), for a task whose reward is all replayable;
- the collection's own log, ``behaviour.jsonl`` beside the dataset (:mod:`envs.collection.collect`): per PPO iteration
  the mean reward per step and, where the simulator reports them (ANYmal), each term's mean. Every iteration logs the
  same number of steps and the dataset holds each step once, so the mean over iterations is the mean over the dataset's
  transitions: each replayable term's mean and the recorded reward's mean are compared with it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from envs.tasks.task import Task
from mopo.diagnostics.paired_sums import PairedSums
from worldmodel.base.metrics import read_jsonl
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.format import EndReason

MEAN_TOLERANCE = 1e-3
"""Largest relative error of a mean (replayed or recorded against the simulator's log) that still agrees: the replay
recomputes the simulator's float64 reward from float32 rows (measured: 1e-8 relative on ANYmal-D), the recorded
reward is stored as float32; a changed reward shows up far above it."""
MIN_CORRELATION = 0.99
"""Row by row, the replayed and the recorded reward agree above this correlation and below
:data:`MAX_RELATIVE_ERROR`. Ant's forward term is the mean of two recorded velocities where gymnasium pays the exact
displacement: measured correlation 0.995 and relative error 0.06 on a tiny collection; a shuffled or unrelated
reward has a correlation near 0."""
MAX_RELATIVE_ERROR = 0.1
"""See :data:`MIN_CORRELATION`."""
CHAINS_PER_BATCH = 1024
"""Episodes replayed side by side: one batched reward per step over this many episodes."""


def episode_chains(dataset: TrajectoryDataset) -> list[list[int]]:
    """The dataset's segments joined into episodes, each a list of segment ids in time order (module docstring).

    A segment continues the one that ended ``SEGMENT_CAP`` with the same state and contacts in its last row as its
    own first row; without end reasons (format 1, imported data) every segment is its own episode.
    """
    if dataset.segment_end_reasons is None:
        return [[segment] for segment in range(dataset.num_segments)]
    firsts = dataset.segment_starts
    lasts = firsts + dataset.segment_lengths - 1

    def row_key(row: int) -> bytes:
        contacts = b"" if dataset.contacts is None else np.asarray(dataset.contacts[row]).tobytes()
        return np.asarray(dataset.states[row]).tobytes() + contacts

    cut = np.flatnonzero(dataset.segment_end_reasons == EndReason.SEGMENT_CAP)
    ending = {row_key(int(lasts[segment])): int(segment) for segment in cut}
    successor: dict[int, int] = {}
    for segment in range(dataset.num_segments):
        before = ending.get(row_key(int(firsts[segment])))
        if before is not None and before != segment:
            successor[before] = segment
    continued = set(successor.values())
    chains = []
    for first in (segment for segment in range(dataset.num_segments) if segment not in continued):
        chain = [first]
        while chain[-1] in successor:
            chain.append(successor[chain[-1]])
        chains.append(chain)
    return chains


def replay_dataset(dataset: TrajectoryDataset, task: Task, seed: int) -> dict[str, Any]:
    """The task reward of every transition of ``dataset`` and its comparison with the simulator's (module docstring).

    Args:
        dataset: A dataset with rewards (format 2) of ``task``.
        task: Its task.
        seed: Seeds the drawn part of the context (``task.drawn_context``).

    Returns:
        ``transitions``, ``episodes``, ``continued_segments``, ``drawn_context``, ``simulator_log`` (the path, or None),
        ``terms`` (name -> ``replayed_mean``, ``simulator_log_mean``, ``relative_error_of_mean``, ``replayable``),
        ``total`` (``replayed_mean``, ``recorded_mean``, ``simulator_log_mean``, ``recorded_vs_log_relative_error``,
        ``correlation`` and ``relative_error`` against the recorded reward row by row, ``replayable``), ``checks``
        (what was compared -> whether it agrees) and ``agrees`` (all checks, None when nothing could be checked).
    """
    chains = episode_chains(dataset)
    total, terms = PairedSums(), {}  # terms: name -> sum over transitions
    generator = torch.Generator().manual_seed(seed)
    for begin in range(0, len(chains), CHAINS_PER_BATCH):
        batch = chains[begin : begin + CHAINS_PER_BATCH]
        _replay_chains(dataset, task, _transition_rows(dataset, batch), generator, total, terms)
    log_path = Path(dataset.path).parent / "behaviour.jsonl"
    log = read_jsonl(log_path) if log_path.is_file() else []
    drawn = set(task.drawn_context_terms)
    checks: dict[str, bool] = {}
    term_report = {}
    rows = total.summary("replayed", "recorded")
    for name, value in terms.items():
        replayed = value / rows["samples"]
        logged = _log_mean(log, f"reward/{name}")
        error = _relative(replayed, logged)
        if name not in drawn and error is not None:
            checks[f"{name}: mean against the simulator's log"] = error <= MEAN_TOLERANCE
        term_report[name] = {
            "replayed_mean": replayed,
            "simulator_log_mean": logged,
            "relative_error_of_mean": error,
            "replayable": name not in drawn,
        }
    logged = _log_mean(log, "mean_step_reward")
    recorded_vs_log = _relative(rows["recorded_mean"], logged)
    if recorded_vs_log is not None:
        checks["recorded reward: mean against the simulator's log"] = recorded_vs_log <= MEAN_TOLERANCE
    replayable = not (drawn & set(terms))
    if replayable:
        correlation, error = rows["correlation"], rows["relative_error"]
        checks["total: row by row against the recorded reward"] = (
            correlation is not None and correlation >= MIN_CORRELATION and (error or 0.0) <= MAX_RELATIVE_ERROR
        )
    return {
        "transitions": rows["samples"],
        "episodes": len(chains),
        "continued_segments": sum(len(chain) - 1 for chain in chains),
        "drawn_context": task.drawn_context or None,
        "simulator_log": str(log_path) if log else None,
        "terms": term_report,
        "total": {
            "replayed_mean": rows["replayed_mean"],
            "recorded_mean": rows["recorded_mean"],
            "simulator_log_mean": logged,
            "recorded_vs_log_relative_error": recorded_vs_log,
            "correlation": rows["correlation"] if replayable else None,
            "relative_error": rows["relative_error"] if replayable else None,
            "replayable": replayable,
        },
        "checks": checks,
        "agrees": all(checks.values()) if checks else None,
    }


def _transition_rows(dataset: TrajectoryDataset, chains: list[list[int]]) -> np.ndarray:
    """(K, T) dataset rows of the transitions of K episodes in time order, -1 after an episode's last."""
    starts, lengths = dataset.segment_starts, dataset.segment_lengths
    episodes = [np.concatenate([np.arange(starts[s], starts[s] + lengths[s] - 1) for s in chain]) for chain in chains]
    table = np.full((len(episodes), max(len(rows) for rows in episodes)), -1, dtype=np.int64)
    for k, rows in enumerate(episodes):
        table[k, : len(rows)] = rows
    return table


def _replay_chains(
    dataset: TrajectoryDataset,
    task: Task,
    rows: np.ndarray,
    generator: torch.Generator,
    total: PairedSums,
    terms: dict[str, float],
) -> None:
    """Rewards the transitions ``rows`` (K, T) step by step with one context per episode; adds the totals (against
    the recorded rewards) to ``total`` and each term's sum to ``terms``."""
    context = task.initial_context(rows.shape[0], "cpu", generator)

    def load(array: np.ndarray, at: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(np.asarray(array[at])).to(torch.float64)

    for t in range(rows.shape[1]):
        taken = torch.from_numpy(rows[:, t] >= 0)
        at = np.where(rows[:, t] >= 0, rows[:, t], 0)
        action = load(dataset.actions, at)
        contacts = None if dataset.contacts is None else load(dataset.contacts, at + 1)
        reward, values = task.reward(
            load(dataset.states, at), action, load(dataset.states, at + 1), context=context, contacts=contacts
        )
        total.add(reward[taken], load(dataset.rewards, at)[taken])
        for name, value in values.items():
            terms[name] = terms.get(name, 0.0) + float(value[taken].sum())
        task.advance_context(
            context, action.to(torch.float32), None if contacts is None else contacts.float(), generator
        )


def _log_mean(log: list[dict[str, Any]], key: str) -> float | None:
    """The mean of ``key`` over the log's rows, None when a row lacks it (or there are none)."""
    values = [row.get(key) for row in log]
    if not values or any(value is None for value in values):
        return None
    return float(np.mean(values))


def _relative(value: float | None, reference: float | None) -> float | None:
    """|value - reference| / |reference| (0 when both are 0), None when either is missing."""
    if value is None or reference is None:
        return None
    difference = abs(value - reference)
    return difference / abs(reference) if reference != 0 else (0.0 if difference == 0 else float("inf"))
