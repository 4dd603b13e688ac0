"""The floor under every other room of the world-model package: one-line errors (``errors``), the ranges every
config field declares (``ranges``), config loading and composition (``config``), atomic writes, provenance and
devices (``io``), run locks (``lock``), staged outputs that replace nothing until complete (``staging``), JSON-lines
metrics (``metrics``) and weights-only loads (``safe_load``).

Imports nothing from the other rooms.
"""
