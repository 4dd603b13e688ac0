"""The imagination: rsl-rl's ``VecEnv`` over the world model (``env``), its config (``config``), one imagined step's
rules (``step``), the start states (``starts``), the recurrent rollout state (``rollout_state``), episode sums
(``episodes``), the uncertainty penalty (``penalty``), Isaac Lab-style events (``events``), the data it starts
from (``data``), a one-call constructor (``factory``) and the Gymnasium views (``gym_adapter``).

May import :mod:`worldmodel` and :mod:`envs`; nothing else of :mod:`mopo`.
"""
