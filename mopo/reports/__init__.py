"""Reports and figures from finished runs: the sweep report (``report``, ``sweep_summary``), the world-model
comparison's summary and figures (``compare_summary``, ``compare_figures``), episode figures
(``episode_figures``), the offline lambda rule (``lambda_rule``) and the rollout film (``film``).

May import :mod:`mopo.imagination` and :mod:`mopo.evaluation`.
"""
