"""Data collection: PPO (rsl-rl) in the simulator, with every transition it sees logged to a dataset.

The paper's datasets (Sec. "Dataset") are the full training history of a PPO agent, from the first
random policy to the last. :func:`collect` trains rsl-rl's ``OnPolicyRunner`` on the task's vectorized simulator
(``task.make_vec_env``: :class:`~envs.vec_env.GymVecEnv` for Ant, :class:`~envs.batched_sim.BatchedVecEnv` for
ANYmal) wrapped by :class:`RecordingVecEnv`, whose ``step`` hands each :class:`~envs.vec_env.Transition` to a
:class:`SegmentRecorder`. Segments follow the dataset's conventions (worldmodel/dataset.py): L rows, the last action
zero-padded, ``terminated`` set on the last row of a segment that ended by termination, the simulator's reward
of every step, why the segment ended (:class:`~worldmodel.dataset.EndReason`), and for tasks with
contacts one row of contact flags per state. A segment ends at
termination, at the time-out, or when it reaches ``max_segment_length`` rows; a cut segment's last state
is also the first row of the next one, so no transition is lost: the dataset holds exactly one
transition per simulator step.

Output folder ``out_dir``::

    dataset/          the TrajectoryDataset (flushed after every PPO rollout)
    behaviour.jsonl   one row per PPO iteration: behaviour policy's mean episode return, mean step reward and,
                      where the simulator reports them, each reward term's mean per step (``reward/<term>``)
    ppo_final.pt      final PPO checkpoint (OnPolicyRunner.save)
    ppo/              rsl-rl's TensorBoard events and its console log (rsl_rl.log), when tensorboard is on

A collection holds ``out_dir``'s :class:`~worldmodel.lock.FolderLock` from its first step (a second one is
refused, naming the PID), writes all four into ``out_dir/.staging`` and swaps them in only when complete
(:mod:`worldmodel.staging`, which also recovers from a crash at any point). So a collection killed at any moment
leaves the previous one whole; ``overwrite`` only allows the final swap to replace it.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner
from tensordict import TensorDict

from envs.ppo import ActorConfig, CriticConfig, PPOConfig, rsl_rl_console, runner_config
from envs.task import Task, make_task, task_names
from envs.vec_env import Transition, VecEnvWrapper
from worldmodel import staging
from worldmodel.config import ConfigError, to_dict
from worldmodel.dataset import DatasetMeta, DatasetWriter, EndReason
from worldmodel.io import provenance, resolve_device, seed_everything
from worldmodel.lock import FolderLock
from worldmodel.metrics import JsonlWriter

OUTPUTS = ("dataset", "behaviour.jsonl", "ppo_final.pt", "ppo")
"""The names in ``out_dir`` a collection writes, replaces and recovers."""


@dataclass
class CollectConfig:
    """One collection run: PPO in the simulator, all transitions logged (paper, Sec. "Dataset").

    Transitions collected = ``iterations * num_envs * num_steps_per_env`` (one per simulator step).
    """

    task: str = "ant"
    """Registered task name (``envs.task_names()``)."""
    num_envs: int = 16
    """N, simulators stepped in parallel in one process (``task.make_vec_env``: a Python loop for Ant, a C loop on
    ``sim_threads`` threads for ANYmal)."""
    sim_threads: int = 1
    """Threads that step the simulators where the task's vectorized simulator supports it (ANYmal); >= 1."""
    iterations: int = 100
    """PPO iterations (rollout + update)."""
    num_steps_per_env: int = 64
    """Rollout length per env per PPO iteration."""
    seed: int = 0
    """Drives Python, NumPy, torch and the simulators (env i is seeded seed + i)."""
    device: str = "cpu"
    """Device of the PPO networks ("auto", "cpu", "cuda"); the simulators run on the CPU."""
    max_segment_length: int = 1000
    """Longest stored segment in rows (>= 2); longer episodes are cut into consecutive segments."""
    init_at_random_ep_len: bool = False
    """rsl-rl option: start the first episodes at random time steps (shorter first episodes)."""
    out_dir: str = "runs/collect/ant"
    """Output folder (dataset/, behaviour.jsonl, ppo_final.pt, ppo/)."""
    overwrite: bool = False
    """Replace an existing output folder's collection instead of refusing."""
    torch_threads: int = 1
    """CPU threads for torch (``torch.set_num_threads``) during the run; 0 keeps torch's default. One thread is
    fastest for these small networks (2 threads made the actor's forward pass ~10x slower on a 2-core VM)."""
    tensorboard: bool = True
    """Write rsl-rl's TensorBoard events (and its console log) to out_dir/ppo."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO hyperparameters."""
    actor: ActorConfig = field(default_factory=ActorConfig)
    """Policy network."""
    critic: CriticConfig = field(default_factory=CriticConfig)
    """Value network."""

    def __post_init__(self) -> None:
        positive = {
            "num_envs": self.num_envs,
            "iterations": self.iterations,
            "num_steps_per_env": self.num_steps_per_env,
            "sim_threads": self.sim_threads,
            "ppo.num_learning_epochs": self.ppo.num_learning_epochs,
            "ppo.num_mini_batches": self.ppo.num_mini_batches,
        }
        for name, value in positive.items():
            if value < 1:
                raise ConfigError(f"CollectConfig.{name}: must be >= 1, got {value}")
        if self.torch_threads < 0:
            raise ConfigError(
                f"CollectConfig.torch_threads: must be >= 0 (0 = torch default), got {self.torch_threads}"
            )
        if self.max_segment_length < 2:
            raise ConfigError(
                f"CollectConfig.max_segment_length: must be >= 2 rows (one transition), got {self.max_segment_length}"
            )
        if self.task not in task_names():
            raise ConfigError(f"CollectConfig.task: unknown task {self.task!r}; known tasks are {task_names()}")
        if self.num_envs * self.num_steps_per_env < self.ppo.num_mini_batches:
            raise ConfigError(
                f"CollectConfig: num_envs * num_steps_per_env = {self.num_envs * self.num_steps_per_env} is smaller "
                f"than ppo.num_mini_batches = {self.ppo.num_mini_batches}; raise the rollout size"
            )
        for name in ("ppo.learning_rate", "actor.init_std"):
            value = self.ppo.learning_rate if name == "ppo.learning_rate" else self.actor.init_std
            if not value > 0:
                raise ConfigError(f"CollectConfig.{name}: must be > 0, got {value}")
        if not 0 < self.ppo.gamma <= 1 or not 0 <= self.ppo.lam <= 1:
            raise ConfigError(f"CollectConfig.ppo: need 0 < gamma <= 1 and 0 <= lam <= 1, got {self.ppo}")
        if not self.actor.hidden_dims or not self.critic.hidden_dims:
            raise ConfigError("CollectConfig: actor.hidden_dims and critic.hidden_dims need at least one layer")

    @property
    def total_transitions(self) -> int:
        """Transitions the run will record (one per simulator step)."""
        return self.iterations * self.num_envs * self.num_steps_per_env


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


@dataclass(frozen=True)
class CollectProgress:
    """What a progress display shows after each PPO rollout."""

    iteration: int
    """PPO iterations whose rollout is recorded (1-based)."""
    iterations: int
    """Total PPO iterations."""
    transitions: int
    """Transitions recorded so far."""
    segments: int
    """Segments written so far."""
    mean_return: float
    """Mean return of the episodes that ended in this rollout (NaN if none ended)."""
    transitions_per_second: float
    """Recorded transitions per wall-clock second since the start (PPO updates included)."""
    elapsed_s: float
    """Seconds since the start."""
    eta_s: float
    """Estimated seconds left."""


ProgressCallback = Callable[[CollectProgress], None]


class RecordingVecEnv(VecEnvWrapper):
    """Wraps the task's vectorized simulator (``task.make_vec_env``): every ``step``'s transition and its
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


def collect(
    config: CollectConfig, out_dir: str | Path | None = None, progress: ProgressCallback | None = None
) -> dict[str, Any]:
    """Trains PPO in the simulator and records every transition; see the module docstring for the outputs.

    Args:
        config: The run (validated on construction).
        out_dir: Output folder; defaults to ``config.out_dir``.
        progress: Called after each PPO rollout with a :class:`CollectProgress` (the CLI draws a progress bar from it).

    Returns:
        Summary: ``out_dir``, ``dataset`` (path), ``transitions``, ``segments``, ``iterations``, ``wall_s``,
        ``transitions_per_second``, ``final_mean_return`` (last iteration with ended episodes), ``checkpoint``,
        ``recovered`` (the :mod:`worldmodel.staging` state found on start, ``"old_only"`` after a clean run) and
        ``stale_lock_pid`` (PID of a dead earlier holder whose lock was taken over, else None).

    Raises:
        FileExistsError: If ``out_dir`` already holds a collection and ``config.overwrite`` is false.
        FolderLockedError: If another process collects into ``out_dir`` (a ``FileExistsError`` naming its PID).
    """
    out = Path(out_dir if out_dir is not None else config.out_dir)
    with FolderLock(out, "collect") as lock:
        recovered = staging.recover(out, OUTPUTS)
        present = [name for name in OUTPUTS if (out / name).exists()]
        if present and not config.overwrite:
            raise FileExistsError(
                f"{out} already holds a collection ({present}); pass overwrite=true or choose another out_dir"
            )
        summary = _collect_into(config, staging.staging_folder(out), progress)
        staging.commit(out, OUTPUTS)
    return {
        "out_dir": str(out),
        "dataset": str(out / "dataset"),
        **summary,
        "checkpoint": str(out / "ppo_final.pt"),
        "recovered": recovered,
        "stale_lock_pid": lock.stale_pid,
    }


def _collect_into(config: CollectConfig, out: Path, progress: ProgressCallback | None) -> dict[str, Any]:
    """The collection itself, written into the empty folder ``out``; returns the counts of :func:`collect`."""
    seed_everything(config.seed)
    if config.torch_threads > 0:
        torch.set_num_threads(config.torch_threads)
    device = resolve_device(config.device)
    task = make_task(config.task)
    meta = DatasetMeta(
        task=task.name,
        state_dim=task.state_dim,
        action_dim=task.action_dim,
        layout=task.layout.as_ranges(),
        contact_dim=task.contact_dim,
        has_termination=task.has_termination,
        has_rewards=True,
        has_end_reasons=True,
        provenance=provenance(to_dict(config), seed=config.seed),
    )
    log_dir = out / "ppo" if config.tensorboard else None
    start = time.perf_counter()
    state: dict[str, Any] = {"iteration": 0, "last_return": math.nan}
    with (
        DatasetWriter(out / "dataset", meta, flush_every=0) as writer,
        contextlib.closing(JsonlWriter(out / "behaviour.jsonl")) as behaviour,
    ):
        recorder = SegmentRecorder(writer, task, config.num_envs, config.max_segment_length)
        sim = task.make_vec_env(config.num_envs, seed=config.seed, device=device, num_threads=config.sim_threads)
        episode_return = np.zeros(config.num_envs)
        rollout_returns: list[np.ndarray] = []
        rollout_rewards: list[float] = []
        rollout_terms: dict[str, list[float]] = {}

        def record(transition: Transition, log: dict[str, torch.Tensor]) -> None:
            recorder.record(transition)
            rollout_rewards.append(float(transition.rewards.mean()))
            for key, value in log.items():
                if key.startswith("/reward/"):
                    rollout_terms.setdefault(key[1:], []).append(float(value))
            episode_return[:] += transition.rewards
            ended = transition.terminated | transition.truncated
            if ended.any():
                rollout_returns.append(episode_return[ended].copy())
                episode_return[ended] = 0.0

        def on_rollout_end() -> None:
            writer.flush()
            state["iteration"] += 1
            ended = np.concatenate(rollout_returns) if rollout_returns else np.zeros(0)
            mean_return = float(ended.mean()) if len(ended) else math.nan
            if len(ended):
                state["last_return"] = mean_return
            behaviour.write(
                state["iteration"] - 1,
                {
                    "mean_return": mean_return,
                    "episodes": float(len(ended)),
                    "mean_step_reward": float(np.mean(rollout_rewards)),
                    "transitions": float(recorder.num_transitions),
                    "segments": float(recorder.num_segments),
                    **{key: float(np.mean(values)) for key, values in rollout_terms.items()},
                },
            )
            rollout_returns.clear()
            rollout_rewards.clear()
            rollout_terms.clear()
            if progress is not None:
                elapsed = time.perf_counter() - start
                rate = recorder.num_transitions / max(elapsed, 1e-9)
                progress(
                    CollectProgress(
                        iteration=state["iteration"],
                        iterations=config.iterations,
                        transitions=recorder.num_transitions,
                        segments=recorder.num_segments,
                        mean_return=mean_return,
                        transitions_per_second=rate,
                        elapsed_s=elapsed,
                        eta_s=(config.total_transitions - recorder.num_transitions) / max(rate, 1e-9),
                    )
                )

        env = RecordingVecEnv(sim, record, config.num_steps_per_env, on_rollout_end)
        console = rsl_rl_console(log_dir / "rsl_rl.log" if log_dir else None)
        with console:
            runner = OnPolicyRunner(
                env, runner_config(config), log_dir=str(log_dir) if log_dir else None, device=str(device)
            )
            runner.learn(config.iterations, init_at_random_ep_len=config.init_at_random_ep_len)
        recorder.close_open_segments()
        checkpoint = out / "ppo_final.pt"
        runner.save(str(checkpoint), infos={"collect_config": to_dict(config)})
        sim.close()
    wall = time.perf_counter() - start
    return {
        "transitions": recorder.num_transitions,
        "segments": recorder.num_segments,
        "iterations": config.iterations,
        "wall_s": wall,
        "transitions_per_second": recorder.num_transitions / wall,
        "final_mean_return": state["last_return"],
    }
