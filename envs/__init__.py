"""MuJoCo tasks, a vectorized simulator for rsl-rl, and data collection with PPO.

Tasks are found through the entry-point group ``mopo_wm.tasks`` (``envs.tasks.task``); the built-in ones are
``ant``, ``ant27``, ``anymal`` and ``halfcheetah`` (``make_task("ant")``). Importing this package imports no task.
"""

from __future__ import annotations

from envs.tasks.task import StateLayout, Task, describe_tasks, make_task, register_task, task_names

__all__ = ["StateLayout", "Task", "describe_tasks", "make_task", "register_task", "task_names"]
