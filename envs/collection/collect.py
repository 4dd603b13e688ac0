"""Data collection: PPO (rsl-rl) in the simulator, with every transition it sees logged to a dataset.

The paper's datasets (Sec. "Dataset") are the full training history of a PPO agent, from the first
random policy to the last. :func:`collect` trains rsl-rl's ``OnPolicyRunner`` on the task's vectorized simulator
(:func:`~envs.sim.make.make_vec_env`: :class:`~envs.sim.vec_env.GymVecEnv` for Ant,
:class:`~envs.sim.batched_sim.BatchedVecEnv` for ANYmal) wrapped by :class:`~envs.collection.recording.RecordingVecEnv`,
whose ``step`` hands each :class:`~envs.sim.vec_env.Transition` to a :class:`~envs.collection.recording.SegmentRecorder`
(the dataset's segments, one transition per simulator step) and a :class:`~envs.collection.recording.BehaviourLog`
(``behaviour.jsonl``).

Output folder ``out_dir``::

    dataset/          the TrajectoryDataset (flushed after every PPO rollout)
    behaviour.jsonl   one row per PPO iteration: behaviour policy's mean episode return, mean step reward and,
                      where the simulator reports them, each reward term's mean per step (``reward/<term>``)
    ppo_final.pt      final PPO checkpoint (OnPolicyRunner.save)
    ppo/              rsl-rl's TensorBoard events and its console log (rsl_rl.log), when tensorboard is on

A collection holds ``out_dir``'s :class:`~worldmodel.base.lock.FolderLock` from its first step (a second one is
refused, naming the PID), writes all four into ``out_dir/.staging`` and swaps them in only when complete
(:mod:`worldmodel.base.staging`, which also recovers from a crash at any point). So a collection killed at any moment
leaves the previous one whole; ``overwrite`` only allows the final swap to replace it.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from rsl_rl.env import VecEnv
from rsl_rl.runners import OnPolicyRunner

from envs.collection.ppo import ActorConfig, CriticConfig, PPOConfig, rsl_rl_console, runner_config
from envs.collection.recording import BehaviourLog, RecordingVecEnv, SegmentRecorder
from envs.sim.make import make_vec_env
from envs.sim.vec_env import Transition
from envs.tasks.task import Task, make_task, task_names
from worldmodel.base import staging
from worldmodel.base.config import to_dict
from worldmodel.base.errors import ConfigError
from worldmodel.base.io import provenance, resolve_device, seed_everything
from worldmodel.base.lock import FolderLock
from worldmodel.base.metrics import JsonlWriter
from worldmodel.base.ranges import bounded, check_ranges
from worldmodel.data.format import DatasetMeta
from worldmodel.data.writer import DatasetWriter

OUTPUTS = ("dataset", "behaviour.jsonl", "ppo_final.pt", "ppo")
"""The names in ``out_dir`` a collection writes, replaces and recovers."""


@dataclass
class CollectConfig:
    """One collection run: PPO in the simulator, all transitions logged (paper, Sec. "Dataset").

    Transitions collected = ``iterations * num_envs * num_steps_per_env`` (one per simulator step).
    """

    task: str = "ant"
    """Registered task name (``envs.task_names()``)."""
    num_envs: int = bounded(16, low=1)
    """N, simulators stepped in parallel in one process (:func:`~envs.sim.make.make_vec_env`: a Python loop for Ant, a C
    loop on ``sim_threads`` threads for ANYmal)."""
    sim_threads: int = bounded(1, low=1)
    """Threads that step the simulators where the task's vectorized simulator supports it (ANYmal); >= 1."""
    iterations: int = bounded(100, low=1)
    """PPO iterations (rollout + update)."""
    num_steps_per_env: int = bounded(64, low=1)
    """Rollout length per env per PPO iteration."""
    seed: int = bounded(0, low=0)
    """Drives Python, NumPy, torch and the simulators (env i is seeded seed + i)."""
    device: str = "cpu"
    """Device of the PPO networks ("auto", "cpu", "cuda"); the simulators run on the CPU."""
    max_segment_length: int = bounded(1000, low=2)
    """Longest stored segment in rows (>= 2); longer episodes are cut into consecutive segments."""
    init_at_random_ep_len: bool = False
    """rsl-rl option: start the first episodes at random time steps (shorter first episodes)."""
    out_dir: str = "runs/collect/ant"
    """Output folder (dataset/, behaviour.jsonl, ppo_final.pt, ppo/)."""
    overwrite: bool = False
    """Replace an existing output folder's collection instead of refusing."""
    torch_threads: int = bounded(1, low=0)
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
        check_ranges(self)
        if self.task not in task_names():
            raise ConfigError(f"CollectConfig.task: unknown task {self.task!r}; known tasks are {task_names()}")
        if self.num_envs * self.num_steps_per_env < self.ppo.num_mini_batches:
            raise ConfigError(
                f"CollectConfig: num_envs * num_steps_per_env = {self.num_envs * self.num_steps_per_env} is smaller "
                f"than ppo.num_mini_batches = {self.ppo.num_mini_batches}; raise the rollout size"
            )

    @property
    def total_transitions(self) -> int:
        """Transitions the run will record (one per simulator step)."""
        return self.iterations * self.num_envs * self.num_steps_per_env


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
        ``recovered`` (the :mod:`worldmodel.base.staging` state found on start, ``"old_only"`` after a clean run) and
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
    meta = _dataset_meta(task, config)
    log_dir = out / "ppo" if config.tensorboard else None
    start = time.perf_counter()
    with (
        DatasetWriter(out / "dataset", meta, flush_every=0) as writer,
        contextlib.closing(JsonlWriter(out / "behaviour.jsonl")) as behaviour_file,
    ):
        recorder = SegmentRecorder(writer, task, config.num_envs, config.max_segment_length)
        behaviour = BehaviourLog(behaviour_file, config.num_envs)
        sim = make_vec_env(task, config.num_envs, seed=config.seed, device=device, num_threads=config.sim_threads)

        def record(transition: Transition, log: dict[str, torch.Tensor]) -> None:
            recorder.record(transition)
            behaviour.record(transition, log)

        def on_rollout_end() -> None:
            writer.flush()
            mean_return = behaviour.rollout_end(recorder.num_transitions, recorder.num_segments)
            if progress is not None:
                progress(_progress_report(config, behaviour.iteration, recorder, mean_return, start))

        env = RecordingVecEnv(sim, record, config.num_steps_per_env, on_rollout_end)
        runner = _train_ppo(env, config, log_dir, str(device))
        recorder.close_open_segments()
        runner.save(str(out / "ppo_final.pt"), infos={"collect_config": to_dict(config)})
        sim.close()
    wall = time.perf_counter() - start
    return {
        "transitions": recorder.num_transitions,
        "segments": recorder.num_segments,
        "iterations": config.iterations,
        "wall_s": wall,
        "transitions_per_second": recorder.num_transitions / wall,
        "final_mean_return": behaviour.last_return,
    }


def _dataset_meta(task: Task, config: CollectConfig) -> DatasetMeta:
    """The metadata of the collected dataset: the task's dims and layout, rewards and end reasons, provenance."""
    return DatasetMeta(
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


def _train_ppo(env: VecEnv, config: CollectConfig, log_dir: Path | None, device: str) -> OnPolicyRunner:
    """Builds rsl-rl's ``OnPolicyRunner`` on ``env`` and trains it for ``config.iterations``; rsl-rl's console
    output goes to ``log_dir/rsl_rl.log`` (discarded without a ``log_dir``)."""
    with rsl_rl_console(log_dir / "rsl_rl.log" if log_dir else None):
        runner = OnPolicyRunner(env, runner_config(config), log_dir=str(log_dir) if log_dir else None, device=device)
        runner.learn(config.iterations, init_at_random_ep_len=config.init_at_random_ep_len)
    return runner


def _progress_report(
    config: CollectConfig, iteration: int, recorder: SegmentRecorder, mean_return: float, start: float
) -> CollectProgress:
    """The :class:`CollectProgress` after rollout ``iteration`` (1-based) of a collection started at ``start``
    (``time.perf_counter()``)."""
    elapsed = time.perf_counter() - start
    rate = recorder.num_transitions / max(elapsed, 1e-9)
    return CollectProgress(
        iteration=iteration,
        iterations=config.iterations,
        transitions=recorder.num_transitions,
        segments=recorder.num_segments,
        mean_return=mean_return,
        transitions_per_second=rate,
        elapsed_s=elapsed,
        eta_s=(config.total_transitions - recorder.num_transitions) / max(rate, 1e-9),
    )
