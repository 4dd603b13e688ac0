"""MOPO-PPO: its config (``mopo_config``), the rsl-rl runner and algorithm subclasses (``runner``, with version
differences in ``rsl_compat``), a training run (``train``), the wall-clock split of its iterations
(``iteration_timing``), offline checkpoint selection (``selection``), policy files (``policy_file``), the behaviour
policy read from its collection (``behaviour_policy``) and ``mopo evaluate`` (``evaluate``).

May import :mod:`mopo.imagination` and :mod:`mopo.evaluation`.
"""
