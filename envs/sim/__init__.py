"""Stepping simulators: the stepping layer under rsl-rl's ``VecEnv`` (``stepping``), the per-env gymnasium vector env
(``vec_env``), the batched simulators (``batched_sim`` for ANYmal, ``batched_gym`` for gymnasium tasks) and the one
place that picks a task's simulators (``make``).

May import :mod:`envs.tasks`.
"""
