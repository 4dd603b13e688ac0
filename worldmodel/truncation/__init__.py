"""How far a training rollout goes: the fixed, adaptive and scripted schedules and the training phases
(``schedules``), the autoregressive rollout that stops where its schedule says (``rollout``), the frozen
anchor@k thresholds (``thresholds``) and the conformal ones (``conformal``).

May import :mod:`worldmodel.base`, :mod:`worldmodel.data` and :mod:`worldmodel.model`.
"""
