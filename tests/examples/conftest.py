"""Fixtures of the example tests: the MOPO tests' tiny real Ant dataset (re-exported, not copied)."""

from __future__ import annotations

from tests.mopo.conftest import ant_dataset  # noqa: F401  (a fixture: pytest finds it by name)
