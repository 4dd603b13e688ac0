"""The one place that picks a task's simulators: a task describes its robot (:mod:`envs.tasks`), this module knows
which simulators step it.

- a task with a batched physics side (:class:`~envs.sim.batched_sim.BatchedPhysicsTask`: ANYmal) gets
  :class:`~envs.sim.batched_sim.BatchedTaskEnv` as its single simulator and :class:`~envs.sim.batched_sim.BatchedVecEnv`
  (all envs stepped in C) as its vectorized one;
- every other task gets its own gymnasium env (:meth:`~envs.tasks.task.Task.make_env`) and
  :class:`~envs.sim.vec_env.GymVecEnv` (a Python loop over those envs).
"""

from __future__ import annotations

import gymnasium
import torch

from envs.sim.batched_sim import BatchedPhysicsTask, BatchedTaskEnv, BatchedVecEnv
from envs.sim.stepping import TaskVecEnv
from envs.sim.vec_env import GymVecEnv
from envs.tasks.task import Task


def make_env(task: Task, seed: int | None = None) -> gymnasium.Env:
    """One simulator of ``task`` (with its time limit where the task has one); ``seed`` seeds its first reset."""
    if isinstance(task, BatchedPhysicsTask):
        return BatchedTaskEnv(task, seed=seed)
    return task.make_env(seed=seed)


def make_vec_env(
    task: Task, num_envs: int, seed: int = 0, device: str | torch.device = "cpu", num_threads: int = 1
) -> TaskVecEnv:
    """``num_envs`` simulators of ``task`` behind rsl-rl's ``VecEnv``. ``num_threads`` is a hint for simulators that
    step in parallel threads (the batched physics side); the Python loop ignores it."""
    if isinstance(task, BatchedPhysicsTask):
        return BatchedVecEnv(task, num_envs, seed=seed, device=device, num_threads=num_threads)
    return GymVecEnv(task, num_envs, seed=seed, device=device)
