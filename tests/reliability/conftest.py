"""Fixtures of the reliability tests: the tiny linear dataset of the trainer tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.worldmodel.test_trainer import write_linear_dataset


@pytest.fixture(scope="module")
def linear_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_linear_dataset(tmp_path_factory.mktemp("data") / "linear", segments=24)
