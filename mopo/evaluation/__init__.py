"""Rolling a policy in either backend: the simulator and world-model backends (``backends``), the evaluator over
held-out starts (``sim_evaluator``), per-start rollouts and the gap between backends (``backend_comparison``), the
data's own continuation from those starts (``behaviour``) and paired statistics over seeds (``paired_stats``).

May import :mod:`mopo.imagination`.
"""
