"""Making and moving datasets: PPO collection (``collect``, PPO's config in ``ppo``), the recording wrapper
(``recording``) and dataset import and export (``dataset_io``).

May import :mod:`envs.tasks` and :mod:`envs.sim`.
"""
