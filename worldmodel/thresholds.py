"""Frozen-threshold files: the anchor@k thresholds of adaptive truncation, per uncertainty estimator.

The file is YAML, one entry per estimator (``ensemble``, ``mc_dropout_p0.8``, ...), each with the averaged
``thresholds`` (``anchor@k`` -> T), their ``source`` (task, state layout and dataset they were measured on) and
how they were measured (runs, versions). ``mopo calibrate`` writes it; a ``train-wm`` config refers to it with
``truncation.threshold_file`` and ``truncation.anchor``. An entry calibrated with ``alpha`` also holds ``conformal``
thresholds (:func:`worldmodel.conformal.conformal_entry`: alpha, n, per ``anchor@k`` T and its coverage), read with
``truncation.threshold: conformal`` (:func:`lookup_conformal_threshold`). :class:`ResolvedThreshold` is the T a run
trains with and where it came from, as its checkpoint records it.

A threshold is an absolute level of one model's uncertainty on one kind of data of one task's state layout, so
:func:`lookup_threshold` given the training dataset refuses an entry from another task or layout, and warns
(:class:`ThresholdSourceWarning`) when the data differ in kind (:mod:`worldmodel.dataset_kind`: collection config,
size, state statistics), or when an entry whose source or kind is not recorded cannot be checked. Another dataset
of the same kind (the same collection config run again, a row longer on another CPU) uses the thresholds silently.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml

from worldmodel.dataset import TrajectoryDataset
from worldmodel.dataset_kind import check_kind, dataset_kind, kind_differences
from worldmodel.errors import ConfigError
from worldmodel.io import atomic_write_text
from worldmodel.model import ModelConfig

SOURCE_KEYS = ("task", "state_dim", "state_layout", "dataset", "dataset_rows", "dataset_id")
"""What an entry's ``source`` records of the data it was calibrated on; entries written since kinds were also have
``kind`` (:func:`worldmodel.dataset_kind.dataset_kind`)."""
_ID_SAMPLE_ROWS = 256
"""State rows hashed at each end of a dataset: a constant-cost look at the values beside the meta."""
_SHOWN_DIFFERENCES = 4
_ID_META_KEYS = ("task", "state_dim", "action_dim", "layout", "contact_dim", "has_termination")
"""The meta fields a dataset id hashes: what the arrays mean, not how or when they were written."""


class ThresholdSourceWarning(UserWarning):
    """Thresholds calibrated on another kind of data of the same task and layout, or whose source or kind is not
    recorded."""


CONFORMAL_KEYS = ("alpha", "n", "thresholds", "coverage")
"""What an entry's ``conformal`` part must hold to be read."""


@dataclass(frozen=True)
class ResolvedThreshold:
    """The adaptive threshold T a run trains with, and where it came from (the checkpoint's ``threshold``).

    Attributes:
        value: T.
        rule: ``given`` (``truncation.threshold`` a number), ``anchor`` (anchor@k of a thresholds file) or
            ``conformal`` (a thresholds file's conformal threshold at ``anchor`` and ``alpha``).
        file: The thresholds file (None for ``given``).
        anchor: k of the anchor step (None for ``given``).
        alpha: Miscoverage of a conformal T.
        n: Held-out rollouts a conformal T was computed from.
        coverage: A conformal T's empirical coverage on the check windows of its calibration.
    """

    value: float
    rule: Literal["given", "anchor", "conformal"]
    file: str | None = None
    anchor: int | None = None
    alpha: float | None = None
    n: int | None = None
    coverage: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def describe(self) -> str:
        """``anchor@2 of configs/anymal/thresholds_quick.yaml``, ``conformal alpha=0.1 at anchor@2 of ..., n=116,
        held-out coverage 0.924`` or ``truncation.threshold of the training config``."""
        if self.rule == "given":
            return "truncation.threshold of the training config"
        where = f"anchor@{self.anchor} of {self.file}"
        if self.rule == "anchor":
            return where
        return f"conformal alpha={self.alpha:g} at {where}, n={self.n}, held-out coverage {self.coverage:.3f}"


class _Dumper(yaml.SafeDumper):
    """Block-style YAML, except that lists of numbers (layout spans, anchors) stay on one line."""


def _represent_list(dumper: yaml.SafeDumper, data: list[Any]) -> yaml.Node:
    numbers = bool(data) and all(isinstance(item, (int, float)) for item in data)
    return dumper.represent_sequence("tag:yaml.org,2002:seq", data, flow_style=numbers)


_Dumper.add_representer(list, _represent_list)


def estimator_key(model: ModelConfig) -> str:
    """Name under which an estimator's thresholds are stored (``ensemble``, ``mc_dropout_p0.8``, and with
    ``model.uncertainty_dims: informative``, whose u is on another scale, ``ensemble_informative``)."""
    if model.kind == "mc_dropout":
        key = f"mc_dropout_p{model.dropout:g}"
    else:
        key = "ensemble" if model.backbone == "shared" else f"ensemble_{model.backbone}"
    return key if model.uncertainty_dims == "all" else f"{key}_{model.uncertainty_dims}"


def dataset_id(dataset: TrajectoryDataset) -> str:
    """Content id of a dataset: 16 hex digits of a sha256 of its meta, segment lengths and end rows.

    Of the meta only what describes the content counts (:data:`_ID_META_KEYS`; not the provenance, creation
    time or format version), so that the same data collected again with the same seed keeps its id; the lengths
    change with every appended segment, and the first and last :data:`_ID_SAMPLE_ROWS` state rows tell apart two
    collections that agree in both. Constant cost: the columns are not read beyond those rows. A copied or moved
    dataset keeps its id.
    """
    meta = {key: value for key, value in dataset.meta.to_dict().items() if key in _ID_META_KEYS}
    digest = hashlib.sha256(json.dumps(meta, sort_keys=True, default=str).encode())
    digest.update(np.ascontiguousarray(dataset.segment_lengths, dtype="<i8").tobytes())
    for rows in (dataset.states[:_ID_SAMPLE_ROWS], dataset.states[-_ID_SAMPLE_ROWS:]):
        digest.update(np.ascontiguousarray(rows, dtype="<f4").tobytes())
    return digest.hexdigest()[:16]


def dataset_source(dataset: TrajectoryDataset) -> dict[str, Any]:
    """The ``source`` a thresholds entry records: task, state layout, dataset (path, rows, content id) and its kind."""
    meta = dataset.meta
    return {
        "task": meta.task,
        "state_dim": meta.state_dim,
        "state_layout": {name: [int(start), int(stop)] for name, (start, stop) in meta.layout.items()},
        "dataset": str(dataset.path),
        "dataset_rows": dataset.num_rows,
        "dataset_id": dataset_id(dataset),
        "kind": dataset_kind(dataset),
    }


def write_thresholds(path: str | Path, estimator: str, entry: dict[str, Any]) -> None:
    """Merges ``entry`` under ``estimator`` into the thresholds YAML at ``path`` (written atomically)."""
    path = Path(path)
    table = read_thresholds(path) if path.exists() else {}
    table[estimator] = entry
    header = (
        "# Frozen uncertainty thresholds for adaptive rollout truncation, written by `mopo calibrate`.\n"
        "# thresholds[anchor@k]: median over the full-horizon warm-up iterations of the batch-mean epistemic\n"
        "# uncertainty at forecast step k, averaged over the runs listed.\n"
        "# source: the task, state layout (name: [start, stop]) and dataset they were calibrated on; train-wm\n"
        "# refuses them for another task or layout. dataset_id: sha256 of the dataset's meta, lengths and end rows.\n"
        "# kind: its collection config (less where and how it ran), transitions and per-dim state mean and std;\n"
        "# train-wm warns when its dataset is another kind of data (worldmodel/dataset_kind.py).\n"
        "# conformal (calibrated with alpha): per anchor@k the ceil((n+1)(1-alpha))-th smallest u at step k of n\n"
        "# held-out rollouts at the end of warm-up; coverage: on held-out windows of other segments (conformal.py).\n"
    )
    text = yaml.dump(table, Dumper=_Dumper, sort_keys=False, allow_unicode=True)
    atomic_write_text(path, header + text)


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


def lookup_threshold(path: str | Path, estimator: str, anchor: int, dataset_path: str | Path | None = None) -> float:
    """The frozen threshold of ``estimator`` at ``anchor@k`` in a thresholds YAML.

    Args:
        path: The thresholds YAML.
        estimator: :func:`estimator_key` of the model.
        anchor: k of ``anchor@k``.
        dataset_path: The dataset the threshold will be used on; when given, the entry's source is checked
            against it (:func:`check_source`).

    Raises:
        ConfigError: If the estimator or anchor is not in the file (says what is), or the entry was calibrated
            on another task or state layout.
    """
    thresholds = _entry(path, estimator, dataset_path).get("thresholds", {})
    key = f"anchor@{anchor}"
    if key not in thresholds:
        raise ConfigError(f"thresholds file {path}: {estimator} has no {key} (has {sorted(thresholds)})")
    return float(thresholds[key])


def lookup_conformal_threshold(
    path: str | Path, estimator: str, anchor: int, alpha: float, dataset_path: str | Path | None = None
) -> ResolvedThreshold:
    """The conformal threshold of ``estimator`` at ``anchor@k`` and ``alpha`` in a thresholds YAML, with its n and
    coverage.

    Args:
        path: The thresholds YAML.
        estimator: :func:`estimator_key` of the model.
        anchor: k, the forecast step the conformal quantile is of.
        alpha: The miscoverage the run asks for (``truncation.alpha``); the file's must be the same.
        dataset_path: As for :func:`lookup_threshold`.

    Raises:
        ConfigError: If the entry has no conformal thresholds, they were calibrated at another alpha (both named), lack
            the anchor, or are malformed; or as :func:`lookup_threshold`.
    """
    entry = _entry(path, estimator, dataset_path)
    where = f"thresholds file {path}: {estimator}"
    conformal = entry.get("conformal")
    if conformal is None:
        raise ConfigError(
            f"{where} has no conformal thresholds; write them with `mopo calibrate --config <calibrate YAML> "
            f"alpha={alpha:g}` (truncation.threshold: conformal reads them)"
        )
    missing = [key for key in CONFORMAL_KEYS if not isinstance(conformal, dict) or key not in conformal]
    if missing:
        raise ConfigError(f"{where}: conformal should hold {list(CONFORMAL_KEYS)}, missing {missing}; recalibrate")
    calibrated = float(conformal["alpha"])
    if not math.isclose(calibrated, alpha, rel_tol=1e-9):
        raise ConfigError(
            f"{where} holds conformal thresholds at alpha={calibrated:g} but truncation.alpha={alpha:g}; "
            f"set truncation.alpha={calibrated:g} or recalibrate with alpha={alpha:g}"
        )
    key = f"anchor@{anchor}"
    if key not in conformal["thresholds"] or key not in conformal["coverage"]:
        raise ConfigError(f"{where}: conformal has no {key} (has {sorted(conformal['thresholds'])})")
    return ResolvedThreshold(
        float(conformal["thresholds"][key]),
        "conformal",
        str(path),
        anchor,
        calibrated,
        int(conformal["n"]),
        float(conformal["coverage"][key]),
    )


def _entry(path: str | Path, estimator: str, dataset_path: str | Path | None) -> dict[str, Any]:
    """The entry of ``estimator``, its source checked against the dataset at ``dataset_path`` when given."""
    table = read_thresholds(path)
    if estimator not in table:
        raise ConfigError(
            f"thresholds file {path} has no entry for estimator {estimator!r} (has {sorted(table)}); "
            "run `mopo calibrate` with this model config"
        )
    entry = table[estimator]
    if dataset_path is not None:
        check_source(path, estimator, entry, TrajectoryDataset.open(dataset_path, verify=False))
    return entry


def check_source(path: str | Path, estimator: str, entry: dict[str, Any], dataset: TrajectoryDataset) -> None:
    """Checks that a thresholds entry was calibrated on ``dataset``'s task and state layout, and kind of data.

    Warns (one :class:`ThresholdSourceWarning` per call) when the task and layout match but the data differ in kind
    (:func:`~worldmodel.dataset_kind.kind_differences`), when the entry records no source (files written before
    sources were recorded), or when it records no kind and the content id differs (files written before kinds were).

    Raises:
        ConfigError: If the task or the state layout differ, or the recorded source is malformed.
    """
    actual = dataset_source(dataset)
    where = f"thresholds file {path}: {estimator}"
    redo = (
        f"recalibrate on this data with `mopo calibrate --config <calibrate YAML whose train_config has "
        f"data.path={dataset.path}>` and set truncation.threshold_file to its output"
    )
    source = entry.get("source")
    if source is None:
        warnings.warn(
            f"{where} does not record the task, layout and dataset it was calibrated on (written before sources "
            f"were; its dataset field: {entry.get('dataset', 'none')}), so it is not checked against {dataset.path} "
            f"(task {actual['task']!r}); {redo}",
            ThresholdSourceWarning,
            stacklevel=3,
        )
        return
    missing = [key for key in SOURCE_KEYS if not isinstance(source, dict) or key not in source]
    if missing or not isinstance(source["state_layout"], dict):
        got = f"missing {missing}" if missing else f"state_layout {source['state_layout']!r}"
        raise ConfigError(
            f"{where}: source should hold {list(SOURCE_KEYS)} with state_layout a mapping name: [start, stop], "
            f"got {got}; {redo}"
        )
    if source["task"] != actual["task"]:
        raise ConfigError(
            f"{where} was calibrated on task {source['task']!r} ({source['dataset']}) but {dataset.path} holds task "
            f"{actual['task']!r}; {redo}"
        )
    difference = _layout_difference(source, actual)
    if difference:
        raise ConfigError(
            f"{where} was calibrated on another state layout of task {actual['task']!r} than {dataset.path} "
            f"(file vs dataset: {difference}); {redo}"
        )
    if source["dataset_id"] == actual["dataset_id"]:
        return
    calibrated = (
        f"{where} was calibrated on {source['dataset']} ({source['dataset_rows']} rows, id {source['dataset_id']})"
    )
    training = f"training uses {dataset.path} ({actual['dataset_rows']} rows, id {actual['dataset_id']})"
    if "kind" not in source:
        warnings.warn(
            f"{calibrated} but {training}, same task and layout; the entry records no kind of data to compare "
            f"(written before kinds were); if the data differ in kind, {redo}",
            ThresholdSourceWarning,
            stacklevel=3,
        )
        return
    problem = check_kind(source["kind"], int(source["state_dim"]))
    if problem:
        raise ConfigError(f"{where}: source.{problem}; {redo}")
    names = [dataset.meta.state_dim_name(dim) for dim in range(dataset.meta.state_dim)]
    differences = kind_differences(source["kind"], actual["kind"], names)
    if differences:
        warnings.warn(
            f"{calibrated} but {training}, another kind of data of the same task and layout: "
            f"{'; '.join(differences)}; {redo}",
            ThresholdSourceWarning,
            stacklevel=3,
        )


def _layout_difference(recorded: dict[str, Any], actual: dict[str, Any]) -> str:
    """What differs between two sources' state layouts, e.g. ``"state_dim 27 vs 17; torso_height absent vs
    [0, 1]"``; empty when they agree."""
    parts = []
    if recorded["state_dim"] != actual["state_dim"]:
        parts.append(f"state_dim {recorded['state_dim']} vs {actual['state_dim']}")
    ours, theirs = recorded["state_layout"], actual["state_layout"]
    for name in dict.fromkeys([*ours, *theirs]):
        if ours.get(name) != theirs.get(name):
            parts.append(f"{name} {ours.get(name, 'absent')} vs {theirs.get(name, 'absent')}")
    if len(parts) > _SHOWN_DIFFERENCES:
        parts = [*parts[:_SHOWN_DIFFERENCES], f"{len(parts) - _SHOWN_DIFFERENCES} more"]
    return "; ".join(parts)
