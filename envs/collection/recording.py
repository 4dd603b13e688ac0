"""What a collection records of the simulator's stream: dataset segments and the behaviour policy's statistics.

:class:`RecordingVecEnv` wraps the task's vectorized simulator and hands every step's
:class:`~envs.sim.vec_env.Transition` (and its ``extras["log"]``) to a callback, and each PPO rollout's end to another.
:class:`SegmentRecorder` cuts the per-env stream into segments following the dataset's conventions
(worldmodel/data/dataset.py): L rows, the last action zero-padded, ``terminated`` set on the last row of a segment that
ended by termination, the simulator's reward of every step, why the segment ended
(:class:`~worldmodel.data.dataset.EndReason`), and for tasks with contacts one row of contact flags per state. A segment
ends at termination, at the time-out, or when it reaches ``max_segment_length`` rows; a cut segment's last state is
also the first row of the next one, so no transition is lost: the dataset holds exactly one transition per
simulator step. :class:`BehaviourLog` turns the same stream into one ``behaviour.jsonl`` row per PPO rollout.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch
from rsl_rl.env import VecEnv
from tensordict import TensorDict

from envs.sim.vec_env import Transition, VecEnvWrapper
from envs.tasks.task import Task
from worldmodel.base.metrics import JsonlWriter
from worldmodel.data.format import EndReason
from worldmodel.data.writer import DatasetWriter


class SegmentRecorder:
    """Cuts the per-env stream of transitions into segments and appends them to a ``DatasetWriter``.

    Args:
        writer: Destination (``append_segment(states, actions, terminated, contacts, rewards, end_reason)``).
        task: The task (for dims and whether termination flags are stored).
        num_envs: N.
        max_segment_length: Longest segment in rows (>= 2).
    """

    def __init__(self, writer: DatasetWriter, task: Task, num_envs: int, max_segment_length: int) -> None:
        self.writer = writer
        self.task = task
        self.max_segment_length = max_segment_length
        self._states = np.zeros((num_envs, max_segment_length, task.state_dim), dtype=np.float32)
        self._actions = np.zeros((num_envs, max_segment_length, task.action_dim), dtype=np.float32)
        self._contacts = np.zeros((num_envs, max_segment_length, task.contact_dim), dtype=np.float32)
        self._rewards = np.zeros((num_envs, max_segment_length), dtype=np.float64)
        self._rows = np.zeros(num_envs, dtype=np.int64)
        self.num_segments = 0
        self.num_transitions = 0

    def record(self, transition: Transition) -> None:
        """Adds one vectorized step; closes the segments of envs whose episode ended or that hit the cap.

        Raises:
            ValueError: If the task has contacts and the transition carries none.
        """
        n = self._rows
        envs = np.arange(len(n))
        with_contacts = self.task.contact_dim > 0
        if with_contacts and (transition.contacts is None or transition.next_contacts is None):
            raise ValueError(f"task {self.task.name!r} has contacts but the simulator's transition carries none")
        self._states[envs, n] = transition.states
        self._actions[envs, n] = transition.actions
        self._rewards[envs, n] = transition.rewards
        if with_contacts:
            self._contacts[envs, n] = transition.contacts
        n += 1
        self._states[envs, n] = transition.next_states
        if with_contacts:
            self._contacts[envs, n] = transition.next_contacts
        self.num_transitions += len(n)
        ended = transition.terminated | transition.truncated
        full = n + 1 >= self.max_segment_length
        for i in np.flatnonzero(ended | full):
            if transition.terminated[i]:
                reason = EndReason.TERMINATED
            else:
                reason = EndReason.TIME_OUT if transition.truncated[i] else EndReason.SEGMENT_CAP
            self._emit(i, reason)
            if ended[i]:
                n[i] = 0
            else:
                self._states[i, 0] = self._states[i, n[i]]
                self._contacts[i, 0] = self._contacts[i, n[i]]
                n[i] = 0

    def _emit(self, i: int, reason: EndReason) -> None:
        length = int(self._rows[i]) + 1
        flags = None
        if self.task.has_termination:
            flags = np.zeros(length, dtype=bool)
            flags[-1] = reason == EndReason.TERMINATED
        contacts = self._contacts[i, :length] if self.task.contact_dim > 0 else None
        self.writer.append_segment(
            self._states[i, :length],
            self._actions[i, :length],
            terminated=flags,
            contacts=contacts,
            rewards=self._rewards[i, :length],
            end_reason=reason,
        )
        self.num_segments += 1

    def close_open_segments(self) -> None:
        """Writes every env's unfinished segment (``COLLECTION_END``) with at least one transition."""
        for i in np.flatnonzero(self._rows >= 1):
            self._emit(i, EndReason.COLLECTION_END)
            self._rows[i] = 0


class RecordingVecEnv(VecEnvWrapper):
    """Wraps the task's vectorized simulator (:func:`~envs.sim.make.make_vec_env`): every ``step``'s transition and its
    ``extras["log"]`` also go to a recorder; each rollout end to a callback.

    ``on_rollout_end()`` is called after every ``rollout_steps`` steps, i.e. after each PPO rollout (the
    runner calls ``step`` exactly ``num_steps_per_env`` times per iteration).
    """

    def __init__(
        self,
        env: VecEnv,
        record: Callable[[Transition, dict[str, torch.Tensor]], None],
        rollout_steps: int,
        on_rollout_end: Callable[[], None],
    ) -> None:
        super().__init__(env)
        self._record = record
        self._rollout_steps = rollout_steps
        self._on_rollout_end = on_rollout_end
        self._steps = 0

    def step(self, actions: torch.Tensor) -> tuple[TensorDict, torch.Tensor, torch.Tensor, dict]:
        obs, rewards, dones, extras = self.env.step(actions)
        self._record(extras["transition"], extras.get("log", {}))
        self._steps += 1
        if self._steps % self._rollout_steps == 0:
            self._on_rollout_end()
        return obs, rewards, dones, extras


class BehaviourLog:
    """The behaviour policy's statistics per PPO rollout, one ``behaviour.jsonl`` row each.

    A row holds the mean return of the episodes that ended in the rollout (``mean_return``, None in the file when
    none ended), their count (``episodes``), the mean reward per env step (``mean_step_reward``), the running
    ``transitions`` and ``segments`` counts and, where the simulator reports them in ``extras["log"]`` under
    ``/reward/<term>``, each reward term's mean per step (``reward/<term>``).

    Args:
        writer: Destination of the rows (``step`` = PPO iteration, 0-based).
        num_envs: N.

    Attributes:
        iteration: PPO rollouts logged so far.
        last_return: Mean return of the last rollout in which episodes ended (NaN before the first).
    """

    def __init__(self, writer: JsonlWriter, num_envs: int) -> None:
        self.writer = writer
        self.iteration = 0
        self.last_return = math.nan
        self._episode_return = np.zeros(num_envs)
        self._returns: list[np.ndarray] = []
        self._rewards: list[float] = []
        self._terms: dict[str, list[float]] = {}

    def record(self, transition: Transition, log: dict[str, torch.Tensor]) -> None:
        """Adds one vectorized step and its ``extras["log"]`` (reward terms under ``/reward/<term>``)."""
        self._rewards.append(float(transition.rewards.mean()))
        for key, value in log.items():
            if key.startswith("/reward/"):
                self._terms.setdefault(key[1:], []).append(float(value))
        self._episode_return[:] += transition.rewards
        ended = transition.terminated | transition.truncated
        if ended.any():
            self._returns.append(self._episode_return[ended].copy())
            self._episode_return[ended] = 0.0

    def rollout_end(self, transitions: int, segments: int) -> float:
        """Writes the rollout's row with the running ``transitions`` and ``segments`` counts and starts the next.

        Returns:
            The rollout's mean episode return (NaN when no episode ended).
        """
        self.iteration += 1
        ended = np.concatenate(self._returns) if self._returns else np.zeros(0)
        mean_return = float(ended.mean()) if len(ended) else math.nan
        if len(ended):
            self.last_return = mean_return
        self.writer.write(
            self.iteration - 1,
            {
                "mean_return": mean_return,
                "episodes": float(len(ended)),
                "mean_step_reward": float(np.mean(self._rewards)),
                "transitions": float(transitions),
                "segments": float(segments),
                **{key: float(np.mean(values)) for key, values in self._terms.items()},
            },
        )
        self._returns.clear()
        self._rewards.clear()
        self._terms.clear()
        return mean_return
