"""The ``mopo`` command (``main``), its one-line errors (``errors``) and progress lines (``progress``).

The top floor: may import every other room.
"""
