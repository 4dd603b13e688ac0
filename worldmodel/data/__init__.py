"""Trajectory datasets on disk and the windows the model learns from: the format and its metadata (``format``),
the reader (``dataset``), the kind of a collection (``kind``), the writer (``writer``), history/forecast windows and
train/validation splits (``windows``), z-scoring (``normalizer``), interchange with other formats
(``interchange``, ``minari_io``).

May import :mod:`worldmodel.base`.
"""
