"""The kind of data a dataset holds, and whether two datasets are of one kind.

A frozen threshold (:mod:`worldmodel.truncation.thresholds`) is a level of one model's uncertainty on one kind of data, not on
one file: the same collection config run again on another CPU gives a dataset a row longer (one episode ends a
step apart) with another content id, and the thresholds fit it as well. So a thresholds entry records the kind of
the dataset it was calibrated on, and training compares kinds, not ids. The kind is

- ``collection``: the config the data was made with (``meta.provenance["config"]``) without the keys that say
  where and how the collection ran rather than what it collected (:data:`RUN_KEYS`); None where none is recorded;
- ``transitions``: the number of transitions;
- ``state_mean``, ``state_std``: per state dim, over the rows of :func:`sample_rows` (at most 1,024 blocks of 64
  rows spread evenly over the dataset, so that the cost does not grow with it); rounded to 4 significant digits.

Two kinds match (:func:`kind_differences` is empty) when the collections are equal, the transitions agree within
:data:`SIZE_TOLERANCE`, and the state statistics within :data:`STATISTICS_TOLERANCE`: per dim, the larger of the
differences of the means and of the standard deviations, in units of the larger standard deviation; their root
mean square over the dims. Statistics recorded as None (an entry whose kind was written without its dataset at
hand) are not compared. The task, dims and layout are compared before, by
:func:`worldmodel.truncation.thresholds.check_source`, which refuses another task or layout outright.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from worldmodel.base.config import flatten
from worldmodel.data.dataset import TrajectoryDataset

RUN_KEYS = ("seed", "out_dir", "overwrite", "device", "sim_threads", "torch_threads", "tensorboard")
"""Keys of a collection config (``envs.collection.collect.CollectConfig``) that say where and how it ran, not what it collected:
data of another seed or device is another sample of the same kind."""
SIZE_TOLERANCE = 0.02
"""Largest relative difference in transitions between two datasets of one kind."""
STATISTICS_TOLERANCE = 0.2
"""Largest root mean square over the state dims of the per-dim difference in mean or standard deviation (in units of
the larger standard deviation) between two datasets of one kind. Measured on configs/anymal/collect_medium.yaml's
dataset (4.9M rows, 45 dims): two interleaved halves of the sample 0.04, the sample shifted by one row 0.0008, the
first half of the collection against all of it 0.15 and its first tenth 0.37 (the early policy, another kind). Not
measured: two collections of one config on two machines, which no machine here had."""
_BLOCKS, _BLOCK_ROWS = 1024, 64
_SHOWN = 3
_FLOOR = 1e-6
"""Standard deviation below which a dim counts as constant (Ant's always-zero contact forces): the scale then."""


def sample_rows(num_rows: int) -> np.ndarray:
    """Row indices of the statistics: every row up to 1,024 x 64 rows, else 1,024 evenly spread blocks of 64 rows
    (blocks, not single rows: a few large reads of a memory-mapped column)."""
    if num_rows <= _BLOCKS * _BLOCK_ROWS:
        return np.arange(num_rows)
    starts = np.linspace(0, num_rows - _BLOCK_ROWS, _BLOCKS).astype(np.int64)
    return (starts[:, None] + np.arange(_BLOCK_ROWS)).ravel()


def dataset_kind(dataset: TrajectoryDataset) -> dict[str, Any]:
    """The kind of ``dataset`` (module docstring), as plain YAML-safe data."""
    config = dataset.meta.provenance.get("config")
    collection = {k: v for k, v in config.items() if k not in RUN_KEYS} if isinstance(config, dict) else None
    states = np.asarray(dataset.states[sample_rows(dataset.num_rows)], dtype=np.float64)
    mean, std = (states.mean(axis=0), states.std(axis=0)) if len(states) else (np.zeros(0), np.zeros(0))
    return {
        "collection": collection,
        "transitions": dataset.num_transitions,
        "state_mean": [float(f"{value:.4g}") for value in mean],
        "state_std": [float(f"{value:.4g}") for value in std],
    }


def check_kind(kind: Any, state_dim: int) -> str:
    """What is wrong with a recorded kind (empty when nothing is): the fields and types of :func:`dataset_kind`,
    statistics None or one number per state dim."""
    if not isinstance(kind, dict) or set(kind) != {"collection", "transitions", "state_mean", "state_std"}:
        got = sorted(kind) if isinstance(kind, dict) else type(kind).__name__
        return f"kind should hold collection, transitions, state_mean and state_std, got {got}"
    if not (kind["collection"] is None or isinstance(kind["collection"], dict)):
        return "kind.collection should be a mapping or null"
    if type(kind["transitions"]) is not int or kind["transitions"] < 0:
        return "kind.transitions should be a non-negative integer"
    for key in ("state_mean", "state_std"):
        values = kind[key]
        if values is not None and not (
            isinstance(values, list) and len(values) == state_dim and all(isinstance(v, (int, float)) for v in values)
        ):
            return f"kind.{key} should be null or a list of {state_dim} numbers"
    return ""


def kind_differences(recorded: dict[str, Any], actual: dict[str, Any], names: list[str]) -> list[str]:
    """How ``actual`` is not of the ``recorded`` kind, one phrase each (empty: the same kind).

    Args:
        recorded, actual: Kinds of :func:`dataset_kind` (``recorded``'s statistics may be None).
        names: The name of each state dim, for the phrases (``DatasetMeta.state_dim_name``).
    """
    differences = []
    if recorded["collection"] != actual["collection"]:
        differences.append(f"collection config {_config_difference(recorded['collection'], actual['collection'])}")
    size = max(recorded["transitions"], actual["transitions"], 1)
    if abs(recorded["transitions"] - actual["transitions"]) > SIZE_TOLERANCE * size:
        differences.append(f"transitions {recorded['transitions']} vs {actual['transitions']}")
    if recorded["state_mean"] is not None and recorded["state_std"] is not None:
        mean = np.abs(np.subtract(recorded["state_mean"], actual["state_mean"]))
        spread = np.abs(np.subtract(recorded["state_std"], actual["state_std"]))
        scale = np.maximum(np.maximum(recorded["state_std"], actual["state_std"]), _FLOOR)
        off = np.maximum(mean, spread) / scale
        rms = float(np.sqrt(np.mean(off**2))) if off.size else 0.0
        if rms > STATISTICS_TOLERANCE:
            worst = ", ".join(f"{names[dim]} {off[dim]:.2g}" for dim in np.argsort(-off)[:_SHOWN])
            differences.append(
                f"state mean and std differ by {rms:.2g} std (root mean square over dims; at most "
                f"{STATISTICS_TOLERANCE}), most in {worst}"
            )
    return differences


def _config_difference(recorded: dict[str, Any] | None, actual: dict[str, Any] | None) -> str:
    """The first keys whose values differ, e.g. ``"iterations 66 vs 100; ppo.learning_rate 0.001 vs 0.0003"``."""
    if recorded is None or actual is None:
        return f"{'not recorded' if recorded is None else 'recorded'} vs {'none' if actual is None else 'recorded'}"
    flat_recorded, flat_actual = flatten(recorded), flatten(actual)
    keys = [k for k in dict.fromkeys([*flat_recorded, *flat_actual]) if flat_recorded.get(k) != flat_actual.get(k)]
    parts = [f"{k} {flat_recorded.get(k, 'absent')} vs {flat_actual.get(k, 'absent')}" for k in keys[:_SHOWN]]
    return "; ".join(parts) + (f"; {len(keys) - _SHOWN} more" if len(keys) > _SHOWN else "")
