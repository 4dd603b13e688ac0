"""Many runs as one experiment: the cell engine (``cells``, local and Ray; ``cell_processes``), world-model
variants (``variants``), the comparison (``compare``), the lambda sweep (``sweep``) and the pipeline from
collection to report (``pipeline``).

May import every room above except :mod:`mopo.cli`.
"""
