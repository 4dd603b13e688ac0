"""Frozen-threshold files: the anchor@k thresholds of adaptive truncation, per uncertainty estimator.

The file is YAML, one entry per estimator (``ensemble``, ``mc_dropout_p0.8``, ...), each with the averaged
``thresholds`` (``anchor@k`` -> T) and how they were measured (runs, dataset, versions). ``mopo calibrate``
writes it; a ``train-wm`` config refers to it with ``schedule.threshold_file`` and ``schedule.anchor``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from worldmodel.config import ConfigError
from worldmodel.io import atomic_write_text
from worldmodel.model import ModelConfig


def estimator_key(model: ModelConfig) -> str:
    """Name under which an estimator's thresholds are stored (``ensemble``, ``mc_dropout_p0.8``)."""
    if model.kind == "mc_dropout":
        return f"mc_dropout_p{model.dropout:g}"
    return "ensemble" if model.backbone == "shared" else f"ensemble_{model.backbone}"


def write_thresholds(path: str | Path, estimator: str, entry: dict[str, Any]) -> None:
    """Merges ``entry`` under ``estimator`` into the thresholds YAML at ``path`` (written atomically)."""
    path = Path(path)
    table = read_thresholds(path) if path.exists() else {}
    table[estimator] = entry
    header = (
        "# Frozen uncertainty thresholds for adaptive rollout truncation, written by `mopo calibrate`.\n"
        "# thresholds[anchor@k]: median over the full-horizon warm-up iterations of the batch-mean epistemic\n"
        "# uncertainty at forecast step k, averaged over the runs listed.\n"
    )
    atomic_write_text(path, header + yaml.safe_dump(table, sort_keys=False))


def read_thresholds(path: str | Path) -> dict[str, Any]:
    """Reads a thresholds YAML, with errors naming the file.

    Raises:
        ConfigError: If the file is missing or malformed.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"thresholds file {path} does not exist; write it with `mopo calibrate`")
    try:
        table = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        raise ConfigError(f"thresholds file {path} is not valid YAML: {error}") from error
    if not isinstance(table, dict):
        raise ConfigError(f"thresholds file {path}: expected a mapping of estimator -> entry")
    return table


def lookup_threshold(path: str | Path, estimator: str, anchor: int) -> float:
    """The frozen threshold of ``estimator`` at ``anchor@k`` in a thresholds YAML.

    Raises:
        ConfigError: If the estimator or anchor is not in the file (says what is).
    """
    table = read_thresholds(path)
    if estimator not in table:
        raise ConfigError(
            f"thresholds file {path} has no entry for estimator {estimator!r} (has {sorted(table)}); "
            "run `mopo calibrate` with this model config"
        )
    thresholds = table[estimator].get("thresholds", {})
    key = f"anchor@{anchor}"
    if key not in thresholds:
        raise ConfigError(f"thresholds file {path}: {estimator} has no {key} (has {sorted(thresholds)})")
    return float(thresholds[key])
