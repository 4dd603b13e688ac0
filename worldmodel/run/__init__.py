"""What a world-model run is on disk: its full config (``train_config``), the self-contained checkpoint it writes
(``checkpoint``) and what may change when it resumes (``resume``).

May import :mod:`worldmodel.base`, :mod:`worldmodel.data`, :mod:`worldmodel.model` and
:mod:`worldmodel.truncation`.
"""
