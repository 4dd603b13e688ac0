"""Frozen thresholds know their source: calibrate records it, training checks it against its dataset."""

from __future__ import annotations

import json
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest
import yaml

from tests.worldmodel.test_trainer import TINY, tiny_config, write_linear_dataset
from worldmodel.calibrate import CalibrateConfig, calibrate
from worldmodel.dataset import TrajectoryDataset
from worldmodel.dataset_writer import DatasetWriter
from worldmodel.errors import ConfigError
from worldmodel.thresholds import ThresholdSourceWarning, dataset_id, lookup_threshold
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


def test_calibrate_records_task_layout_and_dataset(data: Path, thresholds: Path) -> None:
    source = yaml.safe_load(thresholds.read_text())["ensemble"]["source"]
    assert source == {
        "task": "linear",
        "state_dim": 4,
        "state_layout": {"position": [0, 2], "velocity": [2, 4]},
        "dataset": str(data),
        "dataset_rows": SEGMENTS * 128,
        "dataset_id": dataset_id(TrajectoryDataset.open(data)),
    }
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


def test_other_dataset_of_the_task_warns_once(data: Path, thresholds: Path, tmp_path: Path) -> None:
    other = write_linear_dataset(tmp_path / "other", segments=SEGMENTS, seed=1)
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")  # count every call, not Python's once-per-location display
        trainer = adaptive_trainer(other, thresholds, tmp_path / "run")
    messages = source_warnings(record)
    assert len(messages) == 1
    assert str(data) in messages[0] and str(other) in messages[0]
    assert trainer.schedule.config.threshold == lookup_threshold(thresholds, "ensemble", 2)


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
    # The shipped quick thresholds record the task they were calibrated on, so the linear test task is refused.
    for task in ("ant", "anymal"):
        path = CONFIGS / task / "thresholds_quick.yaml"
        assert yaml.safe_load(path.read_text())["ensemble"]["source"]["task"] == task
        with pytest.raises(ConfigError, match=f"calibrated on task '{task}'"):
            lookup_threshold(path, "ensemble", 2, data)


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
    table = yaml.safe_load(thresholds.read_text())
    del table["ensemble"]["source"]["dataset_id"]
    broken = tmp_path / "thresholds.yaml"
    broken.write_text(yaml.safe_dump(table))
    with pytest.raises(ConfigError, match="source should hold"):
        lookup_threshold(broken, "ensemble", 2, data)
