"""Why a policy does or does not transfer: the reward replay of the data's own actions (``reward_replay``, with
``replay_data``, ``replay_model`` and ``paired_sums``), the behaviour yardstick evaluated as the offline policy is
(``yardstick``) and the pipeline report's diagnostics section (``section``).

May import :mod:`mopo.imagination`, :mod:`mopo.evaluation` and :mod:`mopo.policy`.
"""
