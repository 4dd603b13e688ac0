"""Frozen thresholds know their source: calibrate records it, training checks it against its dataset.

Another task or layout is refused; another kind of data (collection config, size, state statistics) warns once;
another dataset of the same kind (a row longer, as the same collection on another CPU) trains silently.
"""

from __future__ import annotations

import json
import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.worldmodel.test_trainer import TINY, tiny_config, write_linear_dataset
from worldmodel.calibrate import CalibrateConfig, calibrate
from worldmodel.config import from_dict, load_config
from worldmodel.dataset import TrajectoryDataset
from worldmodel.dataset_format import DatasetMeta
from worldmodel.dataset_kind import RUN_KEYS, check_kind, dataset_kind
from worldmodel.dataset_writer import DatasetWriter
from worldmodel.errors import ConfigError
from worldmodel.thresholds import (
    ThresholdSourceWarning,
    dataset_id,
    estimator_key,
    lookup_threshold,
    read_thresholds,
)
from worldmodel.train_config import TrainConfig, resolve_schedule
from worldmodel.trainer import Trainer

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
SEGMENTS = 8
"""Enough for a 0.25 validation split with windows in both splits; the writer's loop is the test's main cost."""


@pytest.fixture(scope="module")
def data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_linear_dataset(tmp_path_factory.mktemp("data") / "linear", segments=SEGMENTS)


@pytest.fixture(scope="module")
def thresholds(data: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One tiny calibration run on ``data``."""
    folder = tmp_path_factory.mktemp("calibrate")
    train_yaml = folder / "train.yaml"
    train_yaml.write_text("truncation:\n  mode: adaptive\n")
    config = CalibrateConfig(
        train_config=str(train_yaml),
        train_overrides=[f"data.path={data}", *TINY],
        seeds=1,
        anchors=[2, 4],
        output=str(folder / "thresholds.yaml"),
        run_dir=str(folder / "runs"),
    )
    calibrate(config)
    return folder / "thresholds.yaml"


def adaptive_trainer(data: Path, thresholds: Path, run_dir: Path) -> Trainer:
    return Trainer(tiny_config(data, run_dir, "truncation.mode=adaptive", f"truncation.threshold_file={thresholds}"))


def source_warnings(record: list[warnings.WarningMessage]) -> list[str]:
    return [str(w.message) for w in record if issubclass(w.category, ThresholdSourceWarning)]


def edit_meta(dataset: Path, **fields: object) -> None:
    meta_file = dataset / "meta.json"
    meta_file.write_text(json.dumps({**json.loads(meta_file.read_text()), **fields}))


def rewrite(source: Path, path: Path, extra_row: bool = False, scale: float = 1.0) -> Path:
    """``source`` written again with the same meta: its last segment one row longer (the last state repeated, as
    one episode ending a step later), or every state times ``scale``."""
    dataset = TrajectoryDataset.open(source)
    with DatasetWriter(path, dataset.meta) as writer:
        for i in range(dataset.num_segments):
            rows = {name: np.array(column) for name, column in dataset.segment(i).items()}
            if extra_row and i == dataset.num_segments - 1:
                rows = {name: np.concatenate([column, column[-1:]]) for name, column in rows.items()}
            writer.append_segment(scale * rows["states"], rows["actions"], terminated=rows["terminated"])
    return path


def test_calibrate_records_task_layout_and_dataset(data: Path, thresholds: Path) -> None:
    source = yaml.safe_load(thresholds.read_text())["ensemble"]["source"]
    assert source == {
        "task": "linear",
        "state_dim": 4,
        "state_layout": {"position": [0, 2], "velocity": [2, 4]},
        "dataset": str(data),
        "dataset_rows": SEGMENTS * 128,
        "dataset_id": dataset_id(TrajectoryDataset.open(data)),
        "kind": dataset_kind(TrajectoryDataset.open(data)),
    }
    kind = source["kind"]
    assert kind["collection"] == {"system": "linear"} and kind["transitions"] == SEGMENTS * 127
    assert len(kind["state_mean"]) == len(kind["state_std"]) == 4
    assert "position: [0, 2]" in thresholds.read_text()  # spans stay one line each: the file is read by people


def test_dataset_id_follows_content_not_path(data: Path, tmp_path: Path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(data, copy)
    assert dataset_id(TrajectoryDataset.open(copy)) == dataset_id(TrajectoryDataset.open(data))
    meta = TrajectoryDataset.open(copy).meta
    with DatasetWriter(copy, meta, mode="append") as writer:
        writer.append_segment(np.zeros((4, 4)), np.zeros((4, 2)), terminated=np.zeros(4, dtype=bool))
    assert dataset_id(TrajectoryDataset.open(copy)) != dataset_id(TrajectoryDataset.open(data))


def test_same_dataset_trains_without_warning(data: Path, thresholds: Path, tmp_path: Path) -> None:
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        trainer = adaptive_trainer(data, thresholds, tmp_path / "run")
    assert source_warnings(record) == []
    assert trainer.schedule.config.threshold == lookup_threshold(thresholds, "ensemble", 2)


def test_same_kind_one_row_longer_trains_without_warning(data: Path, thresholds: Path, tmp_path: Path) -> None:
    longer = rewrite(data, tmp_path / "longer", extra_row=True)
    assert dataset_id(TrajectoryDataset.open(longer)) != dataset_id(TrajectoryDataset.open(data))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        adaptive_trainer(longer, thresholds, tmp_path / "run")
    assert source_warnings(record) == []


@pytest.mark.parametrize(
    ("change", "phrase"),
    [
        ("collection", r"collection config system linear vs pendulum"),
        ("size", rf"transitions {SEGMENTS * 127} vs {2 * SEGMENTS * 127}"),
        ("statistics", r"state mean and std differ by 0.67 std \(root mean square over dims; at most 0.2\)"),
    ],
)
def test_other_kind_of_data_warns_once(data: Path, thresholds: Path, tmp_path: Path, change: str, phrase: str) -> None:
    other = tmp_path / "other"
    if change == "collection":  # one row longer, or the content id would say it is the calibration data
        rewrite(data, other, extra_row=True)
        edit_meta(other, provenance={"config": {"system": "pendulum"}})
    elif change == "size":
        write_linear_dataset(other, segments=2 * SEGMENTS)
    else:  # every state tripled: each dim's std differs by 2/3 of the larger one
        rewrite(data, other, scale=3.0)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")  # count every call, not Python's once-per-location display
        trainer = adaptive_trainer(other, thresholds, tmp_path / "run")
    messages = source_warnings(record)
    assert len(messages) == 1 and "another kind of data" in messages[0]
    assert str(data) in messages[0] and str(other) in messages[0] and "mopo calibrate" in messages[0]
    assert re.search(phrase, messages[0]), messages[0]
    assert trainer.schedule.config.threshold == lookup_threshold(thresholds, "ensemble", 2)


def test_entries_without_kind_warn_on_another_dataset(data: Path, thresholds: Path, tmp_path: Path) -> None:
    # Files written before kinds were recorded fall back to the content id: silent on the same data only.
    table = read_thresholds(thresholds)
    del table["ensemble"]["source"]["kind"]
    old = tmp_path / "thresholds.yaml"
    old.write_text(yaml.safe_dump(table))
    for dataset, expected in ((data, 0), (rewrite(data, tmp_path / "longer", extra_row=True), 1)):
        with warnings.catch_warnings(record=True) as record:
            warnings.simplefilter("always")
            lookup_threshold(old, "ensemble", 2, dataset)
        messages = source_warnings(record)
        assert len(messages) == expected and all("records no kind" in message for message in messages)


def test_other_task_is_refused_naming_both(data: Path, thresholds: Path, tmp_path: Path) -> None:
    other = tmp_path / "other"
    shutil.copytree(data, other)
    edit_meta(other, task="halfcheetah")
    with pytest.raises(ConfigError, match=r"task 'linear'.*task 'halfcheetah'.*mopo calibrate --config") as error:
        adaptive_trainer(other, thresholds, tmp_path / "run")
    assert str(thresholds) in str(error.value) and "\n" not in str(error.value)


def test_other_layout_is_refused_naming_the_difference(data: Path, thresholds: Path, tmp_path: Path) -> None:
    other = tmp_path / "other"
    shutil.copytree(data, other)
    edit_meta(other, layout={"position": [0, 1], "velocity": [1, 4]})
    difference = r"position \[0, 2\] vs \[0, 1\]; velocity \[2, 4\] vs \[1, 4\]"
    with pytest.raises(ConfigError, match=rf"state layout.*{difference}"):
        adaptive_trainer(other, thresholds, tmp_path / "run")


def test_committed_files_know_their_task(data: Path) -> None:
    # The shipped thresholds record the task they were calibrated on, so the linear test task is refused.
    for path in CONFIGS.glob("*/thresholds*.yaml"):
        task = yaml.safe_load(path.read_text())["ensemble"]["source"]["task"]
        assert task == path.parent.name
        with pytest.raises(ConfigError, match=f"calibrated on task '{task}'"):
            lookup_threshold(path, "ensemble", 2, data)


@pytest.mark.parametrize("robot", ["ant", "ant27", "anymal"])
def test_committed_quick_kinds_are_what_the_quick_collection_makes(robot: str) -> None:
    # A new user's `mopo collect --config configs/<robot>/collect.yaml` is the kind the quick thresholds record, so
    # its quick runs use them without a warning whatever rows its CPU gives.
    from envs.collect import CollectConfig
    from worldmodel.config import load_config, to_dict

    collect = load_config(CollectConfig, CONFIGS / robot / "collect.yaml", [])
    kind = yaml.safe_load((CONFIGS / robot / "thresholds_quick.yaml").read_text())["ensemble"]["source"]["kind"]
    assert kind["collection"] == {k: v for k, v in to_dict(collect).items() if k not in RUN_KEYS}
    assert kind["transitions"] == collect.total_transitions
    assert set(RUN_KEYS) < set(to_dict(collect))  # the run-only keys are the collection config's fields


def test_entries_without_source_still_work_with_one_warning(data: Path, tmp_path: Path) -> None:
    # Files written before sources were recorded: the threshold is used, with one warning to recalibrate.
    table = yaml.safe_load((CONFIGS / "ant" / "thresholds_quick.yaml").read_text())
    entry = table["ensemble"]
    entry["dataset"] = entry.pop("source")["dataset"]
    old = tmp_path / "thresholds.yaml"
    old.write_text(yaml.safe_dump(table))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        threshold = lookup_threshold(old, "ensemble", 2, data)
    messages = source_warnings(record)
    assert threshold == entry["thresholds"]["anchor@2"]
    assert len(messages) == 1 and "recalibrate" in messages[0] and "runs/collect/ant_quick" in messages[0]


def test_malformed_source_is_refused(data: Path, thresholds: Path, tmp_path: Path) -> None:
    other = rewrite(data, tmp_path / "longer", extra_row=True)  # the kind is read only for another dataset
    for change, message in (
        ("dataset_id", r"source should hold.*missing \['dataset_id'\]"),
        ("kind", "kind.state_std"),
    ):
        table = yaml.safe_load(thresholds.read_text())
        if change == "kind":
            table["ensemble"]["source"]["kind"]["state_std"] = [1.0]
        else:
            del table["ensemble"]["source"]["dataset_id"]
        broken = tmp_path / "thresholds.yaml"
        broken.write_text(yaml.safe_dump(table))
        with pytest.raises(ConfigError, match=message) as error:
            lookup_threshold(broken, "ensemble", 2, other)
        assert "\n" not in str(error.value)


SHIPPED = sorted(CONFIGS.glob("*/thresholds*.yaml"))
"""The frozen thresholds the repository ships (configs/<robot>/thresholds_<tier>.yaml)."""
WRITTEN_KEYS = {"thresholds", "source", "per_run", "runs", "warmup", "calibrate_config", "versions"}
"""What ``mopo calibrate`` writes into every entry (worldmodel/calibrate.py); with ``alpha`` also ``conformal``."""


def stand_in(source: dict, path: Path) -> Path:
    """A small dataset of the task and state layout a thresholds entry records, made by its recorded collection
    config (as a new user's collection would be): what a run of that task trains on, of another size and sample."""
    layout = {name: (start, stop) for name, (start, stop) in source["state_layout"].items()}
    config = source["kind"]["collection"]
    meta = DatasetMeta(source["task"], source["state_dim"], 1, layout, provenance={"config": config})
    rng = np.random.default_rng(0)
    with DatasetWriter(path, meta) as writer:
        for _ in range(4):
            writer.append_segment(rng.normal(size=(16, source["state_dim"])), rng.uniform(-1, 1, (16, 1)))
    return path


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(CONFIGS)))
def test_shipped_thresholds_load_through_the_run_that_reads_them(path: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(CONFIGS.parent)  # the configs name each other relative to the repository root
    relative = str(path.relative_to(CONFIGS.parent))
    table = read_thresholds(path)
    for estimator, entry in table.items():
        assert set(entry) - {"conformal"} == WRITTEN_KEYS, f"{relative}: {estimator} holds {sorted(entry)}; regenerate"
        calibrate_config = from_dict(CalibrateConfig, entry["calibrate_config"], relative)
        assert calibrate_config.output == relative
        stack = calibrate_config.train_config
        files = [stack] if isinstance(stack, str) else list(stack)
        assert files and all(Path(file).is_file() for file in files), f"{relative}: train_config {files}"
        source = entry["source"]
        assert not check_kind(source["kind"], source["state_dim"])
        assert source["kind"]["state_mean"] is not None and source["kind"]["state_std"] is not None, relative
        # The adaptive run of the same stack reads this file, for this estimator, and its data is the calibrated one.
        adaptive = [file.replace("configs/wm/fixed32.yaml", "configs/wm/adaptive.yaml") for file in files]
        run = load_config(TrainConfig, adaptive, calibrate_config.train_overrides)
        assert run.truncation.threshold_file == relative and estimator_key(run.model) == estimator
        assert run.data.path == source["dataset"]
        other = stand_in(source, tmp_path / f"{estimator}_data")
        run = load_config(TrainConfig, adaptive, [*calibrate_config.train_overrides, f"data.path={other}"])
        with warnings.catch_warnings(record=True) as record:
            warnings.simplefilter("always")
            schedule, resolved = resolve_schedule(run)
        assert schedule.threshold == entry["thresholds"][f"anchor@{run.truncation.anchor}"]
        assert resolved.rule == "anchor" and resolved.file == relative
        (message,) = source_warnings(record)  # another size and sample of the same task: one warning, with numbers
        assert "another kind of data" in message and "transitions" in message and "state mean and std" in message
        assert "collection config" not in message  # the recorded collection config is the one a user runs
