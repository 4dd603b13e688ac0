"""``make_imagination_env``: an :class:`~mopo.imagination.ImaginationEnv` on a world model's own dataset and split."""

from __future__ import annotations

from envs.task import Task, make_task
from mopo.dynamics import load_imagination_data
from mopo.imagination import ImaginationEnv
from mopo.imagination_config import ImaginationConfig
from mopo.penalty import resolve_penalty
from worldmodel.checkpoint import LoadedWorldModel
from worldmodel.io import resolve_device


def make_imagination_env(
    config: ImaginationConfig, world_model: LoadedWorldModel, task: Task | None = None, data_path: str | None = None
) -> ImaginationEnv:
    """An :class:`ImaginationEnv` on the world model's own dataset and split (from its training config).

    Start histories come from ``config.start_split``; the range check and the penalty always use the training
    split's.

    Args:
        config: The imagined environment.
        world_model: A loaded world model (``worldmodel.checkpoint.load_world_model``).
        task: The task; None builds the one the model's dataset was collected on.
        data_path: The dataset folder, when it moved since training; None uses the training config's.

    Raises:
        ConfigError: If the training config has no data section.
        DatasetError: If the dataset is missing or does not give both splits.
    """
    data = load_imagination_data(world_model, resolve_device(config.device), data_path)
    windows = data.train if config.start_split == "train" else data.val
    penalty = resolve_penalty(config, world_model, data.train)  # whatever split the starts come from
    task = task or make_task(world_model.meta.task)
    return ImaginationEnv(config, world_model, task, windows, data.state_bounds, penalty)
