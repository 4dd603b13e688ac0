"""MuJoCo tasks, a vectorized simulator for rsl-rl, and data collection with PPO.

Importing this package registers the built-in tasks (``make_task("ant")``, ``make_task("anymal")``).
"""

from __future__ import annotations

from envs import ant as _ant  # noqa: F401  # registers "ant"
from envs import anymal as _anymal  # noqa: F401  # registers "anymal"
from envs.task import StateLayout, Task, make_task, register_task, task_names

__all__ = ["StateLayout", "Task", "make_task", "register_task", "task_names"]
