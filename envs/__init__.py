"""MuJoCo tasks, their simulators behind rsl-rl's ``VecEnv``, and data collection with PPO.

The public API (the rooms' modules stay importable but are not promised)::

    from envs import collect, CollectConfig, make_task, make_vec_env

    task = make_task("anymal")                     # a task by name (entry-point group ``mopo_wm.tasks``)
    env = make_vec_env(task, num_envs=64, seed=0)  # rsl-rl VecEnv: batched C stepping for ANYmal, a loop otherwise

Tasks are found through the entry-point group ``mopo_wm.tasks``; the built-in ones are ``ant``, ``ant27``,
``anymal`` and ``halfcheetah``. Importing this package imports no task. Rooms, lowest first: ``tasks``, ``sim``,
``collection``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from worldmodel.base.exports import lazy_exports

if TYPE_CHECKING:
    from envs.collection.collect import CollectConfig, collect
    from envs.sim.make import make_env, make_vec_env
    from envs.tasks.task import StateLayout, Task, describe_tasks, make_task, register_task, task_names

_EXPORTS = {
    "StateLayout": "envs.tasks.task",
    "Task": "envs.tasks.task",
    "describe_tasks": "envs.tasks.task",
    "make_task": "envs.tasks.task",
    "register_task": "envs.tasks.task",
    "task_names": "envs.tasks.task",
    "make_env": "envs.sim.make",
    "make_vec_env": "envs.sim.make",
    "CollectConfig": "envs.collection.collect",
    "collect": "envs.collection.collect",
}
__all__ = [
    "CollectConfig",
    "StateLayout",
    "Task",
    "collect",
    "describe_tasks",
    "make_env",
    "make_task",
    "make_vec_env",
    "register_task",
    "task_names",
]
__getattr__ = lazy_exports(__name__, globals(), _EXPORTS)
