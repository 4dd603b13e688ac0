"""The world model's dataset as the imagination and the evaluations use it: its training split (imagination
starts), validation split (held-out evaluation starts) and the raw state range of the training data."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from envs.tasks.task import check_dataset_fits, task_class
from mopo.imagination.starts import data_state_bounds
from worldmodel.base.config import from_dict
from worldmodel.base.errors import ConfigError
from worldmodel.data.dataset import TrajectoryDataset
from worldmodel.data.windows import DataConfig, WindowData, load_splits
from worldmodel.run.checkpoint import LoadedWorldModel


@dataclass
class ImaginationData:
    """The world model's dataset split as imagination and evaluation use it.

    Attributes:
        dataset: The dataset the world model was trained on.
        train: Training windows (imagination starts by default).
        val: Validation windows (held-out evaluation starts).
        state_bounds: Raw (low, high) (D,) of the training states (the imagination's range check).
    """

    dataset: TrajectoryDataset
    train: WindowData
    val: WindowData
    state_bounds: tuple[np.ndarray, np.ndarray]


def load_imagination_data(
    world_model: LoadedWorldModel, device: torch.device | str, data_path: str | None = None
) -> ImaginationData:
    """Opens the world model's dataset with its training split and normalizer (once, shared by train and eval).

    Args:
        world_model: A loaded world model whose training config has a ``data`` section.
        device: Where batches go.
        data_path: The dataset folder, when it moved since training; None or "" uses the training config's.

    Raises:
        ConfigError: If the world model's config has no data section.
        DatasetError: If the dataset is missing, is not of the world model's task (or dimensions), or does not give
            both splits.
    """
    if "data" not in world_model.config:
        raise ConfigError(f"{world_model.path}: the training config has no data section; pass data_path")
    data = dict(world_model.config["data"])
    if data_path:
        data["path"] = str(data_path)
    data_config = from_dict(DataConfig, data, f"{world_model.path}: config.data")
    meta = TrajectoryDataset.open(data_config.path, verify=False).meta
    check_dataset_fits(task_class(world_model.meta.task), meta, data_config.path)
    dataset, _, train, val = load_splits(data_config, device, normalizer=world_model.normalizer)
    return ImaginationData(dataset, train, val, data_state_bounds(dataset, train.segment_ids))
