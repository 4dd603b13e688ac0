"""The recurrent ensemble world model: the GRU backbone with its heads (``network``), the batched head layers
(``ensemble``), epistemic and aleatoric uncertainty (``uncertainty``), the losses (``losses``) and FLOP counts
(``flops``).

May import :mod:`worldmodel.base`.
"""
